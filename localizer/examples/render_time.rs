//! How long rendering a 1280x720 frame of nine robots takes, per realism preset:
//! `cargo run --release -p localizer --example render_time`.
#![allow(clippy::unwrap_used)]
use localizer::scenario::scatter;
use localizer::{render, Arena, CameraModel, Realism};
fn main() {
    let arena = Arena { x0: 0.0, y0: 0.0, width_m: 3.2, height_m: 1.8 };
    let poses = scatter(&arena, 9, 0.05, 1).unwrap();
    for preset in Realism::PRESETS {
        let mut camera = CameraModel::new(1280, 720, arena);
        camera.realism = Realism::preset(preset, 1).unwrap();
        let start = std::time::Instant::now();
        for k in 0..10 {
            render(&camera, &poses, k, 0).unwrap();
        }
        println!("{preset}: {:.1} ms a frame", start.elapsed().as_secs_f64() * 100.0);
    }
}
