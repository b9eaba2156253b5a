//! Coverage-guided fuzzing of `checks/experiment.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run experiment` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/experiment.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
