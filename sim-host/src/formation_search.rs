//! The seeded search of the formation mission (thesis chapter 3): STATE and DK from random
//! teams and placements, with robots removed, checked on the simulated formation host
//! ([`crate::formation`]).
//!
//! From a seed alone ([`FormationCase::generate`]): STATE or DK (DK's activation probability
//! P_r drawn from 0, 0.25, 0.5 and 1; 0 means one robot per tick), 3 to 20 robots, one of the
//! placements of thesis 3.7 (figures 3.16-3.18, or scattered) on a circle of 1, 1.5 or 2 m, and up to
//! two removals (never leaving fewer than three robots), each once the team has converged or at a
//! world time of 0.5 to 5 s (mid-formation, beyond the thesis).
//!
//! Invariants ([`check_formation`]):
//! - `state_exclusion` (STATE only): no two ring neighbours are active at once, the
//!   dining-philosophers rule of thesis 3.5. Checked on every activation that begins before the
//!   first removal, against the ring of the starts (`initial_ring`); after a removal the
//!   survivors' ring changes once they hear of it, and those activations are not checked here
//!   (`sim-host/tests/formation.rs` checks a removal after convergence on its own).
//! - `convergence`: the run ends converged (a uniform circle of the survivors), within the
//!   simulated host's caps (100 000 activations, 20 000 s of world time); DK with P_r = 1
//!   activates every robot together, which the thesis allows for DK.
//! - The host refuses nothing (`refused`: invalid starts, a body off the floor).

use std::collections::BTreeSet;

use coord::coverage::Rank;
use coord::formation::geometry::Point;
use coord::formation::node::{FormationAlgorithm, LocalView};
use coord::formation::placement::{place, Placement};
use coord::formation::state::initial_ring;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::formation::{
    overlapping_pairs_among, simulate_formation, FormationEnd, FormationRun, FormationSimulation, Removal, RemovalTime,
};
use crate::search::Violation;

/// One generated formation run.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationCase {
    /// The seed it was generated from (also the run's seed).
    pub seed: u64,
    /// STATE or DK.
    pub algorithm: FormationAlgorithm,
    /// DK's P_r.
    pub activation_probability: f64,
    /// Team size.
    pub robots: usize,
    /// How the starts are placed.
    pub placement: Placement,
    /// The placement circle's diameter.
    pub diameter_m: f64,
    /// Robots removed during the run.
    pub removals: Vec<Removal>,
}

impl FormationCase {
    /// The case of `seed`.
    pub fn generate(seed: u64) -> FormationCase {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xF0E2_3A71_0C1E_5EED);
        let algorithm = if rng.random_bool(0.5) { FormationAlgorithm::State } else { FormationAlgorithm::Dk };
        let activation_probability = [0.0, 0.25, 0.5, 1.0][rng.random_range(0..4)];
        let robots = rng.random_range(3..=20usize);
        let placement = Placement::ALL[rng.random_range(0..Placement::ALL.len())];
        // Within what the e-puck floor holds: with 3 m circles some runs asked for goals the
        // floor refuses, again and again (docs/reliability.md).
        let diameter_m = [1.0, 1.5, 2.0][rng.random_range(0..3)];
        let mut removals = Vec::new();
        for _ in 0..rng.random_range(0..=2usize).min(robots - 3) {
            let robot = Rank(rng.random_range(0..robots as u16));
            // Whole milliseconds, the precision of the fault grammar's `R@Ts`.
            let when = if rng.random_bool(0.5) {
                RemovalTime::AfterConvergence
            } else {
                RemovalTime::AtSecond(rng.random_range(500..5000u64) as f64 / 1000.0)
            };
            if removals.iter().all(|r: &Removal| r.robot != robot) {
                removals.push(Removal { robot, when });
            }
        }
        FormationCase { seed, algorithm, activation_probability, robots, placement, diameter_m, removals }
    }

    /// The start positions.
    pub fn starts(&self) -> Result<Vec<(Rank, Point)>, String> {
        place(self.placement, self.robots, self.diameter_m, self.seed).map_err(|e| e.to_string())
    }

    /// The simulated run of this case, with the defaults of `orchestrator simulate`.
    pub fn setup(&self) -> Result<FormationSimulation, String> {
        let mut setup = FormationSimulation::new(self.algorithm, self.starts()?);
        setup.activation_probability = self.activation_probability;
        setup.seed = self.seed;
        setup.removals = self.removals.clone();
        Ok(setup)
    }
}

/// A formation run of the search.
#[derive(Debug, Clone)]
pub struct FormationCaseResult {
    /// The case.
    pub case: FormationCase,
    /// How it ended (`None`: refused).
    pub end: Option<FormationEnd>,
    /// Activations in all.
    pub activations: u64,
    /// Robots removed.
    pub removed: usize,
    /// The invariants it broke.
    pub violations: Vec<Violation>,
}

/// Runs `case` and checks every invariant.
pub fn run_formation_case(case: &FormationCase) -> FormationCaseResult {
    let outcome = case.setup().and_then(|setup| simulate_formation(&setup).map(|run| (setup, run)).map_err(|e| e.to_string()));
    match outcome {
        Ok((setup, run)) => FormationCaseResult {
            case: case.clone(),
            end: Some(run.end),
            activations: run.total_activations(),
            removed: run.removed.len(),
            violations: check_formation(case.algorithm, &setup.starts, &run),
        },
        Err(detail) => FormationCaseResult {
            case: case.clone(),
            end: None,
            activations: 0,
            removed: 0,
            violations: vec![Violation { invariant: "refused", detail }],
        },
    }
}

/// The ring neighbours of `starts` as STATE's first view orders them, each pair (smaller rank
/// first).
pub fn ring_neighbours(starts: &[(Rank, Point)]) -> BTreeSet<(Rank, Rank)> {
    let ring = initial_ring(&LocalView::new(Rank(0), starts.to_vec()), 1e-3);
    (0..ring.len()).map(|i| (ring[i], ring[(i + 1) % ring.len()])).map(|(a, b)| (a.min(b), a.max(b))).filter(|(a, b)| a != b).collect()
}

/// Every invariant of the formation search on a finished run from `starts`.
pub fn check_formation(algorithm: FormationAlgorithm, starts: &[(Rank, Point)], run: &FormationRun) -> Vec<Violation> {
    let mut violations = Vec::new();
    if algorithm == FormationAlgorithm::State {
        let first_removal = run.removed.iter().map(|(_, at)| *at).fold(f64::INFINITY, f64::min);
        let before: Vec<_> = run.spans.iter().copied().filter(|s| s.start_s < first_removal).collect();
        let together = overlapping_pairs_among(&before, &ring_neighbours(starts));
        if let Some((a, b)) = together.first() {
            violations.push(Violation {
                invariant: "state_exclusion",
                detail: format!("ring neighbours {a} and {b} were active at once ({} such pairs)", together.len()),
            });
        }
    }
    if run.end != FormationEnd::Converged {
        violations.push(Violation {
            invariant: "convergence",
            detail: format!("{:?} after {:.1} s and {} activations ({:?})", run.end, run.time_s, run.total_activations(), run.check),
        });
    }
    violations
}

/// What a formation search found.
#[derive(Debug, Clone, Default)]
pub struct FormationSummary {
    /// Runs made.
    pub runs: u64,
    /// Robots removed, over every run.
    pub removals: u64,
    /// Activations, over every run.
    pub activations: u64,
    /// Runs that broke an invariant.
    pub failures: Vec<FormationCaseResult>,
}

/// Runs the formation cases of seeds `first .. first + runs`, one after another.
pub fn formation_search(first: u64, runs: u64) -> FormationSummary {
    let mut summary = FormationSummary::default();
    for seed in first..first.saturating_add(runs) {
        let result = run_formation_case(&FormationCase::generate(seed));
        summary.runs += 1;
        summary.removals += result.removed as u64;
        summary.activations += result.activations;
        if !result.violations.is_empty() {
            summary.failures.push(result);
        }
    }
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_formation_case_is_a_function_of_its_seed() {
        assert_eq!(FormationCase::generate(5), FormationCase::generate(5));
        let cases: Vec<FormationCase> = (1..200).map(FormationCase::generate).collect();
        assert!(cases.iter().all(|c| (3..=20).contains(&c.robots) && c.removals.len() <= c.robots - 3));
        assert!(cases.iter().any(|c| c.algorithm == FormationAlgorithm::State));
        assert!(cases.iter().any(|c| c.algorithm == FormationAlgorithm::Dk));
        assert!(cases.iter().any(|c| c.removals.iter().any(|r| matches!(r.when, RemovalTime::AtSecond(_)))));
    }

    #[test]
    fn the_exclusion_check_sees_dk_activating_neighbours_together() {
        let case = FormationCase {
            seed: 1,
            algorithm: FormationAlgorithm::Dk,
            activation_probability: 1.0,
            robots: 6,
            placement: Placement::Random,
            diameter_m: 2.0,
            removals: Vec::new(),
        };
        let setup = case.setup().unwrap();
        let run = simulate_formation(&setup).unwrap();
        assert!(check_formation(FormationAlgorithm::Dk, &setup.starts, &run).is_empty());
        let as_if_state = check_formation(FormationAlgorithm::State, &setup.starts, &run);
        assert!(as_if_state.iter().any(|v| v.invariant == "state_exclusion"), "{as_if_state:?}");
    }

    /// Seeds that once never ended: a robot's goal lay beyond the floor's edge, the host
    /// answered the refusal with an arrival at once, and the STATE robot, seeing the
    /// configuration it had just looked at, made the same move again and again without the
    /// world clock advancing (seed 6637: 134 million refusals in minutes). A move that changes
    /// nothing now ends as a silent activation, so each run ends. Each ends stalled: bodies
    /// pushed outward by robots joining the SEC grew the circle until it left the floor
    /// (docs/reliability.md), so these seeds stay `convergence` violations, reported with their
    /// replay commands, not runs that never end. All are STATE from the scattered placement.
    #[test]
    fn the_seeds_that_once_never_ended_end() {
        const FOUND: [u64; 14] = [6637, 9818, 9952, 10650, 10821, 11453, 11460, 15104, 15639, 17151, 17235, 19224, 19361, 21709];
        for seed in FOUND {
            let case = FormationCase::generate(seed);
            assert_eq!((case.algorithm, case.placement), (FormationAlgorithm::State, Placement::Scattered), "seed {seed}'s case changed");
            let result = run_formation_case(&case);
            assert_eq!(result.end, Some(FormationEnd::Stalled), "seed {seed}: {:?}", result.violations);
            let invariants: Vec<&str> = result.violations.iter().map(|v| v.invariant).collect();
            assert_eq!(invariants, ["convergence"], "seed {seed}");
            assert!(result.activations < 2_000, "seed {seed} ends soon after its last move: {} activations", result.activations);
        }
    }

    /// The CI-sized formation search: fixed seeds, seconds.
    #[test]
    fn a_ci_sized_formation_search_finds_no_violation() {
        let summary = formation_search(1, 12);
        let report: Vec<String> =
            summary.failures.iter().map(|f| format!("seed {} {:?}: {:?}", f.case.seed, f.case, f.violations)).collect();
        assert!(report.is_empty(), "{}", report.join("\n"));
        assert!(summary.removals > 0, "{summary:?}");
    }
}
