//! Coverage-guided fuzzing of `checks/sercom_reply.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run sercom_reply` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/sercom_reply.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
