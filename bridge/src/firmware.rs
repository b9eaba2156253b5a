//! The stock e-puck firmware as a state machine: bytes of request lines in, reply bytes out, the
//! wheels moved by an explicit time step. `orchestrator bridge emulate` serves it on a
//! pseudo-terminal, so the bridge code under test is exactly the code a real e-puck meets.
//!
//! What it models of the real robot:
//! - SerCom's ASCII mode ([`crate::sercom`]): the letter in either case, a line ended by CR or LF,
//!   replies ended by `\r\n`, `z,Command not found` for anything else;
//! - the wheels: exact differential-drive kinematics at the commanded speeds (no acceleration
//!   limit: the e-puck's steppers reach a commanded speed within a few steps);
//! - the step counters: whole steps, signed 16-bit, wrapping;
//! - no watchdog: the last `D` runs until `S`, as on the stock firmware, unless
//!   [`FirmwareConfig::watchdog`] is set (then the wheels stop when no request has arrived for
//!   that long, the behaviour a lab would want and the stock firmware lacks);
//! - `R`: answers `r`, stops, zeroes the counters and prints the banner.
//!
//! What it does not model: the proximity sensors see nothing unless [`Firmware::set_proximity`]
//! says otherwise (the emulator has no obstacles of its own; a grid mission's sensing comes from
//! the map), wheel slip, and the Bluetooth link's latency.

use std::time::Duration;

use crate::odometry::Wheels;
use crate::sercom::{Request, SercomError, MAX_LINE, MAX_WHEEL_SPEED, PROXIMITY_SENSORS};
use crate::Pose;

/// The emulated robot's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareConfig {
    /// Its wheels.
    pub wheels: Wheels,
    /// Stop the wheels when no request arrived for this long (`None`: never, as stock).
    pub watchdog: Option<Duration>,
    /// The text after `v,`.
    pub version: String,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self { wheels: Wheels::EPUCK, watchdog: None, version: "Version 1.2.2 (emulated e-puck, stock SerCom)".to_owned() }
    }
}

/// The lines the firmware prints after a reset.
pub const BANNER: &str = "\u{c}\u{7} WELCOME to the SerCom protocol on e-Puck\r\n the EPFL education robot type \"H\" for help\r\n";

/// The emulated robot (module docs).
#[derive(Debug, Clone)]
pub struct Firmware {
    config: FirmwareConfig,
    pose: Pose,
    speed: [i32; 2],
    /// Steps travelled by each wheel since the counters were last set, with the fraction of a
    /// step not yet completed.
    steps: [f64; 2],
    proximity: [i32; PROXIMITY_SENSORS],
    since_request: Duration,
    line: Vec<u8>,
    overlong: bool,
}

impl Firmware {
    /// A robot standing still at `pose`, counters at zero.
    pub fn new(config: FirmwareConfig, pose: Pose) -> Self {
        Self {
            config,
            pose,
            speed: [0, 0],
            steps: [0.0, 0.0],
            proximity: [0; PROXIMITY_SENSORS],
            since_request: Duration::ZERO,
            line: Vec::new(),
            overlong: false,
        }
    }

    /// Moves the wheels for `dt` at the current speeds.
    pub fn advance(&mut self, dt: Duration) {
        if let Some(limit) = self.config.watchdog {
            let before = self.since_request;
            self.since_request += dt;
            if self.since_request > limit {
                // Drive only up to the watchdog's moment, then stop.
                let driven = limit.saturating_sub(before);
                self.drive(driven);
                self.speed = [0, 0];
                return;
            }
        }
        self.drive(dt);
    }

    fn drive(&mut self, dt: Duration) {
        let seconds = dt.as_secs_f64();
        let travelled = [f64::from(self.speed[0]) * seconds, f64::from(self.speed[1]) * seconds];
        let per_step = self.config.wheels.metres_per_step();
        self.pose = self.config.wheels.advance(self.pose, travelled[0] * per_step, travelled[1] * per_step);
        self.steps[0] += travelled[0];
        self.steps[1] += travelled[1];
    }

    /// Takes bytes from the serial line and returns the bytes the robot answers.
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        for &byte in bytes {
            if byte == b'\r' || byte == b'\n' {
                let line = std::mem::take(&mut self.line);
                if std::mem::take(&mut self.overlong) {
                    out.extend_from_slice(b"z,Command not found\r\n");
                } else if !line.is_empty() {
                    self.since_request = Duration::ZERO;
                    out.extend_from_slice(self.answer(&String::from_utf8_lossy(&line)).as_bytes());
                }
            } else if self.line.len() >= MAX_LINE {
                self.overlong = true;
            } else {
                self.line.push(byte);
            }
        }
        out
    }

    fn answer(&mut self, line: &str) -> String {
        let request = match Request::parse(line) {
            Ok(request) => request,
            Err(SercomError::Empty) => return String::new(),
            Err(_) => return "z,Command not found\r\n".to_owned(),
        };
        let clamp = |speed: i32| speed.clamp(-MAX_WHEEL_SPEED, MAX_WHEEL_SPEED);
        match request {
            Request::SetSpeed { left, right } => {
                self.speed = [clamp(left), clamp(right)];
                "d\r\n".to_owned()
            }
            Request::ReadSpeed => format!("e,{},{}\r\n", self.speed[0], self.speed[1]),
            Request::ReadProximity => {
                let values: Vec<String> = self.proximity.iter().map(i32::to_string).collect();
                format!("n,{}\r\n", values.join(","))
            }
            Request::ReadSteps => {
                let [left, right] = self.counters();
                format!("q,{left},{right}\r\n")
            }
            Request::SetSteps { left, right } => {
                self.steps = [f64::from(left), f64::from(right)];
                "p\r\n".to_owned()
            }
            Request::Stop => {
                self.speed = [0, 0];
                "s\r\n".to_owned()
            }
            Request::Version => format!("v,{}\r\n", self.config.version),
            Request::Reset => {
                self.speed = [0, 0];
                self.steps = [0.0, 0.0];
                format!("r\r\n{BANNER}")
            }
        }
    }

    /// The step counters as the firmware holds them: whole steps, wrapped to 16 bits.
    pub fn counters(&self) -> [i16; 2] {
        // Truncation to whole steps, then the 16-bit wrap of the firmware's `int` counters.
        self.steps.map(|steps| (steps.trunc() as i64) as i16)
    }

    /// Where the robot truly is.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The commanded wheel speeds, steps/s.
    pub fn wheel_speeds(&self) -> [i32; 2] {
        self.speed
    }

    /// What the proximity sensors report from now on.
    pub fn set_proximity(&mut self, values: [i32; PROXIMITY_SENSORS]) {
        self.proximity = values;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::odometry::Odometry;
    use crate::sercom::Reply;

    fn ask(robot: &mut Firmware, request: Request) -> Reply {
        let out = robot.receive(request.line().as_bytes());
        let text = String::from_utf8(out).unwrap();
        assert!(text.ends_with("\r\n"), "{text:?}");
        let line = text.lines().find(|line| Reply::answers(&request, line)).unwrap();
        Reply::parse(&request, line).unwrap()
    }

    #[test]
    fn it_answers_every_request_as_the_stock_firmware_and_refuses_others() {
        let mut robot = Firmware::new(FirmwareConfig::default(), Pose::new(0.0, 0.0, 0.0));
        assert!(matches!(ask(&mut robot, Request::Version), Reply::Version(text) if text.contains("Version")));
        assert_eq!(ask(&mut robot, Request::SetSpeed { left: 300, right: -2000 }), Reply::Done);
        assert_eq!(ask(&mut robot, Request::ReadSpeed), Reply::Speed { left: 300, right: -1000 });
        assert_eq!(ask(&mut robot, Request::ReadProximity), Reply::Proximity(vec![0; 8]));
        assert_eq!(ask(&mut robot, Request::Stop), Reply::Done);
        assert_eq!(robot.receive(b"X,1\r"), b"z,Command not found\r\n");
        assert_eq!(robot.receive(&[b'D'; 400]), b"");
        assert_eq!(robot.receive(b"\r"), b"z,Command not found\r\n");
        // Lower case and LF line ends are read too; a request split across reads is one request.
        assert_eq!(robot.receive(b"q"), b"");
        assert_eq!(robot.receive(b"\n"), b"q,0,0\r\n");
        let reset = String::from_utf8(robot.receive(b"R\r")).unwrap();
        assert!(reset.starts_with("r\r\n") && reset.contains("WELCOME"), "{reset:?}");
    }

    #[test]
    fn counters_wrap_like_the_firmware_and_odometry_follows_them() {
        let mut robot = Firmware::new(FirmwareConfig::default(), Pose::new(0.0, 0.0, 0.0));
        let mut odometry = Odometry::new(Wheels::EPUCK, robot.pose());
        odometry.update(0, 0);
        ask(&mut robot, Request::SetSpeed { left: 1000, right: 1000 });
        // 40 s at 1000 steps/s: 40,000 steps, past the 16-bit counter's 32,767, read each second.
        for _ in 0..40 {
            robot.advance(Duration::from_secs(1));
            let Reply::Steps { left, right } = ask(&mut robot, Request::ReadSteps) else { panic!() };
            odometry.update(left, right);
        }
        assert_eq!(robot.counters(), [(40_000i64) as i16; 2]);
        let (truth, estimate) = (robot.pose(), odometry.pose());
        assert!((truth.x - 40_000.0 * Wheels::EPUCK.metres_per_step()).abs() < 1e-9);
        assert!((truth.x - estimate.x).abs() < 1e-3, "{truth:?} {estimate:?}");
    }

    #[test]
    fn without_a_watchdog_the_last_speed_runs_on_and_with_one_it_stops() {
        let mut stock = Firmware::new(FirmwareConfig::default(), Pose::new(0.0, 0.0, 0.0));
        ask(&mut stock, Request::SetSpeed { left: 500, right: 500 });
        stock.advance(Duration::from_secs(10));
        assert_eq!(stock.wheel_speeds(), [500, 500]);
        let config = FirmwareConfig { watchdog: Some(Duration::from_millis(300)), ..FirmwareConfig::default() };
        let mut guarded = Firmware::new(config, Pose::new(0.0, 0.0, 0.0));
        ask(&mut guarded, Request::SetSpeed { left: 500, right: 500 });
        guarded.advance(Duration::from_secs(10));
        assert_eq!(guarded.wheel_speeds(), [0, 0]);
        let expected = 0.3 * 500.0 * Wheels::EPUCK.metres_per_step();
        assert!((guarded.pose().x - expected).abs() < 1e-9, "{:?}", guarded.pose());
    }
}
