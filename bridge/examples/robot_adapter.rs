//! An example robot adapter for the robot bridge protocol (docs/bridge-protocol.md): what a lab
//! writes to put its own robot behind a robot-node. This one has no hardware: its "robot" is a
//! point that drives straight to each goal at `--speed` metres per second (times `--speedup`),
//! so it doubles as a test peer. Replace `Robot` with calls to your robot's driver.
//!
//! ```text
//! cargo run -p bridge --example robot_adapter -- --listen 127.0.0.1:7400 [--speed 0.2] [--speedup 1] [--key-file FILE]
//! ```
//!
//! With `--key-file` (the fleet secret, the file the fleet runs with) every connection must
//! authenticate first (docs/bridge-protocol.md, "Authentication"): a node without the secret is
//! refused (`refused a node: ...` on stderr) and never drives the robot.
//!
//! It prints `listening on ADDR`, then one JSON line per arrival (`{"arrived":ID,"x_m":..,"y_m":..}`).
//! It serves one node at a time and waits for the next when one disconnects; it stops the robot
//! when the node is silent for `ROBOT_WATCHDOG_MS` or the connection closes.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};

use bridge::protocol::auth::{self, Session, NONCE_BYTES};
use bridge::protocol::{self, Decoder, FloorPose, NodeToRobot, RobotToNode, ROBOT_WATCHDOG_MS};

/// The robot: a point with a heading that drives straight at its goal.
struct Robot {
    pose: FloorPose,
    goal: Option<(u64, [f64; 2])>,
    speed_m_s: f64,
}

impl Robot {
    /// Moves for `dt`; returns the goal id when it arrives.
    fn advance(&mut self, dt: f64) -> Option<u64> {
        let (id, [x, y]) = self.goal?;
        let (dx, dy) = (x - self.pose.x_m, y - self.pose.y_m);
        let distance = dx.hypot(dy);
        let step = self.speed_m_s * dt;
        if distance <= step {
            self.pose.x_m = x;
            self.pose.y_m = y;
            self.goal = None;
            return Some(id);
        }
        self.pose.heading_rad = dy.atan2(dx);
        self.pose.x_m += dx / distance * step;
        self.pose.y_m += dy / distance * step;
        None
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let listen = flag("--listen").unwrap_or_else(|| "127.0.0.1:7400".into());
    let speed: f64 = flag("--speed").map(|s| s.parse()).transpose()?.unwrap_or(0.2);
    let speedup: f64 = flag("--speedup").map(|s| s.parse()).transpose()?.unwrap_or(1.0);
    // The secret is the file's bytes without surrounding whitespace, as the fleet reads it.
    let key: Option<Vec<u8>> = flag("--key-file").map(|path| std::fs::read(path).map(|bytes| bytes.trim_ascii().to_vec())).transpose()?;
    let listener = TcpListener::bind(&listen)?;
    println!("listening on {}", listener.local_addr()?);
    std::io::stdout().flush()?;
    let mut robot =
        Robot { pose: FloorPose { x_m: 0.0, y_m: 0.0, heading_rad: std::f64::consts::FRAC_PI_2 }, goal: None, speed_m_s: speed * speedup };
    for stream in listener.incoming() {
        if let Err(error) = serve(stream?, &mut robot, key.as_deref()) {
            eprintln!("node connection ended: {error}");
        }
        // Whatever ended the connection, the robot stops.
        robot.goal = None;
    }
    Ok(())
}

/// The adapter's side of the handshake: challenge, the node's proof checked, acceptance.
fn authenticate(stream: &mut TcpStream, decoder: &mut Decoder, key: &[u8]) -> Result<Session, Box<dyn std::error::Error>> {
    let mut nonce = [0u8; NONCE_BYTES];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut nonce)?;
    stream.write_all(&protocol::encode(&auth::challenge(nonce)))?;
    stream.set_read_timeout(Some(Duration::from_millis(ROBOT_WATCHDOG_MS)))?;
    let mut buffer = [0u8; 4096];
    let proof = loop {
        if let Some(message) = decoder.next_message::<NodeToRobot>(None)? {
            break message;
        }
        let read = stream.read(&mut buffer)?;
        if read == 0 {
            return Err("the node closed the connection during the handshake".into());
        }
        decoder.push(&buffer[..read]);
    };
    let NodeToRobot::Proof { nonce: node_nonce, mac } = proof else {
        return Err(format!("refused a node: it sent {proof:?}, not a proof (it has no fleet secret)").into());
    };
    let (accepted, session) = auth::accept(key, nonce, &node_nonce, &mac).map_err(|error| format!("refused a node: {error}"))?;
    stream.write_all(&protocol::encode(&accepted))?;
    Ok(session)
}

fn serve(mut stream: TcpStream, robot: &mut Robot, key: Option<&[u8]>) -> Result<(), Box<dyn std::error::Error>> {
    stream.set_nodelay(true)?;
    let mut decoder = Decoder::default();
    let mut session = key.map(|key| authenticate(&mut stream, &mut decoder, key)).transpose()?;
    stream.set_read_timeout(Some(Duration::from_millis(5)))?;
    let hello = RobotToNode::Hello { protocol: protocol::PROTOCOL.into(), version: protocol::VERSION, robot: "example point robot".into() };
    stream.write_all(&protocol::encode_on(session.as_mut(), &hello))?;
    let mut buffer = [0u8; 4096];
    let mut heard = Instant::now();
    let mut last = Instant::now();
    let mut last_pose = Instant::now();
    loop {
        match stream.read(&mut buffer) {
            Ok(0) => return Err("the node closed the connection".into()),
            Ok(read) => {
                heard = Instant::now();
                decoder.push(&buffer[..read]);
            }
            Err(error) if matches!(error.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(error) => return Err(error.into()),
        }
        while let Some(message) = decoder.next_message::<NodeToRobot>(session.as_mut())? {
            match message {
                NodeToRobot::Hello { protocol, version, rank } => {
                    protocol::check_version(&protocol, version)?;
                    eprintln!("driving for robot-node {rank}");
                }
                NodeToRobot::Origin { pose } => robot.pose = pose,
                NodeToRobot::Goal { id, x_m, y_m } => robot.goal = Some((id, [x_m, y_m])),
                NodeToRobot::Stop {} => robot.goal = None,
                NodeToRobot::Heartbeat {} => {}
                NodeToRobot::Proof { .. } => return Err("a proof after the handshake".into()),
            }
        }
        if heard.elapsed() > Duration::from_millis(ROBOT_WATCHDOG_MS) {
            return Err("the node went silent".into());
        }
        let now = Instant::now();
        let arrived = robot.advance(now.duration_since(last).as_secs_f64());
        last = now;
        if let Some(id) = arrived {
            stream.write_all(&protocol::encode_on(session.as_mut(), &RobotToNode::Arrived { id }))?;
            println!("{{\"arrived\":{id},\"x_m\":{},\"y_m\":{}}}", robot.pose.x_m, robot.pose.y_m);
            std::io::stdout().flush()?;
        } else if robot.goal.is_some() && last_pose.elapsed() > Duration::from_millis(50) {
            stream.write_all(&protocol::encode_on(session.as_mut(), &RobotToNode::Pose { pose: robot.pose }))?;
            last_pose = Instant::now();
        }
    }
}
