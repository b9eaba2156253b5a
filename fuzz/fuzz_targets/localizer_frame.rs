//! Coverage-guided fuzzing of `checks/localizer_frame.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run localizer_frame` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/localizer_frame.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
