//! Live formation fleets: not written yet.

use crate::formation::config::FormationResolved;
use crate::formation::metrics::{FormationMetrics, FormationTraceLine};

/// Launches a live formation fleet.
pub async fn run(_resolved: &FormationResolved, _json: bool) -> anyhow::Result<(FormationMetrics, Vec<FormationTraceLine>)> {
    anyhow::bail!("live formation fleets are not available yet; use `orchestrator simulate --mission formation`")
}
