//! The fault schedule: which robots die when, with the same meaning on both hosts.
//!
//! A kill fires when an iteration begins (the monitor accepts the token, which both hosts see as
//! a `round_started` event), or, for `while_holding_token`, the moment the named robot accepts the
//! token in that iteration or later, so it dies inside its critical section and the token is lost.
//! The failure experiment of thesis 5.9.1 kills one random robot every 250 iterations until one
//! is left: [`FaultSchedule::every`] picks that robot with a small seeded generator (SplitMix64,
//! written here because it is six lines and must give the same choice on both hosts).

use std::collections::BTreeSet;

use crate::coverage::Rank;
use crate::host::node::Milestone;
use serde::{Deserialize, Serialize};

/// One scheduled kill of a named robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Kill {
    /// The robot to kill.
    pub rank: Rank,
    /// The iteration at (or after) which it dies.
    pub at_iteration: u64,
    /// Kill it while it holds the token, rather than when the iteration begins.
    #[serde(default)]
    pub while_holding_token: bool,
}

/// Kill a pseudo-randomly chosen robot every `iterations` iterations, never the last one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KillEvery {
    /// The period, in iterations (250 in thesis 5.9.1).
    pub iterations: u64,
    /// Seeds the choice of victim.
    pub seed: u64,
}

/// All faults of a run.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultSchedule {
    /// Named kills.
    pub kills: Vec<Kill>,
    /// A periodic random kill.
    pub every: Option<KillEvery>,
}

impl FaultSchedule {
    /// Whether the schedule kills nobody.
    pub fn is_empty(&self) -> bool {
        self.kills.is_empty() && self.every.is_none()
    }

    /// Robots to kill because iteration `round` began, given who is still alive and who has
    /// already been killed. Never kills the last survivor.
    pub fn victims_at_round_start(&self, round: u64, alive: &BTreeSet<Rank>, already_killed: &BTreeSet<Rank>) -> Vec<Rank> {
        let mut victims: Vec<Rank> = self
            .kills
            .iter()
            .filter(|k| !k.while_holding_token && k.at_iteration <= round && !already_killed.contains(&k.rank) && alive.contains(&k.rank))
            .map(|k| k.rank)
            .collect();
        if let Some(every) = self.every {
            if every.iterations > 0 && round > 0 && round.is_multiple_of(every.iterations) {
                let candidates: Vec<Rank> = alive.iter().copied().filter(|r| !victims.contains(r)).collect();
                if candidates.len() > 1 {
                    let pick = splitmix64(every.seed ^ round.wrapping_mul(0x9E37_79B9_7F4A_7C15)) % candidates.len() as u64;
                    victims.push(candidates[pick as usize]);
                }
            }
        }
        victims.sort();
        victims.dedup();
        // Keep at least one robot alive.
        while !victims.is_empty() && victims.len() >= alive.len() {
            victims.pop();
        }
        victims
    }

    /// Robots to kill because iterations `after + 1 ..= upto` began, each with the iteration
    /// that killed it, applying each iteration's victims before drawing the next one's (so a
    /// robot is never picked twice and the last survivor is never killed). Hosts whose
    /// iterations come from a step clock call this when the clock has moved on by several
    /// iterations at once.
    pub fn victims_in_rounds(&self, after: u64, upto: u64, alive: &BTreeSet<Rank>, already_killed: &BTreeSet<Rank>) -> Vec<(Rank, u64)> {
        let mut alive = alive.clone();
        let mut killed = already_killed.clone();
        let mut victims = Vec::new();
        for round in after.saturating_add(1)..=upto {
            for victim in self.victims_at_round_start(round, &alive, &killed) {
                alive.remove(&victim);
                killed.insert(victim);
                victims.push((victim, round));
            }
        }
        victims
    }

    /// Whether `rank`, accepting the token in iteration `round`, must die now.
    pub fn kills_on_token(&self, rank: Rank, round: u64, already_killed: &BTreeSet<Rank>) -> bool {
        self.kills.iter().any(|k| k.while_holding_token && k.rank == rank && k.at_iteration <= round && !already_killed.contains(&rank))
    }
}

/// The fault schedule's bookkeeping during a run: who is alive, who has been killed, which
/// iteration has begun. The orchestrator and the simulated host both feed it the run's
/// milestones and step-clock iterations and kill whom it names, so a kill fires at the same
/// moment of a run on both hosts.
#[derive(Debug, Clone)]
pub struct FaultPlan {
    schedule: FaultSchedule,
    alive: BTreeSet<Rank>,
    killed: BTreeSet<Rank>,
    round: u64,
}

impl FaultPlan {
    /// The plan of `schedule` for a fleet of `team`.
    pub fn new(schedule: FaultSchedule, team: impl IntoIterator<Item = Rank>) -> FaultPlan {
        FaultPlan { schedule, alive: team.into_iter().collect(), killed: BTreeSet::new(), round: 0 }
    }

    /// The schedule.
    pub fn schedule(&self) -> &FaultSchedule {
        &self.schedule
    }

    /// The highest iteration begun.
    pub fn round(&self) -> u64 {
        self.round
    }

    /// The robots still alive.
    pub fn alive(&self) -> &BTreeSet<Rank> {
        &self.alive
    }

    /// The robots killed (or found dead) so far.
    pub fn killed(&self) -> &BTreeSet<Rank> {
        &self.killed
    }

    /// The iteration from which `rank` must be stopped when it takes the token (a `:token` kill),
    /// for its driver's token trap ([`crate::host::Driver::trap_token_from`]).
    pub fn token_trap(&self, rank: Rank) -> Option<u64> {
        self.schedule.kills.iter().filter(|k| k.while_holding_token && k.rank == rank).map(|k| k.at_iteration).min()
    }

    /// Whether `milestone`, reported by `rank`, closes its token trap: the same rule as the
    /// robot's driver applies ([`crate::host::Driver::trap_token_from`]), for the host that must
    /// then kill it or let it go.
    pub fn trap_closes(&self, rank: Rank, milestone: Milestone) -> bool {
        matches!(milestone, Milestone::TokenTaken(round) if self.token_trap(rank).is_some_and(|from| round >= from))
    }

    /// `rank` reported `milestone`: the victims it makes, each with the iteration it dies in.
    pub fn on_milestone(&mut self, rank: Rank, milestone: Milestone) -> Vec<(Rank, u64)> {
        match milestone {
            Milestone::IterationBegan(round) => {
                self.round = self.round.max(round);
                self.schedule.victims_at_round_start(round, &self.alive, &self.killed).into_iter().map(|v| (v, self.round)).collect()
            }
            Milestone::TokenTaken(round) => {
                if self.schedule.kills_on_token(rank, round, &self.killed) && self.alive.len() > 1 && self.alive.contains(&rank) {
                    vec![(rank, self.round)]
                } else {
                    Vec::new()
                }
            }
            Milestone::LeftTeam => Vec::new(),
        }
    }

    /// Whether `milestone`, reported by `rank`, means the host must remove `rank` from the mission
    /// because the others took it for dead ([`Milestone::LeftTeam`]); if so it is recorded dead
    /// here and the iteration is returned. The host then fences it: the simulated host drops the
    /// node and its body, the live host kills its process and tells the world, as for a kill.
    pub fn fences(&mut self, rank: Rank, milestone: Milestone) -> Option<u64> {
        (milestone == Milestone::LeftTeam && self.record_death(rank)).then_some(self.round)
    }

    /// The step clock reached iteration `round` (algorithms counted by the world's clock): the
    /// victims of every iteration begun since the last call.
    pub fn on_clock(&mut self, round: u64) -> Vec<(Rank, u64)> {
        if round <= self.round {
            return Vec::new();
        }
        let victims = self.schedule.victims_in_rounds(self.round, round, &self.alive, &self.killed);
        self.round = round;
        victims
    }

    /// Whether `rank` may be killed now: it is alive and not the last robot.
    pub fn may_kill(&self, rank: Rank) -> bool {
        self.alive.len() > 1 && self.alive.contains(&rank)
    }

    /// `rank` died (killed by the host, or found dead); returns whether it was alive.
    pub fn record_death(&mut self, rank: Rank) -> bool {
        let was_alive = self.alive.remove(&rank);
        self.killed.insert(rank);
        was_alive
    }
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn never_kills_the_last_robot() {
        let schedule = FaultSchedule { kills: vec![], every: Some(KillEvery { iterations: 10, seed: 3 }) };
        let alive: BTreeSet<Rank> = [Rank(2)].into();
        assert!(schedule.victims_at_round_start(10, &alive, &BTreeSet::new()).is_empty());
        let alive: BTreeSet<Rank> = [Rank(0), Rank(1), Rank(2)].into();
        assert_eq!(schedule.victims_at_round_start(10, &alive, &BTreeSet::new()).len(), 1);
        assert!(schedule.victims_at_round_start(11, &alive, &BTreeSet::new()).is_empty());
    }

    #[test]
    fn named_kills_fire_once() {
        let schedule = FaultSchedule { kills: vec![Kill { rank: Rank(1), at_iteration: 5, while_holding_token: false }], every: None };
        let alive: BTreeSet<Rank> = [Rank(0), Rank(1)].into();
        assert!(schedule.victims_at_round_start(4, &alive, &BTreeSet::new()).is_empty());
        assert_eq!(schedule.victims_at_round_start(5, &alive, &BTreeSet::new()), vec![Rank(1)]);
        assert!(schedule.victims_at_round_start(6, &alive, &[Rank(1)].into()).is_empty());
    }

    #[test]
    fn several_iterations_at_once_kill_once_per_iteration_and_never_the_last() {
        let schedule = FaultSchedule { kills: Vec::new(), every: Some(KillEvery { iterations: 10, seed: 2 }) };
        let alive: BTreeSet<Rank> = (0..3).map(Rank).collect();
        // Iterations 1..=45 in one go: kills at 10 and 20, then only one robot is left.
        let victims = schedule.victims_in_rounds(0, 45, &alive, &BTreeSet::new());
        assert_eq!(victims.iter().map(|(_, round)| *round).collect::<Vec<_>>(), vec![10, 20]);
        assert_ne!(victims[0].0, victims[1].0);
    }
}
