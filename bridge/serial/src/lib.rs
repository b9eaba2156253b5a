//! The serial link to an e-puck (the IO half of the robot bridge; the protocol is the IO-free
//! `bridge` crate): one SerCom request at a time, its reply read within a time
//! limit ([`bridge::sercom`] for the protocol). The same code talks to a real robot over
//! Bluetooth SPP (`/dev/rfcomm0`) or USB serial and to `orchestrator bridge emulate`'s
//! pseudo-terminal.
//!
//! A robot-node started by the orchestrator does not open the port itself: the bridge process
//! `orchestrator bridge hold` holds it and relays the node's lines from a Unix socket
//! ([`connect`]); the link above the byte stream is the same [`SercomLink`] either way.
//!
//! Serial settings: 115200 baud, 8 data bits, no parity, 1 stop bit, no flow control (over
//! Bluetooth SPP the baud rate is nominal; the radio sets the pace).

use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use bridge::sercom::{Reply, Request, SercomError, MAX_LINE};
use thiserror::Error;

/// The baud rate of the e-puck's serial port.
pub const BAUD: u32 = 115_200;

/// Lines the link skips while waiting for an answer (a banner after `R`, a second version line)
/// before it gives up: a robot that chatters without answering is as good as silent.
const MAX_SKIPPED_LINES: usize = 8;

/// What went wrong on the link.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The port could not be opened.
    #[error("cannot open the serial port {port}: {reason}")]
    Open {
        /// The port.
        port: String,
        /// Why.
        reason: serialport::Error,
    },
    /// The bridge process's socket could not be reached.
    #[error("cannot connect to the bridge process at {socket}: {source}")]
    Connect {
        /// The socket's path.
        socket: String,
        /// Why.
        source: std::io::Error,
    },
    /// Reading or writing failed.
    #[error("serial IO on {port}: {source}")]
    Io {
        /// The port.
        port: String,
        /// Why.
        source: std::io::Error,
    },
    /// No answer in time.
    #[error("{port}: no answer to {request:?} within {limit:?}")]
    Silent {
        /// The port.
        port: String,
        /// The request's letter.
        request: char,
        /// The time limit.
        limit: Duration,
    },
    /// An answer that is not SerCom.
    #[error("{port}: bad answer to {request:?}: {source}")]
    Protocol {
        /// The port.
        port: String,
        /// The request's letter.
        request: char,
        /// What is wrong with it.
        source: SercomError,
    },
}

/// A SerCom link over any byte stream (a serial port in practice).
pub struct SercomLink<P> {
    port: P,
    name: String,
    reply_limit: Duration,
    pending: Vec<u8>,
}

impl<P> std::fmt::Debug for SercomLink<P> {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.debug_struct("SercomLink").field("port", &self.name).field("reply_limit", &self.reply_limit).finish()
    }
}

/// Opens `port` with the e-puck's settings.
pub fn open(port: &Path, reply_limit: Duration) -> Result<SercomLink<Box<dyn serialport::SerialPort>>, LinkError> {
    let serial = open_port(port)?;
    Ok(SercomLink::new(Box::new(serial), port.display().to_string(), reply_limit))
}

/// Opens `port` with the e-puck's settings, as the serial port itself (for a process that reads
/// it without a [`SercomLink`], as the bridge process does). Opened for this process alone: a
/// second opener is refused while it is held.
pub fn open_port(port: &Path) -> Result<serialport::TTYPort, LinkError> {
    let name = port.display().to_string();
    serialport::new(name.clone(), BAUD)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        // Each read waits at most this long, so a request's time limit is kept to within it.
        .timeout(Duration::from_millis(20))
        .open_native()
        .map_err(|source| LinkError::Open { port: name, reason: source })
}

/// Connects to the bridge process holding a robot's port at `socket` (`orchestrator bridge
/// hold --listen SOCKET`): a link whose lines the bridge relays to the robot unchanged.
pub fn connect(socket: &Path, reply_limit: Duration) -> Result<SercomLink<BridgeSocket>, LinkError> {
    let name = socket.display().to_string();
    let stream = std::os::unix::net::UnixStream::connect(socket).map_err(|source| LinkError::Connect { socket: name.clone(), source })?;
    // Each read waits at most this long, as on a serial port.
    stream.set_read_timeout(Some(Duration::from_millis(20))).map_err(|source| LinkError::Connect { socket: name.clone(), source })?;
    Ok(SercomLink::new(BridgeSocket(stream), name, reply_limit))
}

/// The node's end of a bridge process's socket. The end of the stream is an error here (the
/// bridge closed the session: it stopped the robot), where a serial port that has nothing to
/// say merely times out.
#[derive(Debug)]
pub struct BridgeSocket(std::os::unix::net::UnixStream);

impl Read for BridgeSocket {
    fn read(&mut self, buffer: &mut [u8]) -> std::io::Result<usize> {
        match self.0.read(buffer)? {
            0 if !buffer.is_empty() => Err(std::io::Error::new(
                std::io::ErrorKind::ConnectionAborted,
                "the bridge process closed the connection (it has stopped the robot)",
            )),
            read => Ok(read),
        }
    }
}

impl Write for BridgeSocket {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.write(bytes)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

impl<P: Read + Write> SercomLink<P> {
    /// A link over `port` (whose reads must time out, or a silent robot blocks the caller).
    pub fn new(port: P, name: String, reply_limit: Duration) -> Self {
        Self { port, name, reply_limit, pending: Vec::new() }
    }

    /// Sends `request` and returns its reply.
    pub fn request(&mut self, request: Request) -> Result<Reply, LinkError> {
        let io = |source| LinkError::Io { port: self.name.clone(), source };
        self.port.write_all(request.line().as_bytes()).map_err(io)?;
        self.port.flush().map_err(|source| LinkError::Io { port: self.name.clone(), source })?;
        let deadline = Instant::now() + self.reply_limit;
        let mut skipped = 0;
        loop {
            while let Some(line) = self.next_line() {
                if line.trim().is_empty() {
                    continue;
                }
                if Reply::answers(&request, &line) {
                    return Reply::parse(&request, &line).map_err(|source| LinkError::Protocol {
                        port: self.name.clone(),
                        request: request.letter(),
                        source,
                    });
                }
                tracing::debug!(port = %self.name, line = %line.trim(), "skipped a line that does not answer the request");
                skipped += 1;
                if skipped > MAX_SKIPPED_LINES {
                    return Err(self.silent(request));
                }
            }
            if Instant::now() >= deadline {
                return Err(self.silent(request));
            }
            let mut buffer = [0u8; 256];
            match self.port.read(&mut buffer) {
                Ok(0) => {}
                Ok(read) => {
                    self.pending.extend_from_slice(&buffer[..read]);
                    if self.pending.len() > 4 * MAX_LINE && !self.pending.contains(&b'\n') {
                        return Err(LinkError::Protocol {
                            port: self.name.clone(),
                            request: request.letter(),
                            source: SercomError::TooLong(self.pending.len()),
                        });
                    }
                }
                Err(error) if error.kind() == std::io::ErrorKind::TimedOut || error.kind() == std::io::ErrorKind::WouldBlock => {}
                // A wait with a time limit returns EINTR after the process was stopped and
                // continued (SIGSTOP, SIGCONT), signal handler or not: not a fault of the link.
                Err(error) if error.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => return Err(LinkError::Io { port: self.name.clone(), source }),
            }
        }
    }

    /// Stops the robot, whatever state the link is in (the last thing a bridge sends).
    pub fn stop(&mut self) -> Result<(), LinkError> {
        self.request(Request::Stop).map(|_| ())
    }

    fn silent(&self, request: Request) -> LinkError {
        LinkError::Silent { port: self.name.clone(), request: request.letter(), limit: self.reply_limit }
    }

    /// The next complete line received (ended by LF), without its line end.
    fn next_line(&mut self) -> Option<String> {
        let end = self.pending.iter().position(|&byte| byte == b'\n')?;
        let line: Vec<u8> = self.pending.drain(..=end).collect();
        Some(String::from_utf8_lossy(&line).trim_end_matches(['\r', '\n']).to_owned())
    }
}
