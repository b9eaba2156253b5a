//! Coverage-guided fuzzing of `checks/bridge_protocol.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run bridge_protocol` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/bridge_protocol.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
