//! Coverage-guided fuzzing of `checks/frame.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run frame` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/frame.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
