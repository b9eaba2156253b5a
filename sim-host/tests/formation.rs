//! Formation runs on the simulated host: every algorithm converges from every placement for
//! N = 3..12 on the e-puck floor, STATE never activates two ring neighbours at once, degenerate
//! starts, and a robot's removal once the circle stands.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;

use coord::coverage::Rank;
use coord::formation::geometry::Point;
use coord::formation::node::{FormationAlgorithm, LocalView};
use coord::formation::placement::{place, Placement};
use coord::formation::state::initial_ring;
use sim_host::formation::{
    overlapping_pairs, overlapping_pairs_among, simulate_formation, ActivationSpan, FormationRun, FormationSimulation, Removal, RemovalTime,
};

fn run(algorithm: FormationAlgorithm, probability: f64, starts: Vec<(Rank, Point)>, seed: u64) -> FormationRun {
    let mut setup = FormationSimulation::new(algorithm, starts);
    setup.activation_probability = probability;
    setup.seed = seed;
    simulate_formation(&setup).expect("valid starts")
}

fn reproduce(algorithm: FormationAlgorithm, p: f64, placement: Placement, n: usize, d: f64, seed: u64) -> String {
    format!(
        "orchestrator simulate --mission formation --algorithm {} --activation-probability {p} --robots {n} --placement {} --diameter {d} --seed {seed}",
        algorithm.name(),
        placement.name()
    )
}

#[test]
fn every_algorithm_converges_for_3_to_12_robots_from_every_placement() {
    let mut failures = Vec::new();
    let mut runs = 0;
    for algorithm in FormationAlgorithm::ALL {
        let probabilities: &[f64] = if algorithm == FormationAlgorithm::Dk { &[0.0, 0.25, 0.5, 1.0] } else { &[0.5] };
        for n in 3..=12 {
            for placement in Placement::ALL {
                for &p in probabilities {
                    let seed = 7 * n as u64 + (p * 4.0) as u64;
                    let d = if n > 8 { 2.0 } else { 1.0 };
                    let starts = place(placement, n, d, seed).unwrap();
                    let outcome = run(algorithm, p, starts, seed);
                    runs += 1;
                    if !outcome.converged() {
                        failures.push(format!(
                            "{:?} ({:?}): {}",
                            outcome.end,
                            outcome.check,
                            reproduce(algorithm, p, placement, n, d, seed)
                        ));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{} of {runs} runs did not converge:\n{}", failures.len(), failures.join("\n"));
}

fn ring_pairs(starts: &[(Rank, Point)]) -> std::collections::BTreeSet<(Rank, Rank)> {
    let ring = initial_ring(&LocalView::new(Rank(0), starts.to_vec()), 1e-3);
    (0..ring.len()).map(|i| (ring[i], ring[(i + 1) % ring.len()])).map(|(a, b)| (a.min(b), a.max(b))).collect()
}

#[test]
fn state_never_activates_two_ring_neighbours_at_once() {
    let mut concurrent_runs = 0;
    for n in [3, 5, 8, 12] {
        for placement in Placement::ALL {
            let starts = place(placement, n, 2.0, n as u64).unwrap();
            let outcome = run(FormationAlgorithm::State, 0.0, starts.clone(), 3);
            assert!(outcome.converged());
            let overlapping = overlapping_pairs(&outcome.spans);
            let neighbours = ring_pairs(&starts);
            assert!(overlapping.is_disjoint(&neighbours), "{placement:?} n={n}: neighbours active together: {overlapping:?}");
            concurrent_runs += usize::from(!overlapping.is_empty());
        }
    }
    // The check can fail: non-neighbours do run concurrently.
    assert!(concurrent_runs >= 4, "only {concurrent_runs} runs had any concurrency");
}

#[test]
fn dk_with_every_robot_activated_does_run_neighbours_together() {
    let starts = place(Placement::Random, 6, 2.0, 1).unwrap();
    let outcome = run(FormationAlgorithm::Dk, 1.0, starts.clone(), 1);
    assert!(outcome.converged());
    assert!(!overlapping_pairs(&outcome.spans).is_disjoint(&ring_pairs(&starts)), "the exclusion check sees DK's overlaps");
}

#[test]
fn overlaps_among_candidates_agree_with_every_overlap() {
    let all_pairs = |n: u16| (0..n).flat_map(|a| (a + 1..n).map(move |b| (Rank(a), Rank(b)))).collect::<BTreeSet<_>>();
    for (algorithm, probability) in [(FormationAlgorithm::Dk, 1.0), (FormationAlgorithm::Dk, 0.5), (FormationAlgorithm::State, 0.0)] {
        let outcome = run(algorithm, probability, place(Placement::Random, 8, 2.0, 4).unwrap(), 2);
        let every = overlapping_pairs(&outcome.spans);
        assert!(!every.is_empty(), "{algorithm:?}: no concurrency to compare");
        assert_eq!(overlapping_pairs_among(&outcome.spans, &all_pairs(8)), every, "{algorithm:?}");
    }
    // Touching cycles do not overlap; an open cycle overlaps everything after its start.
    let span = |robot: u16, start_s: f64, end_s: Option<f64>| ActivationSpan { robot: Rank(robot), start_s, end_s, moved: true };
    // In start order, as a run records them.
    let spans = [span(0, 0.0, Some(1.0)), span(3, 0.5, Some(0.6)), span(1, 1.0, Some(2.0)), span(2, 1.5, None), span(0, 3.0, Some(4.0))];
    let expected = overlapping_pairs(&spans);
    assert_eq!(expected, [(Rank(0), Rank(2)), (Rank(0), Rank(3)), (Rank(1), Rank(2))].into_iter().collect());
    assert_eq!(overlapping_pairs_among(&spans, &all_pairs(5)), expected);
}

fn given(points: &[(f64, f64)]) -> Vec<(Rank, Point)> {
    points.iter().enumerate().map(|(i, (x, y))| (Rank(i as u16), Point::new(*x, *y))).collect()
}

#[test]
fn degenerate_starts_converge_or_are_refused() {
    // Two robots define the SEC, the rest are inside; then collinear starts.
    let two_define = given(&[(-1.0, 0.0), (1.0, 0.0), (0.2, 0.3), (-0.3, -0.4), (0.0, 0.6)]);
    let collinear = given(&[(-1.0, 0.0), (-0.5, 0.0), (0.0, 0.0), (0.5, 0.0), (1.0, 0.0)]);
    for algorithm in FormationAlgorithm::ALL {
        for starts in [&two_define, &collinear] {
            let outcome = run(algorithm, 0.5, starts.clone(), 5);
            assert!(outcome.converged(), "{algorithm:?} from {starts:?}: {:?} {:?}", outcome.end, outcome.check);
            // STATE and DK keep the starts' SEC; the leader variants form their followers' SEC,
            // and here the leader (robot 0) is one of the two robots that define the starts' SEC.
            if algorithm.leader(&[Rank(0)]).is_none() {
                assert!((outcome.check.unwrap().sec.radius - 1.0).abs() < 0.05);
            }
        }
    }
    let same_point = given(&[(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)]);
    let err = simulate_formation(&FormationSimulation::new(FormationAlgorithm::State, same_point)).unwrap_err();
    assert!(err.to_string().contains("robots 0 and 2 start at the same point"), "{err}");
    let err = simulate_formation(&FormationSimulation::new(FormationAlgorithm::Dk, given(&[(0.0, 0.0)]))).unwrap_err();
    assert!(err.to_string().contains("at least 2 robots"), "{err}");
}

#[test]
fn a_robot_removed_after_convergence_leaves_a_uniform_circle_of_the_rest() {
    for algorithm in FormationAlgorithm::ALL {
        for n in [5, 8] {
            let mut setup = FormationSimulation::new(algorithm, place(Placement::Random, n, 2.0, 9).unwrap());
            setup.removals = vec![Removal { robot: Rank(2), when: RemovalTime::AfterConvergence }];
            let outcome = simulate_formation(&setup).unwrap();
            assert!(outcome.converged(), "{algorithm:?} n={n}: {:?} {:?}", outcome.end, outcome.check);
            assert_eq!(outcome.final_positions.len(), n - 1);
            assert!(outcome.final_positions.iter().all(|(id, _)| *id != Rank(2)));
            let removed_at = outcome.removed[0].1;
            assert!(outcome.first_converged_s.is_some_and(|t| t <= removed_at));
            assert!(outcome.time_s > removed_at, "the survivors moved again after the removal");
            if algorithm == FormationAlgorithm::State {
                // Once the survivors know (the detection delay), the ring of N-1 excludes its new
                // neighbours too: robot 2's two neighbours are now adjacent.
                let survivors: Vec<(Rank, Point)> = setup.starts.iter().copied().filter(|(id, _)| *id != Rank(2)).collect();
                let after: Vec<_> = outcome.spans.iter().copied().filter(|s| s.start_s >= removed_at + 0.5).collect();
                assert!(after.iter().any(|s| s.moved), "n={n}: the survivors moved");
                let overlapping = overlapping_pairs(&after);
                assert!(overlapping.is_disjoint(&ring_pairs(&survivors)), "n={n}: new neighbours active together: {overlapping:?}");
            }
        }
    }
}

#[test]
fn a_robot_removed_mid_formation_is_survivable() {
    for algorithm in FormationAlgorithm::ALL {
        let mut setup = FormationSimulation::new(algorithm, place(Placement::Worst, 7, 2.0, 4).unwrap());
        setup.removals = vec![Removal { robot: Rank(3), when: RemovalTime::AtSecond(2.0) }];
        let outcome = simulate_formation(&setup).unwrap();
        assert!(outcome.converged(), "{algorithm:?}: {:?} {:?}", outcome.end, outcome.check);
        assert_eq!(outcome.final_positions.len(), 6);
    }
}

#[test]
fn a_seed_reproduces_its_run() {
    let starts = place(Placement::Random, 7, 2.0, 2).unwrap();
    let a = run(FormationAlgorithm::Dk, 0.25, starts.clone(), 11);
    let b = run(FormationAlgorithm::Dk, 0.25, starts, 11);
    assert_eq!(a.activations, b.activations);
    assert_eq!(a.time_s, b.time_s);
    assert_eq!(a.final_positions, b.final_positions);
}

#[test]
fn watching_approaches_changes_nothing_and_keeps_each_pairs_closest_over_the_steps() {
    let starts = place(Placement::Random, 6, 1.0, 3).unwrap();
    let mut setup = FormationSimulation::new(FormationAlgorithm::State, starts.clone());
    setup.record_trajectory = true;
    let plain = simulate_formation(&setup).unwrap();
    setup.watch_approaches = vec![Rank(1), Rank(4)];
    let watched = simulate_formation(&setup).unwrap();
    assert!(plain.closest_approaches.is_empty());
    assert_eq!(
        (plain.activations, plain.time_s, plain.trajectory),
        (watched.activations.clone(), watched.time_s, watched.trajectory.clone())
    );
    // Every pair with robot 1 or 4 once: 5 + 4 of the 6 robots' 15 pairs.
    let pairs: BTreeSet<(Rank, Rank)> = watched.closest_approaches.iter().map(|a| (a.a, a.b)).collect();
    assert_eq!(pairs.len(), 9);
    assert!(pairs.iter().all(|(a, b)| a < b && [*a, *b].iter().any(|r| *r == Rank(1) || *r == Rank(4))));
    // Each pair's closest over every physics step is no farther than at any recorded instant,
    // the start included (the trajectory records only the robots that moved).
    for approach in &watched.closest_approaches {
        let mut now: std::collections::BTreeMap<Rank, Point> = std::collections::BTreeMap::new();
        for (t_s, positions) in &watched.trajectory {
            now.extend(positions.iter().copied());
            let apart = coord::formation::geometry::distance(&now[&approach.a], &now[&approach.b]);
            assert!(approach.distance_m <= apart + 1e-12, "{approach:?} but {apart} m at {t_s} s");
        }
        assert!(approach.distance_m >= 0.07 - 1e-6, "{approach:?}: bodies overlap");
    }
}
