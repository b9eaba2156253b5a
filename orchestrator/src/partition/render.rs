//! The pictures of a partition run: `regions.png` and `parts.png` (16-bit greyscale label images
//! at the map's size, so other tools can score them), `partition.png` (the map coloured by part)
//! and `partition.svg` (that picture with the region numbers, the topological graph and the
//! robots drawn over it: the thesis's figures 6.13-6.16).

use std::io::Cursor;
use std::path::Path;

use anyhow::Context;
use base64::Engine;
use image::{ImageBuffer, Luma, Rgb};

/// What to draw: the floor's size and cells, and the run's labels.
#[derive(Debug)]
pub struct Picture<'a> {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Free cells of the whole map, row-major.
    pub free: &'a [bool],
    /// Part of each cell (1..=n, 0 outside the partitioned component).
    pub parts: &'a [u32],
    /// Region of each cell (1..=m, 0 outside).
    pub regions: &'a [u32],
    /// Edges of the topological graph between region labels; `true` for a door (critical line),
    /// `false` for a split.
    pub edges: &'a [(u32, u32, bool)],
    /// Where each robot is, as (row, col), by robot index.
    pub robots: &'a [(usize, usize)],
}

/// Writes `labels` (row-major, `height` x `width`) as a 16-bit greyscale PNG. Labels above
/// 65535 cannot be stored and are an error.
pub fn write_label_png(path: &Path, height: usize, width: usize, labels: &[u32]) -> anyhow::Result<()> {
    let samples = labels
        .iter()
        .map(|&l| u16::try_from(l).map_err(|_| anyhow::anyhow!("label {l} does not fit a 16-bit image")))
        .collect::<anyhow::Result<Vec<u16>>>()?;
    let image: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(dimension(width)?, dimension(height)?, samples).context("label image size does not match the map")?;
    image.save(path).with_context(|| format!("writing {}", path.display()))
}

/// Reads a label image [`write_label_png`] wrote, row-major, checked to be `height` x `width`.
pub fn read_label_png(path: &Path, height: usize, width: usize) -> anyhow::Result<Vec<u32>> {
    let image = image::open(path).with_context(|| format!("reading {}", path.display()))?.into_luma16();
    if (image.height() as usize, image.width() as usize) != (height, width) {
        anyhow::bail!("{} is {}x{} pixels, the map {width}x{height}", path.display(), image.width(), image.height());
    }
    Ok(image.as_raw().iter().map(|&v| u32::from(v)).collect())
}

/// The colour of part `part` (1-based): evenly spread hues, light enough for black text.
pub fn part_colour(part: u32) -> [u8; 3] {
    // The golden angle spreads any number of hues without two neighbours in numbering alike.
    let hue = (f64::from(part) * 137.508) % 360.0;
    hsv_to_rgb(hue, 0.45, 0.95)
}

fn hsv_to_rgb(hue: f64, saturation: f64, value: f64) -> [u8; 3] {
    let c = value * saturation;
    let h = hue / 60.0;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [((r + m) * 255.0) as u8, ((g + m) * 255.0) as u8, ((b + m) * 255.0) as u8]
}

/// The map coloured by part: obstacles black, free cells outside the partitioned component grey,
/// cells on a region boundary darkened so the simple regions show inside each part.
pub fn partition_image(picture: &Picture) -> anyhow::Result<ImageBuffer<Rgb<u8>, Vec<u8>>> {
    let (h, w) = (picture.height, picture.width);
    let mut image = ImageBuffer::new(dimension(w)?, dimension(h)?);
    for row in 0..h {
        for col in 0..w {
            let i = row * w + col;
            let colour = if !picture.free[i] {
                [0, 0, 0]
            } else if picture.parts[i] == 0 {
                [160, 160, 160]
            } else {
                let base = part_colour(picture.parts[i]);
                let region = picture.regions[i];
                let edge = (col + 1 < w && picture.regions[i + 1] != region && picture.free[i + 1])
                    || (row + 1 < h && picture.regions[i + w] != region && picture.free[i + w]);
                if edge {
                    base.map(|v| v / 2)
                } else {
                    base
                }
            };
            image.put_pixel(col as u32, row as u32, Rgb(colour));
        }
    }
    Ok(image)
}

/// Writes `partition.png` and `partition.svg` into `out`.
pub fn write_partition_pictures(out: &Path, picture: &Picture) -> anyhow::Result<()> {
    let image = partition_image(picture)?;
    let png_path = out.join("partition.png");
    image.save(&png_path).with_context(|| format!("writing {}", png_path.display()))?;
    let mut png = Vec::new();
    image.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png).context("encoding partition.png")?;
    let svg = partition_svg(picture, &png);
    let svg_path = out.join("partition.svg");
    std::fs::write(&svg_path, svg).with_context(|| format!("writing {}", svg_path.display()))
}

/// The SVG: the coloured map as an embedded PNG, one vertex per region at its centroid with its
/// number, one line per edge of the topological graph (solid for a door, dashed for a split),
/// and the robots as crosses.
fn partition_svg(picture: &Picture, png: &[u8]) -> String {
    use std::fmt::Write as _;
    let (h, w) = (picture.height, picture.width);
    let m = picture.regions.iter().copied().max().unwrap_or(0) as usize;
    let mut sums = vec![(0.0f64, 0.0f64, 0usize); m + 1];
    for (i, &r) in picture.regions.iter().enumerate() {
        if r > 0 {
            let s = &mut sums[r as usize];
            s.0 += (i / w) as f64 + 0.5;
            s.1 += (i % w) as f64 + 0.5;
            s.2 += 1;
        }
    }
    let centre = |r: u32| {
        let s = sums[r as usize];
        (s.1 / s.2.max(1) as f64, s.0 / s.2.max(1) as f64)
    };
    // Text and strokes scale with the map so they read the same on a 40x40 and an 800x500 map.
    let unit = (w.max(h) as f64 / 120.0).max(0.5);
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="{}" height="{}">"#,
        (w as f64 * 1200.0 / w.max(h) as f64).round(),
        (h as f64 * 1200.0 / w.max(h) as f64).round()
    );
    let data = base64::engine::general_purpose::STANDARD.encode(png);
    let _ = writeln!(svg, r#"<image width="{w}" height="{h}" style="image-rendering:pixelated" href="data:image/png;base64,{data}"/>"#);
    let _ = writeln!(svg, r#"<g stroke="black" stroke-width="{:.2}" fill="none">"#, unit * 0.4);
    for &(a, b, door) in picture.edges {
        if a as usize > m || b as usize > m {
            continue;
        }
        let ((x1, y1), (x2, y2)) = (centre(a), centre(b));
        let dash = if door { String::new() } else { format!(r#" stroke-dasharray="{:.2}""#, unit * 1.5) };
        let _ = writeln!(svg, r#"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}"{dash}/>"#);
    }
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(svg, r#"<g font-family="sans-serif" font-size="{:.2}" text-anchor="middle">"#, unit * 3.0);
    for r in 1..=m as u32 {
        if sums[r as usize].2 == 0 {
            continue;
        }
        let (x, y) = centre(r);
        let _ = writeln!(
            svg,
            r#"<circle cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="white" stroke="black" stroke-width="{:.2}"/>"#,
            unit * 2.2,
            unit * 0.3
        );
        let _ = writeln!(svg, r#"<text x="{x:.2}" y="{:.2}">{r}</text>"#, y + unit);
    }
    let _ = writeln!(svg, "</g>");
    let _ = writeln!(svg, r#"<g stroke="black" stroke-width="{:.2}">"#, unit * 0.6);
    for &(row, col) in picture.robots {
        let (x, y) = (col as f64 + 0.5, row as f64 + 0.5);
        let d = unit * 2.0;
        let _ = writeln!(
            svg,
            r#"<path d="M{:.2} {:.2}L{:.2} {:.2}M{:.2} {:.2}L{:.2} {:.2}"/>"#,
            x - d,
            y - d,
            x + d,
            y + d,
            x - d,
            y + d,
            x + d,
            y - d
        );
    }
    let _ = writeln!(svg, "</g>\n</svg>");
    svg
}

fn dimension(n: usize) -> anyhow::Result<u32> {
    u32::try_from(n).map_err(|_| anyhow::anyhow!("a map side of {n} cells is too large for an image"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_images_round_trip_through_sixteen_bits() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.png");
        let labels = vec![0, 1, 2, 300, 65535, 7];
        write_label_png(&path, 2, 3, &labels).unwrap();
        assert_eq!(read_label_png(&path, 2, 3).unwrap(), labels);
        assert!(read_label_png(&path, 3, 2).is_err(), "the map's size is checked");
        assert!(write_label_png(&path, 1, 1, &[70000]).is_err());
    }

    #[test]
    fn the_svg_draws_every_region_and_edge() {
        let free = vec![true; 6];
        let parts = vec![1, 1, 1, 2, 2, 2];
        let regions = vec![1, 1, 2, 3, 3, 3];
        let picture = Picture {
            height: 2,
            width: 3,
            free: &free,
            parts: &parts,
            regions: &regions,
            edges: &[(1, 2, true), (2, 3, false)],
            robots: &[(0, 0), (1, 2)],
        };
        let svg = partition_svg(&picture, &[1, 2, 3]);
        assert_eq!(svg.matches("<text").count(), 3);
        assert_eq!(svg.matches("<line").count(), 2);
        assert_eq!(svg.matches("stroke-dasharray").count(), 1);
        assert_eq!(svg.matches("<path").count(), 2);
        let image = partition_image(&picture).unwrap();
        assert_ne!(image.get_pixel(0, 0), image.get_pixel(0, 1), "parts have different colours");
    }
}
