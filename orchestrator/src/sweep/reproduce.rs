//! The command that gives one case of a sweep back on its own: every sweep (coverage,
//! formation, partition) resolves each case from an [`Overrides`] (and, where a setting has no
//! flag, a config file), so the command is those overrides written as flags, in one fixed
//! order, by [`command`]. A failing case's line on stderr and in `problems.txt` ends with it.

use std::path::Path;

use crate::cli::shell_quote;
use crate::config::Overrides;

/// `orchestrator simulate [CONFIG] --flag value ...`: the flags of `flags` that are set, in the
/// order mission, algorithm, P_r, map, cell size, robots, placement, diameter, seed, faults,
/// caps, move time, localization, output, `--json`.
pub fn command(config: Option<&Path>, flags: &Overrides) -> String {
    let mut words: Vec<String> = vec!["orchestrator".into(), "simulate".into()];
    if let Some(config) = config {
        words.push(shell_quote(&config.display().to_string()));
    }
    let mut flag = |name: &str, value: Option<String>| {
        if let Some(value) = value {
            words.push(format!("--{name}"));
            words.push(shell_quote(&value));
        }
    };
    flag("mission", flags.mission.clone());
    flag("algorithm", flags.algorithm.clone());
    flag("activation-probability", flags.activation_probability.map(|p| p.to_string()));
    flag("map", flags.map.clone());
    flag("cell-size", flags.cell_size.map(|c| c.to_string()));
    flag("robots", flags.robots.map(|r| r.to_string()));
    flag("placement", flags.placement.clone());
    flag("diameter", flags.diameter.map(|d| d.to_string()));
    flag("seed", flags.seed.map(|s| s.to_string()));
    for kill in &flags.kills {
        flag("kill", Some(kill.clone()));
    }
    for freeze in &flags.freezes {
        flag("freeze", Some(freeze.clone()));
    }
    for restart in &flags.restarts {
        flag("restart", Some(restart.clone()));
    }
    flag("kill-every", flags.kill_every.clone());
    flag("max-iterations", flags.max_iterations.map(|m| m.to_string()));
    flag("max-activations", flags.max_activations.map(|m| m.to_string()));
    flag("timeout", flags.timeout_s.map(|t| t.to_string()));
    flag("move-ms", flags.move_ms.map(|m| m.to_string()));
    flag("localization", flags.localization.clone());
    flag("state-rule", flags.state_rule.clone());
    flag("out", flags.out.as_ref().map(|o| o.display().to_string()));
    if flags.json {
        words.push("--json".into());
    }
    words.join(" ")
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_come_in_one_order_and_are_quoted_when_they_must_be() {
        let flags = Overrides {
            seed: Some(3),
            map: Some("maps/my office.map".into()),
            algorithm: Some("fast".into()),
            robots: Some(4),
            kill_every: Some("250".into()),
            out: Some("runs/reproduce".into()),
            ..Overrides::default()
        };
        assert_eq!(
            command(None, &flags),
            "orchestrator simulate --algorithm fast --map 'maps/my office.map' --robots 4 --seed 3 --kill-every 250 --out runs/reproduce"
        );
        let with_file = command(Some(Path::new("runs/sweep/case.toml")), &Overrides { json: true, ..Overrides::default() });
        assert_eq!(with_file, "orchestrator simulate runs/sweep/case.toml --json");
    }
}
