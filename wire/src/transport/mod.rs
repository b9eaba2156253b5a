//! Transports.
pub mod iceoryx2;
