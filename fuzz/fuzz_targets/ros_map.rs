//! Coverage-guided fuzzing of `checks/ros_map.rs` (the same check `cargo test` replays the corpus
//! through): `cargo +nightly fuzz run ros_map` from `fuzz/`.

#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../checks/ros_map.rs"]
mod check;

fuzz_target!(|data: &[u8]| check::check(data));
