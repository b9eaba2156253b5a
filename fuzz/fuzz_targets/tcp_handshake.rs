//! Coverage-guided fuzzing of `checks/tcp_handshake.rs` (the same check `cargo test` replays the
//! corpus through): `cargo +nightly fuzz run tcp_handshake` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/tcp_handshake.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
