//! Frames per second of the decoder on one core: 1280x720 frames of nine robots, 2.5 mm per
//! pixel (a 3.2 m x 1.8 m arena), clean and with every realism switch on (`all`), whole decode
//! and each step: classification with run-length encoding (one pass), connecting the runs,
//! summing the blobs, pairing. `classify_only` writes a class image instead of runs, the input
//! `imageproc`'s labelling would need; with `--features imageproc` that labelling is measured
//! too (`imageproc_components`: class image then `connected_components`).
//!
//! `render_1280x720_9_robots` times the renderer, clean and `all`.
//!
//! `cargo bench -p localizer --bench decode [--features imageproc]`. The target is 300 frames
//! per second (3.3 ms a frame).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use localizer::calibrate::Calibration;
use localizer::colour::ColourTable;
use localizer::components::{blobs, connect_runs, encode_runs, Runs};
use localizer::scenario::scatter;
use localizer::{render, Arena, CameraModel, Localizer, Realism};

fn decode(c: &mut Criterion) {
    let arena = Arena { x0: 0.0, y0: 0.0, width_m: 3.2, height_m: 1.8 };
    let poses = scatter(&arena, 9, 0.05, 1).unwrap();
    for preset in ["clean", "all"] {
        let mut camera = CameraModel::new(1280, 720, arena);
        camera.realism = Realism::preset(preset, 1).unwrap();
        let frame = render(&camera, &poses, 0, 0).unwrap();
        let mut localizer = Localizer::new(Calibration::from_camera(&camera)).unwrap();
        let decoded = localizer.decode(&frame).unwrap();
        assert_eq!(decoded.robots.len(), 9, "{preset}: every robot decodes");
        let table = ColourTable::build(&Calibration::from_camera(&camera).colours);

        let mut group = c.benchmark_group(format!("decode_1280x720_9_robots_{preset}"));
        group.throughput(Throughput::Elements(1));
        group.bench_function("whole", |b| b.iter(|| localizer.decode(std::hint::black_box(&frame)).unwrap()));
        let mut runs = Runs::default();
        group.bench_function("classify_and_runs", |b| b.iter(|| encode_runs(&table, std::hint::black_box(frame.as_ref()), &mut runs)));
        encode_runs(&table, frame.as_ref(), &mut runs);
        group.bench_function("connect_runs", |b| b.iter_batched_ref(|| runs.clone(), connect_runs, BatchSize::SmallInput));
        let mut connected = runs.clone();
        connect_runs(&mut connected);
        let mut found = Vec::new();
        group.bench_function("blobs", |b| b.iter_batched_ref(|| connected.clone(), |r| blobs(r, 3, &mut found), BatchSize::SmallInput));
        blobs(&mut connected, 3, &mut found);
        group.bench_function("pair", |b| b.iter(|| localizer.pair(frame.header(), std::hint::black_box(&found))));
        let mut classes = vec![0u8; 1280 * 720];
        group.bench_function("classify_only", |b| {
            b.iter(|| {
                for (out, px) in classes.iter_mut().zip(frame.pixels().chunks_exact(3)) {
                    *out = table.class(px[0], px[1], px[2]);
                }
            })
        });
        #[cfg(feature = "imageproc")]
        group.bench_function("imageproc_components", |b| {
            use imageproc::region_labelling::{connected_components, Connectivity};
            b.iter(|| {
                let mut image = image::GrayImage::new(1280, 720);
                for (out, px) in image.as_mut().iter_mut().zip(frame.pixels().chunks_exact(3)) {
                    *out = table.class(px[0], px[1], px[2]);
                }
                connected_components(&image, Connectivity::Four, image::Luma([0u8]))
            })
        });
        group.finish();
    }
}

/// The world-server's side: rendering a 1280x720 frame of nine robots (no speed target is set
/// for it, but it decides the frame rate a camera run can sustain).
fn render_frames(c: &mut Criterion) {
    let arena = Arena { x0: 0.0, y0: 0.0, width_m: 3.2, height_m: 1.8 };
    let poses = scatter(&arena, 9, 0.05, 1).unwrap();
    let mut group = c.benchmark_group("render_1280x720_9_robots");
    group.sample_size(20);
    for preset in ["clean", "all"] {
        let mut camera = CameraModel::new(1280, 720, arena);
        camera.realism = Realism::preset(preset, 1).unwrap();
        group.bench_function(preset, |b| b.iter(|| render(&camera, std::hint::black_box(&poses), 0, 0).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, decode, render_frames);
criterion_main!(benches);
