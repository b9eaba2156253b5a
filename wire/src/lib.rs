//! What the processes of a fleet say to each other, how it is framed, and how it travels.
//!
//! - [`messages`]: one module per direction (`robot_to_robot`, `robot_to_world`, ...), in the
//!   style of dora, all gathered in the closed [`Message`] enum.
//! - [`frame`]: the one encode/decode entry point: a versioned header and a postcard body. A
//!   frame from a peer speaking another protocol version is rejected with a clear error.
//! - [`transport`]: a [`transport::Mailbox`] per process, over iceoryx2 (same host) or TCP
//!   (across hosts), behind one interface.
//!
//! Nothing here decides anything: coordination logic lives in `coord`. Nor does anything here
//! start a process: the command-line flags, logging and exit codes of the fleet's binaries are in
//! `fleet-process`, so `wire` has no clap or log subscriber (`tests/tests/architecture.rs`).

pub mod endpoint;
pub mod frame;
pub mod messages;
pub mod transport;

pub use endpoint::Endpoint;
pub use frame::{decode, encode, Envelope, FrameError, PROTOCOL_VERSION};
pub use messages::Message;
