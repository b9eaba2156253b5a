//! The `localizer` command line over the IO-free `localizer` library: file and stdin reading,
//! argument parsing and printing live here, so the library's dependency list stays free of
//! clap (tests/tests/architecture.rs, `localizer_is_io_free`).
//!
//! Every failure is an error naming the file (exit code 2 from `main`), never a panic: an
//! unreadable or undecodable image, a truncated raw frame on stdin, a frame whose size is not
//! the calibration's.

pub mod serve;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use localizer::calibrate::{learn, Calibration, KnownFrame};
use localizer::{marker_svg, render, Arena, CameraModel, Configuration, Frame, FrameHeader, FrameRef, Localizer, MarkerGeometry};
use localizer::{MarkerId, MarkerPose, MarkerSet, Realism};

/// The overhead-camera localizer (thesis 3.6.1).
#[derive(Debug, Parser)]
#[command(name = "localizer", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Decode frames (PNG or PPM files, a directory of them, or `-` for stdin) and print one
    /// configuration per frame.
    Decode(DecodeArgs),
    /// Write a printable SVG of a marker.
    Marker(MarkerArgs),
    /// Learn a calibration from frames of markers at known poses; each FRAME needs its poses
    /// beside it as FRAME-without-extension.poses.json (what `render` writes).
    Calibrate(CalibrateArgs),
    /// Render a frame of markers (for tests and docs) as PNG, with its poses beside it.
    Render(RenderArgs),
    /// The localizer process of a live camera run: decode the world-server's frames from
    /// shared memory and send each configuration to the robots (started by the orchestrator).
    Serve(serve::ServeArgs),
}

#[derive(Debug, Args)]
struct DecodeArgs {
    /// Image files, directories (their .png/.ppm/.pnm files in name order) or `-` (stdin).
    #[arg(required = true)]
    inputs: Vec<String>,
    /// A calibration file (from `localizer calibrate`); without it any frame size is accepted
    /// and the frame is taken to span a 2 m wide arena from the origin, with square pixels.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// One JSON line per frame.
    #[arg(long)]
    json: bool,
    /// Raw RGB8 frames on stdin of this width (with --height); without them stdin holds one image file.
    #[arg(long, requires = "height")]
    width: Option<u32>,
    /// Raw RGB8 frames on stdin of this height (with --width).
    #[arg(long, requires = "width")]
    height: Option<u32>,
}

#[derive(Debug, Args)]
struct MarkerArgs {
    /// The marker id, 0 to c²-1.
    #[arg(long)]
    id: u32,
    /// Where to write the SVG.
    #[arg(long)]
    out: PathBuf,
    /// The number of identity colours c (3: 9 ids; 4: 16; 5: 25).
    #[arg(long, default_value_t = 3)]
    colours: u8,
}

#[derive(Debug, Args)]
struct CalibrateArgs {
    /// Frames of markers at known poses.
    #[arg(required = true)]
    frames: Vec<PathBuf>,
    /// Where to write the calibration (JSON).
    #[arg(long)]
    out: PathBuf,
    /// The floor rectangle the frame roughly spans, `x0,y0,width,height` in metres (the starting
    /// guess; default: 2 m wide from the origin).
    #[arg(long, value_parser = parse_arena)]
    arena: Option<Arena>,
    /// The number of identity colours c.
    #[arg(long, default_value_t = 3)]
    colours: u8,
}

#[derive(Debug, Args)]
struct RenderArgs {
    /// Where to write the PNG; the poses go beside it as .poses.json.
    #[arg(long)]
    out: PathBuf,
    /// A JSON list of poses: `[{"id":0,"x_m":0.5,"y_m":0.4,"heading_rad":0.0}, ...]`.
    #[arg(long, conflicts_with = "circle")]
    poses: Option<PathBuf>,
    /// Instead of --poses: N robots evenly on a circle filling 70% of the arena, facing along it.
    #[arg(long)]
    circle: Option<u32>,
    /// Frame width.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Frame height.
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// The floor rectangle the frame spans, `x0,y0,width,height` in metres (default: 2 m wide).
    #[arg(long, value_parser = parse_arena)]
    arena: Option<Arena>,
    /// A realism preset: clean, noise, blur, lighting, tilt, lens, crop, all.
    #[arg(long, default_value = "clean")]
    realism: String,
    /// The realism seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The frame's sequence number (selects the noise).
    #[arg(long, default_value_t = 0)]
    sequence: u64,
    /// The number of identity colours c.
    #[arg(long, default_value_t = 3)]
    colours: u8,
    /// Also write the camera's exact calibration here.
    #[arg(long)]
    write_calibration: Option<PathBuf>,
}

fn parse_arena(text: &str) -> Result<Arena, String> {
    let values: Vec<f64> = text.split(',').map(|v| v.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match values[..] {
        [x0, y0, width_m, height_m] if width_m > 0.0 && height_m > 0.0 => Ok(Arena { x0, y0, width_m, height_m }),
        _ => Err("expected x0,y0,width,height with a positive width and height".into()),
    }
}

/// Runs one command.
///
/// # Errors
/// Anything that stops the command, with the file it concerns.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Decode(args) => decode(args),
        Command::Marker(args) => {
            let set = MarkerSet::new(args.colours)?;
            let svg = marker_svg(&set, &MarkerGeometry::default(), MarkerId(args.id))?;
            std::fs::write(&args.out, svg).with_context(|| format!("writing {}", args.out.display()))
        }
        Command::Calibrate(args) => calibrate(args),
        Command::Render(args) => render_command(args),
        Command::Serve(args) => {
            let kind = args.transport.transport;
            // `run_process` prints its own error line and picks the exit code.
            let code = fleet_process::run_process("localizer", kind, serve::serve(args));
            if code != std::process::ExitCode::SUCCESS {
                std::process::exit(1);
            }
            Ok(())
        }
    }
}

fn poses_path(frame: &Path) -> PathBuf {
    frame.with_extension("poses.json")
}

fn print(out: &mut impl Write, config: &Configuration, json: bool) -> Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string(config)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "frame {} at {} ns: {} robots, {} unidentified",
        config.sequence,
        config.capture_time_ns,
        config.robots.len(),
        config.unidentified.len()
    )?;
    for r in &config.robots {
        writeln!(
            out,
            "  id {:>2}  x {:.4} m  y {:.4} m  heading {:6.2} deg  pixel ({:.1}, {:.1})",
            r.id.0,
            r.x_m,
            r.y_m,
            r.heading_rad.to_degrees(),
            r.pixel.0,
            r.pixel.1
        )?;
    }
    for u in &config.unidentified {
        writeln!(out, "  unidentified at pixel ({:.1}, {:.1}), x {:.4} m y {:.4} m: {:?}", u.pixel.0, u.pixel.1, u.x_m, u.y_m, u.reason)?;
    }
    Ok(())
}

fn decode(args: DecodeArgs) -> Result<()> {
    let mut localizer = match &args.calibration {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Localizer::new(Calibration::from_json(&text).with_context(|| format!("reading {}", path.display()))?)?
        }
        None => Localizer::uncalibrated(),
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut sequence = 0u64;
    for input in &args.inputs {
        if input == "-" {
            let mut stdin = std::io::stdin().lock();
            if let (Some(width), Some(height)) = (args.width, args.height) {
                let len = localizer::frame::frame_len(width, height)?;
                let mut buffer = vec![0u8; len];
                loop {
                    let got = read_full(&mut stdin, &mut buffer).context("reading raw frames from stdin")?;
                    if got == 0 {
                        break;
                    }
                    if got < len {
                        bail!("stdin: truncated raw frame {sequence}: got {got} of {len} bytes ({width}x{height} RGB8)");
                    }
                    // A raw stream from a camera has no capture time of its own: the time it was read.
                    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
                    let frame = FrameRef::new(FrameHeader { sequence, capture_time_ns: now, width, height, wall_time_ns: now }, &buffer)?;
                    let config = localizer.decode_ref(frame).with_context(|| format!("stdin frame {sequence}"))?;
                    print(&mut out, &config, args.json)?;
                    sequence += 1;
                }
            } else {
                let mut bytes = Vec::new();
                stdin.read_to_end(&mut bytes).context("reading stdin")?;
                let frame = Frame::from_image_bytes(&bytes, sequence, 0).context("stdin")?;
                print(&mut out, &localizer.decode(&frame).context("stdin")?, args.json)?;
                sequence += 1;
            }
            continue;
        }
        let path = Path::new(input);
        let files = if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("reading directory {}", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "ppm" | "pnm"))
                })
                .collect();
            files.sort();
            files
        } else {
            vec![path.to_path_buf()]
        };
        for file in files {
            let bytes = std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let frame = Frame::from_image_bytes(&bytes, sequence, 0).with_context(|| format!("decoding {}", file.display()))?;
            let config = localizer.decode(&frame).with_context(|| format!("{}", file.display()))?;
            print(&mut out, &config, args.json)?;
            sequence += 1;
        }
    }
    Ok(())
}

/// Reads until `buffer` is full or the input ends; the number of bytes read.
fn read_full(input: &mut impl Read, buffer: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buffer.len() {
        match input.read(&mut buffer[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

fn read_poses(path: &Path) -> Result<Vec<MarkerPose>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a JSON list of poses", path.display()))
}

fn calibrate(args: CalibrateArgs) -> Result<()> {
    let mut known = Vec::new();
    for path in &args.frames {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let frame = Frame::from_image_bytes(&bytes, known.len() as u64, 0).with_context(|| format!("decoding {}", path.display()))?;
        let markers = read_poses(&poses_path(path))?;
        known.push(KnownFrame { frame, markers });
    }
    let (width, height) = known.first().map_or((640, 480), |k| (k.frame.width(), k.frame.height()));
    let mut initial = match args.arena {
        Some(arena) => Calibration::spanning(width, height, arena),
        None => Calibration::default_for(width, height),
    };
    initial.markers = MarkerSet::new(args.colours)?;
    let (calibration, report) = learn(&known, &initial)?;
    std::fs::write(&args.out, calibration.to_json()).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

fn render_command(args: RenderArgs) -> Result<()> {
    let arena = args.arena.unwrap_or_else(|| Arena::default_for(args.width, args.height));
    let mut camera = CameraModel::new(args.width, args.height, arena);
    camera.markers = MarkerSet::new(args.colours)?;
    camera.realism = Realism::preset(&args.realism, args.seed)
        .with_context(|| format!("unknown realism preset {:?} (known: {})", args.realism, Realism::PRESETS.join(", ")))?;
    let poses = match (&args.poses, args.circle) {
        (Some(path), _) => read_poses(path)?,
        (None, Some(n)) => {
            let (cx, cy) = (arena.x0 + arena.width_m / 2.0, arena.y0 + arena.height_m / 2.0);
            let radius = 0.35 * arena.width_m.min(arena.height_m);
            (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * f64::from(k) / f64::from(n);
                    MarkerPose {
                        id: MarkerId(k),
                        x_m: cx + radius * a.cos(),
                        y_m: cy + radius * a.sin(),
                        heading_rad: a + std::f64::consts::FRAC_PI_2,
                    }
                })
                .collect()
        }
        (None, None) => bail!("render needs --poses FILE or --circle N"),
    };
    let frame = render(&camera, &poses, args.sequence, 0)?;
    std::fs::write(&args.out, frame.to_png()?).with_context(|| format!("writing {}", args.out.display()))?;
    let beside = poses_path(&args.out);
    std::fs::write(&beside, serde_json::to_string_pretty(&poses)?).with_context(|| format!("writing {}", beside.display()))?;
    if let Some(path) = &args.write_calibration {
        std::fs::write(path, Calibration::from_camera(&camera).to_json()).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
