//! `orchestrator sweep`: many simulated runs over maps x algorithms x team sizes x seeds, and
//! what they add up to (thesis 4.9 and 5.9: Tables 4.1-4.3 and 5.1-5.3, figures 4.13-4.18 and
//! 5.8-5.16).
//!
//! [`stats`] holds the Wilcoxon signed-rank test, [`report`] the comparisons and report.md,
//! [`plot`] the SVG figures; the runner itself is in [`run`].

pub mod plot;
pub mod report;
pub mod run;
pub mod stats;
