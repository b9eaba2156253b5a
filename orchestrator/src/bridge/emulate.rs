//! `orchestrator bridge emulate`: an e-puck on a pseudo-terminal, for tests and demos without a
//! robot. It opens a pty pair, makes `--link PATH` a symbolic link to the device end a bridge
//! opens, and serves [`bridge::firmware::Firmware`] on the other end: the stock SerCom protocol
//! and the robot's own differential-drive kinematics, wheel speeds in, step counters out.
//!
//! Its clock can run `--speedup` times faster than the wall clock, so a test on a small map
//! stays short; the firmware is advanced by the scaled wall time that passed before each batch
//! of bytes is answered. It keeps the device end open itself, so a bridge may close the port
//! and open it again (a robot-node restarted) without the emulator noticing. Each time the
//! wheels start or stop it prints one JSON line (`{"wheels": [left, right], "at_s": S}`, steps/s
//! and seconds of its clock since it started), so a test or a user can watch the robot from
//! outside. SIGINT or SIGTERM ends it, removes the link, and prints the robot's true final pose
//! as one JSON line (`{"stopped": {"x_m", "y_m", "heading_rad", "wheel_speeds"}}`).

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use bridge::firmware::{Firmware, FirmwareConfig};
use bridge::Pose;
use serialport::SerialPort;

/// `orchestrator bridge emulate` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct EmulateFlags {
    /// Where to put the symbolic link to the emulated robot's serial device.
    #[arg(long)]
    pub link: PathBuf,
    /// Stop the wheels when no request arrived for this many milliseconds of the robot's
    /// clock (default: never, like the stock firmware).
    #[arg(long)]
    pub watchdog_ms: Option<u64>,
    /// The robot's clock runs this many times faster than the wall clock.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// The start pose `x,y,heading` (metres, metres, radians); default `0,0,1.5707963` (facing
    /// north, the y axis).
    #[arg(long, value_parser = parse_pose)]
    pub pose: Option<Pose>,
}

fn parse_pose(text: &str) -> Result<Pose, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|field| field.trim().parse::<f64>().map_err(|_| format!("{field:?} is not a number")))
        .collect::<Result<_, _>>()?;
    match values[..] {
        [x, y, heading] if values.iter().all(|value| value.is_finite()) => Ok(Pose::new(x, y, heading)),
        _ => Err(format!("expected x,y,heading (three finite numbers), got {text:?}")),
    }
}

/// Runs the emulator until SIGINT or SIGTERM.
pub fn execute(flags: &EmulateFlags) -> anyhow::Result<()> {
    if !(flags.speedup.is_finite() && flags.speedup > 0.0) {
        anyhow::bail!("--speedup must be a positive number, got {}", flags.speedup);
    }
    let (mut master, device) = serialport::TTYPort::pair().context("opening a pseudo-terminal pair")?;
    let device_path = device.name().context("the pseudo-terminal has no device name")?;
    match std::fs::symlink_metadata(&flags.link) {
        Ok(meta) if meta.file_type().is_symlink() => {
            std::fs::remove_file(&flags.link).with_context(|| format!("replacing the old link {}", flags.link.display()))?;
        }
        Ok(_) => anyhow::bail!("{} exists and is not a symbolic link; refusing to replace it", flags.link.display()),
        Err(_) => {}
    }
    std::os::unix::fs::symlink(&device_path, &flags.link).with_context(|| format!("linking {} to {device_path}", flags.link.display()))?;
    let _link = RemoveOnDrop(flags.link.clone());
    if !fleet_process::catch_exit_signals() {
        anyhow::bail!("cannot install the SIGINT/SIGTERM handlers the emulator needs to remove its link");
    }
    let config = FirmwareConfig { watchdog: flags.watchdog_ms.map(Duration::from_millis), ..FirmwareConfig::default() };
    let mut robot = Firmware::new(config, flags.pose.unwrap_or(Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2)));
    println!("emulating an e-puck on {} (device {device_path}), speed-up {}", flags.link.display(), flags.speedup);
    master.set_timeout(Duration::from_millis(10)).context("setting the pseudo-terminal's read timeout")?;
    let mut last = Instant::now();
    let mut buffer = [0u8; 512];
    let mut clock = Duration::ZERO;
    let mut was_moving = false;
    while !fleet_process::exit_signalled() {
        let read = match master.read(&mut buffer) {
            Ok(read) => read,
            Err(error) if error.kind() == std::io::ErrorKind::TimedOut || error.kind() == std::io::ErrorKind::WouldBlock => 0,
            Err(error) if error.kind() == std::io::ErrorKind::Interrupted => 0,
            Err(error) => return Err(error).context("reading the pseudo-terminal"),
        };
        let now = Instant::now();
        let step = now.duration_since(last).mul_f64(flags.speedup);
        robot.advance(step);
        clock += step;
        last = now;
        if read > 0 {
            let answer = robot.receive(&buffer[..read]);
            if !answer.is_empty() {
                master.write_all(&answer).context("answering on the pseudo-terminal")?;
            }
        }
        let wheels = robot.wheel_speeds();
        let moving = wheels != [0, 0];
        if moving != was_moving {
            was_moving = moving;
            println!("{}", serde_json::json!({ "wheels": wheels, "at_s": clock.as_secs_f64() }));
        }
    }
    // Where the robot truly ended, for a test or a user to compare with what the bridge believed.
    let pose = robot.pose();
    let wheels = robot.wheel_speeds();
    println!("{}", serde_json::json!({ "stopped": { "x_m": pose.x, "y_m": pose.y, "heading_rad": pose.heading, "wheel_speeds": wheels } }));
    drop(device);
    Ok(())
}

/// Removes the link when the emulator ends, however it ends short of a SIGKILL.
#[derive(Debug)]
struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
