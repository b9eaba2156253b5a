//! Experiment files (`orchestrator sweep EXPERIMENT`): whatever the bytes, parsing returns, and
//! a file that parses names its mission and resolves to a plan or a named error, never a panic.

use std::path::Path;

use orchestrator::sweep::run::{mission, resolve, ExperimentFile, Mission, SweepFlags};

pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(file) = toml::from_str::<ExperimentFile>(text) else { return };
    let flags = SweepFlags::default();
    if let Ok(Mission::Coverage) = mission(Some(&file), &flags) {
        let _ = resolve(Some((Path::new("/nonexistent-fuzz-base/experiment.toml"), file)), &flags);
    }
}
