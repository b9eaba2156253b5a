//! Wire messages, framing and transports.
pub mod transport;
