//! The stock e-puck SerCom protocol, ASCII mode: what the bridge sends and how it reads the
//! answers (thesis 3.6.2.1 used an asynchronous variant, BTCom, that was never published).
//!
//! A request is one line, an upper-case command letter and comma-separated integer arguments,
//! ended by a carriage return (`D,200,-200\r`). The firmware answers with one line that starts
//! with the same letter in lower case and ends in `\r\n` (`d`, `q,1032,-77`); a letter it does
//! not know gets `z,Command not found`. After `R` the robot restarts and prints its banner, and
//! some firmware builds print a second line after the version; the link skips lines that do not
//! start with the letter it waits for ([`Reply::answers`]).
//!
//! The subset the bridge needs, with the firmware's units:
//!
//! | request | meaning | reply |
//! |---|---|---|
//! | `D,l,r` | wheel speeds, steps/s, −1000..1000 | `d` |
//! | `E` | read wheel speeds | `e,l,r` |
//! | `N` | read the proximity sensors | `n,v0,...,v7[,...]` (8 on every e-puck, some builds send 10) |
//! | `Q` | read the step counters | `q,l,r` (signed 16-bit, wrapping) |
//! | `P,l,r` | set the step counters | `p` |
//! | `S` | stop the wheels | `s` |
//! | `V` | firmware version | `v,<text>` |
//! | `R` | reset | `r`, then the banner |
//!
//! Everything here is parsing and formatting; bytes from the robot never panic it.

use thiserror::Error;

/// The fastest wheel speed the firmware accepts, steps per second.
pub const MAX_WHEEL_SPEED: i32 = 1000;

/// The longest line either side sends; a longer one is an error, not an allocation.
pub const MAX_LINE: usize = 256;

/// Proximity sensors every e-puck reports.
pub const PROXIMITY_SENSORS: usize = 8;

/// A request to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// `D,l,r`: set the wheel speeds (steps/s, clamped to ±[`MAX_WHEEL_SPEED`] when formatted).
    SetSpeed {
        /// Left wheel.
        left: i32,
        /// Right wheel.
        right: i32,
    },
    /// `E`: read the wheel speeds.
    ReadSpeed,
    /// `N`: read the proximity sensors.
    ReadProximity,
    /// `Q`: read the step counters.
    ReadSteps,
    /// `P,l,r`: set the step counters.
    SetSteps {
        /// Left counter.
        left: i16,
        /// Right counter.
        right: i16,
    },
    /// `S`: stop.
    Stop,
    /// `V`: the firmware's version.
    Version,
    /// `R`: reset the robot.
    Reset,
}

impl Request {
    /// The command letter.
    pub fn letter(&self) -> char {
        match self {
            Request::SetSpeed { .. } => 'D',
            Request::ReadSpeed => 'E',
            Request::ReadProximity => 'N',
            Request::ReadSteps => 'Q',
            Request::SetSteps { .. } => 'P',
            Request::Stop => 'S',
            Request::Version => 'V',
            Request::Reset => 'R',
        }
    }

    /// The request line, carriage return included. Wheel speeds are clamped to the firmware's
    /// range, so no caller can command more than the robot allows.
    pub fn line(&self) -> String {
        let clamp = |speed: i32| speed.clamp(-MAX_WHEEL_SPEED, MAX_WHEEL_SPEED);
        match *self {
            Request::SetSpeed { left, right } => format!("D,{},{}\r", clamp(left), clamp(right)),
            Request::SetSteps { left, right } => format!("P,{left},{right}\r"),
            other => format!("{}\r", other.letter()),
        }
    }

    /// Reads a request line as the firmware does (the emulator's side): the letter in either
    /// case, its arguments, surrounding whitespace and line ends ignored.
    pub fn parse(line: &str) -> Result<Request, SercomError> {
        let line = checked(line)?;
        let mut fields = line.split(',');
        let head = fields.next().unwrap_or_default();
        let mut chars = head.chars();
        let (Some(letter), None) = (chars.next(), chars.next()) else {
            return Err(SercomError::UnknownCommand(head.to_owned()));
        };
        let args: Vec<&str> = fields.collect();
        let request = match letter.to_ascii_uppercase() {
            'D' => {
                let [left, right] = two_numbers(&args)?;
                Request::SetSpeed { left, right }
            }
            'P' => {
                let [left, right] = two_numbers(&args)?;
                Request::SetSteps { left: wrap16(left), right: wrap16(right) }
            }
            'E' => Request::ReadSpeed,
            'N' => Request::ReadProximity,
            'Q' => Request::ReadSteps,
            'S' => Request::Stop,
            'V' => Request::Version,
            'R' => Request::Reset,
            _ => return Err(SercomError::UnknownCommand(head.to_owned())),
        };
        Ok(request)
    }
}

/// A reply from the robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// The one-letter acknowledgement of `D`, `P`, `S` and `R`.
    Done,
    /// `e,l,r`.
    Speed {
        /// Left wheel, steps/s.
        left: i32,
        /// Right wheel, steps/s.
        right: i32,
    },
    /// `n,...`: the proximity readings, at least [`PROXIMITY_SENSORS`] of them.
    Proximity(Vec<i32>),
    /// `q,l,r`: the raw (wrapping) step counters.
    Steps {
        /// Left counter.
        left: i16,
        /// Right counter.
        right: i16,
    },
    /// `v,<text>`.
    Version(String),
}

impl Reply {
    /// Whether `line` is the firmware's answer to `request` (starts with its letter in lower
    /// case) or its refusal (`z`), rather than a banner or an extra line the link should skip.
    pub fn answers(request: &Request, line: &str) -> bool {
        let head = line.trim_start().chars().next();
        head == Some(request.letter().to_ascii_lowercase()) || head == Some('z')
    }

    /// Reads the firmware's answer to `request`.
    pub fn parse(request: &Request, line: &str) -> Result<Reply, SercomError> {
        let line = checked(line)?;
        let expected = request.letter().to_ascii_lowercase();
        let mut fields = line.split(',');
        let head = fields.next().unwrap_or_default();
        if head == "z" {
            return Err(SercomError::Refused { request: request.letter() });
        }
        if head.len() != 1 || !head.starts_with(expected) {
            return Err(SercomError::WrongReply { expected, line: line.to_owned() });
        }
        let args: Vec<&str> = fields.collect();
        let reply = match request {
            Request::SetSpeed { .. } | Request::SetSteps { .. } | Request::Stop | Request::Reset => Reply::Done,
            Request::ReadSpeed => {
                let [left, right] = two_numbers(&args)?;
                Reply::Speed { left, right }
            }
            Request::ReadSteps => {
                let [left, right] = two_numbers(&args)?;
                if !(i32::from(i16::MIN)..=i32::from(i16::MAX)).contains(&left)
                    || !(i32::from(i16::MIN)..=i32::from(i16::MAX)).contains(&right)
                {
                    return Err(SercomError::OutOfRange { field: "step counter", line: line.to_owned() });
                }
                // In range, checked just above.
                Reply::Steps { left: left as i16, right: right as i16 }
            }
            Request::ReadProximity => {
                if args.len() < PROXIMITY_SENSORS {
                    return Err(SercomError::TooFewValues { expected: PROXIMITY_SENSORS, got: args.len() });
                }
                Reply::Proximity(args.iter().map(|text| number(text)).collect::<Result<_, _>>()?)
            }
            Request::Version => Reply::Version(args.join(",").trim().to_owned()),
        };
        Ok(reply)
    }
}

/// What is wrong with a line.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SercomError {
    /// An empty line.
    #[error("empty line")]
    Empty,
    /// A line longer than [`MAX_LINE`].
    #[error("line of {0} bytes is longer than the {MAX_LINE} allowed")]
    TooLong(usize),
    /// A request letter the firmware does not know.
    #[error("unknown command {0:?}")]
    UnknownCommand(String),
    /// The robot answered `z`: it does not know the command.
    #[error("the robot does not know the command {request:?} (it answered z)")]
    Refused {
        /// The request's letter.
        request: char,
    },
    /// The reply does not start with the request's letter.
    #[error("expected a reply starting with {expected:?}, got {line:?}")]
    WrongReply {
        /// The letter expected.
        expected: char,
        /// The line received.
        line: String,
    },
    /// A field that is not an integer.
    #[error("{0:?} is not an integer")]
    NotANumber(String),
    /// Fewer values than the command carries.
    #[error("expected {expected} values, got {got}")]
    TooFewValues {
        /// How many.
        expected: usize,
        /// How many came.
        got: usize,
    },
    /// A value outside its type's range.
    #[error("{field} out of range in {line:?}")]
    OutOfRange {
        /// Which value.
        field: &'static str,
        /// The line.
        line: String,
    },
}

/// The line without its line end and surrounding blanks, bounded and non-empty.
fn checked(line: &str) -> Result<&str, SercomError> {
    if line.len() > MAX_LINE {
        return Err(SercomError::TooLong(line.len()));
    }
    let line = line.trim();
    if line.is_empty() {
        return Err(SercomError::Empty);
    }
    Ok(line)
}

fn number(text: &str) -> Result<i32, SercomError> {
    text.trim().parse().map_err(|_| SercomError::NotANumber(text.trim().to_owned()))
}

fn two_numbers(args: &[&str]) -> Result<[i32; 2], SercomError> {
    match args {
        [a, b, ..] => Ok([number(a)?, number(b)?]),
        _ => Err(SercomError::TooFewValues { expected: 2, got: args.len() }),
    }
}

/// The firmware keeps counters in 16-bit integers; a larger value wraps as it would there.
fn wrap16(value: i32) -> i16 {
    value as i16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_format_as_the_firmware_reads_them() {
        assert_eq!(Request::SetSpeed { left: 200, right: -200 }.line(), "D,200,-200\r");
        assert_eq!(Request::SetSpeed { left: 5000, right: -5000 }.line(), "D,1000,-1000\r");
        assert_eq!(Request::SetSteps { left: 0, right: -3 }.line(), "P,0,-3\r");
        assert_eq!(Request::ReadSteps.line(), "Q\r");
        for request in [
            Request::SetSpeed { left: 1, right: 2 },
            Request::ReadSpeed,
            Request::ReadProximity,
            Request::ReadSteps,
            Request::SetSteps { left: 7, right: -7 },
            Request::Stop,
            Request::Version,
            Request::Reset,
        ] {
            assert_eq!(Request::parse(&request.line()), Ok(request));
        }
        assert_eq!(Request::parse("d,3,4\r\n"), Ok(Request::SetSpeed { left: 3, right: 4 }));
    }

    #[test]
    fn replies_are_read_and_bad_ones_named() {
        assert_eq!(Reply::parse(&Request::ReadSteps, "q,1032,-77\r\n"), Ok(Reply::Steps { left: 1032, right: -77 }));
        assert_eq!(Reply::parse(&Request::Stop, "s\r\n"), Ok(Reply::Done));
        assert_eq!(Reply::parse(&Request::ReadProximity, "n,1,2,3,4,5,6,7,8,9,10"), Ok(Reply::Proximity((1..=10).collect())));
        assert_eq!(
            Reply::parse(&Request::Version, "v,Version 1.2.2 August 2008 GCtronic\r\n"),
            Ok(Reply::Version("Version 1.2.2 August 2008 GCtronic".into()))
        );
        assert_eq!(Reply::parse(&Request::ReadSteps, "z,Command not found\r\n"), Err(SercomError::Refused { request: 'Q' }));
        assert_eq!(Reply::parse(&Request::ReadProximity, "n,1,2,3"), Err(SercomError::TooFewValues { expected: 8, got: 3 }));
        assert!(matches!(Reply::parse(&Request::ReadSteps, "q,40000,0"), Err(SercomError::OutOfRange { .. })));
        assert!(matches!(Reply::parse(&Request::ReadSteps, "e,1,2"), Err(SercomError::WrongReply { .. })));
        assert!(matches!(Reply::parse(&Request::ReadSpeed, "e,1,x"), Err(SercomError::NotANumber(_))));
        assert_eq!(Reply::parse(&Request::Stop, "  \r\n"), Err(SercomError::Empty));
        assert!(Reply::answers(&Request::Version, "v,whatever"));
        assert!(!Reply::answers(&Request::Version, "HW version: 1"));
        assert!(!Reply::answers(&Request::Reset, "\u{c}\u{7} WELCOME to the SerCom protocol"));
    }

    proptest::proptest! {
        #[test]
        fn no_line_panics_either_parser(line in ".{0,300}") {
            let _ = Request::parse(&line);
            for request in [Request::ReadSteps, Request::ReadProximity, Request::Version, Request::Stop, Request::ReadSpeed] {
                let _ = Reply::parse(&request, &line);
            }
        }
    }
}
