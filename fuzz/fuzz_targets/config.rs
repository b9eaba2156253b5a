//! Coverage-guided fuzzing of `checks/config.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run config` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/config.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
