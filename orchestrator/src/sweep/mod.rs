//! `orchestrator sweep`: many simulated runs over maps x algorithms x team sizes x seeds, and
//! what they add up to (thesis 4.9 and 5.9: Tables 4.1-4.3 and 5.1-5.3, figures 4.13-4.18 and
//! 5.8-5.16).
//!
//! [`stats`] holds the Wilcoxon signed-rank test, [`report`] the comparisons and report.md,
//! [`plot`] the SVG figures; the runner itself is in [`run`]. [`formation`] is the sweep of the
//! formation mission (thesis 3.7: Tables 3.1-3.5, figures 3.19-3.24) on the same pieces, and
//! [`partition`] that of the partition mission (thesis 6.8.2: Tables 6.1-6.8).

pub mod formation;
pub mod partition;
pub mod plot;
pub mod report;
pub mod reproduce;
pub mod run;
pub mod shard;
pub mod stats;
