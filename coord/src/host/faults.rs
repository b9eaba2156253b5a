//! The fault schedule: which robots die or freeze when, with the same meaning on both hosts.
//!
//! A kill fires when an iteration begins (the monitor accepts the token, which both hosts see as
//! a `round_started` event), or, for `while_holding_token`, the moment the named robot accepts the
//! token in that iteration or later, so it dies inside its critical section and the token is lost.
//! The failure experiment of thesis 5.9.1 kills one random robot every 250 iterations until one
//! is left: [`FaultSchedule::every`] picks that robot with a small seeded generator (SplitMix64,
//! written here because it is six lines and must give the same choice on both hosts).
//!
//! Beyond the thesis (which only stops robots, 5.9.1-5.9.2) a fault can fire at a world time
//! ([`Moment::WorldMs`]) and a robot can *freeze* ([`Freeze`]): it stops for a while and then
//! goes on with whatever it held, the case of a descheduled process or a robot whose radio
//! dropped out (live: SIGSTOP, then SIGCONT; simulated: its inputs wait and its timers do not
//! fire), and a robot can be *restarted* ([`Restart`]): killed, then started again as a new
//! incarnation of its rank, which joins the running fleet (FAST: `coverage::fast::join`). The
//! grammar of every fault flag is parsed here ([`parse_fault`], [`parse_freeze`],
//! [`parse_restart`], [`parse_kill_every`]), so `run`, `simulate` and `sweep` of both missions
//! read one language.
//! Network faults (delay, duplication, reordering, loss, cuts) are in [`super::network`].

use std::collections::{BTreeMap, BTreeSet};

use crate::coverage::fast::Incarnation;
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

/// When a fault fires: the grammar's `MOMENT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Moment {
    /// `I`: when iteration I begins (FAST: the monitor accepts the token; every other
    /// algorithm: the world's step clock).
    Iteration(u64),
    /// `Ts`: at world time T seconds since the fleet was started (`2.5s`), kept in milliseconds.
    WorldMs(u64),
    /// `converged`: once the team has first converged (the formation mission only).
    Converged,
}

impl std::fmt::Display for Moment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Moment::Iteration(i) => write!(f, "{i}"),
            Moment::WorldMs(ms) if ms % 1000 == 0 => write!(f, "{}s", ms / 1000),
            Moment::WorldMs(ms) => write!(f, "{}s", *ms as f64 / 1000.0),
            Moment::Converged => f.write_str("converged"),
        }
    }
}

/// One fault as a flag names it: `R@MOMENT[:token]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultSpec {
    /// The robot.
    pub rank: Rank,
    /// When.
    pub at: Moment,
    /// `:token`: at the first token it accepts at or after the moment (iteration moments only).
    pub on_token: bool,
}

/// A fault flag that does not follow the grammar; every variant names the offending token.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultSpecError {
    /// The text has no `@` between rank and moment.
    #[error("{flag} {text:?}: no '@' between rank and moment; expected {expected}")]
    MissingAt {
        /// The flag (`--kill`, `--freeze`, ...).
        flag: &'static str,
        /// The whole value.
        text: String,
        /// The grammar.
        expected: &'static str,
    },
    /// A token is not what its place in the grammar needs.
    #[error("{flag} {text:?}: {token:?} is not {what}; expected {expected}")]
    BadToken {
        /// The flag.
        flag: &'static str,
        /// The whole value.
        text: String,
        /// The offending part.
        token: String,
        /// What was needed there.
        what: &'static str,
        /// The grammar.
        expected: &'static str,
    },
    /// The value parses but this mission or fault cannot use it.
    #[error("{flag} {text:?}: {token:?} {reason}")]
    Unsupported {
        /// The flag.
        flag: &'static str,
        /// The whole value.
        text: String,
        /// The offending part.
        token: String,
        /// Why.
        reason: &'static str,
    },
}

const KILL_GRAMMAR: &str = "RANK@MOMENT or RANK@MOMENT:token, MOMENT = ITERATION | SECONDSs | converged";
const FREEZE_GRAMMAR: &str = "RANK@MOMENT+MS or RANK@ITERATION:token+MS, MOMENT = ITERATION | SECONDSs";
const RESTART_GRAMMAR: &str = "RANK@MOMENT, MOMENT = ITERATION | SECONDSs";
const KILL_EVERY_GRAMMAR: &str = "K or kill-every:K with K >= 1 iterations";

fn bad_token(flag: &'static str, text: &str, token: &str, what: &'static str, expected: &'static str) -> FaultSpecError {
    FaultSpecError::BadToken { flag, text: text.to_owned(), token: token.to_owned(), what, expected }
}

/// Parses a `MOMENT`: `I` (an iteration), `Ts` (world seconds, e.g. `2.5s`, rounded to the
/// millisecond) or `converged`.
pub fn parse_moment(flag: &'static str, text: &str, token: &str, expected: &'static str) -> Result<Moment, FaultSpecError> {
    let token = token.trim();
    if token == "converged" {
        return Ok(Moment::Converged);
    }
    if let Some(seconds) = token.strip_suffix('s') {
        let value: f64 = seconds.parse().map_err(|_| bad_token(flag, text, token, "a number of seconds", expected))?;
        if !(value.is_finite() && value >= 0.0) {
            return Err(bad_token(flag, text, token, "a non-negative number of seconds", expected));
        }
        return Ok(Moment::WorldMs((value * 1000.0).round() as u64));
    }
    token.parse().map(Moment::Iteration).map_err(|_| bad_token(flag, text, token, "an iteration, SECONDSs or converged", expected))
}

fn parse_spec(flag: &'static str, text: &str, spec: &str, expected: &'static str) -> Result<FaultSpec, FaultSpecError> {
    let (rank, rest) = spec.split_once('@').ok_or_else(|| FaultSpecError::MissingAt { flag, text: text.to_owned(), expected })?;
    let rank = Rank(rank.trim().parse().map_err(|_| bad_token(flag, text, rank.trim(), "a rank", expected))?);
    let (moment, on_token) = match rest.split_once(':') {
        Some((moment, "token")) => (moment, true),
        Some((_, suffix)) => return Err(bad_token(flag, text, suffix, "the suffix token", expected)),
        None => (rest, false),
    };
    let at = parse_moment(flag, text, moment, expected)?;
    if on_token && !matches!(at, Moment::Iteration(_)) {
        return Err(FaultSpecError::Unsupported {
            flag,
            text: text.to_owned(),
            token: moment.trim().to_owned(),
            reason: "cannot take :token (the token trap counts iterations); give an iteration",
        });
    }
    Ok(FaultSpec { rank, at, on_token })
}

/// Parses `--kill R@MOMENT[:token]`. Whether the mission can use the moment is the caller's
/// question ([`FaultSchedule::add_kill`] refuses `converged` for coverage).
pub fn parse_fault(text: &str) -> Result<FaultSpec, FaultSpecError> {
    parse_spec("--kill", text, text, KILL_GRAMMAR)
}

/// Parses `--freeze R@MOMENT+MS` (or `R@I:token+MS`, frozen the moment it takes the token).
pub fn parse_freeze(text: &str) -> Result<Freeze, FaultSpecError> {
    let flag = "--freeze";
    let (spec, ms) = text.rsplit_once('+').ok_or_else(|| bad_token(flag, text, text, "a freeze with a duration", FREEZE_GRAMMAR))?;
    let duration_ms: u64 = ms.trim().parse().map_err(|_| bad_token(flag, text, ms.trim(), "a duration in milliseconds", FREEZE_GRAMMAR))?;
    let spec = parse_spec(flag, text, spec, FREEZE_GRAMMAR)?;
    if spec.at == Moment::Converged {
        return Err(FaultSpecError::Unsupported {
            flag,
            text: text.to_owned(),
            token: "converged".into(),
            reason: "is not a coverage moment; freezes are for the coverage mission",
        });
    }
    Ok(Freeze { rank: spec.rank, at: spec.at, while_holding_token: spec.on_token, duration_ms })
}

/// Parses `--restart R@MOMENT`: kill robot R when the moment comes, then start it again as a
/// new incarnation that joins the fleet. Iteration and world-time moments only.
pub fn parse_restart(text: &str) -> Result<Restart, FaultSpecError> {
    let flag = "--restart";
    let spec = parse_spec(flag, text, text, RESTART_GRAMMAR)?;
    if spec.on_token {
        return Err(FaultSpecError::Unsupported {
            flag,
            text: text.to_owned(),
            token: "token".into(),
            reason: "is not taken by a restart; give RANK@MOMENT",
        });
    }
    if spec.at == Moment::Converged {
        return Err(FaultSpecError::Unsupported {
            flag,
            text: text.to_owned(),
            token: "converged".into(),
            reason: "is not a coverage moment; restarts are for the coverage mission",
        });
    }
    Ok(Restart { rank: spec.rank, at: spec.at })
}

/// Parses `--kill-every K`, also written `kill-every:K` (the sweep's `--failures` value).
pub fn parse_kill_every(text: &str) -> Result<u64, FaultSpecError> {
    let flag = "--kill-every";
    let value = text.trim().strip_prefix("kill-every:").unwrap_or(text.trim());
    value.parse::<u64>().ok().filter(|k| *k > 0).ok_or_else(|| bad_token(flag, text, value, "a period of at least 1", KILL_EVERY_GRAMMAR))
}

/// A kill at a world time rather than an iteration (`--kill R@Ts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TimedKill {
    /// The robot to kill.
    pub rank: Rank,
    /// World milliseconds since the fleet was started.
    pub at_ms: u64,
}

/// A robot stops for `duration_ms`, then goes on with what it held (`--freeze R@MOMENT+MS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Freeze {
    /// The robot.
    pub rank: Rank,
    /// When it freezes (an iteration or a world time).
    pub at: Moment,
    /// Freeze it the moment it takes the token at or after the iteration, inside its critical
    /// section, so it comes back holding a token the others may have replaced.
    #[serde(default)]
    pub while_holding_token: bool,
    /// How long it stays frozen.
    pub duration_ms: u64,
}

/// A robot killed and started again at once as a new incarnation of its rank
/// (`--restart R@MOMENT`); a robot already dead is only started. The new process joins the
/// running fleet (FAST's join, docs/algorithms.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Restart {
    /// The robot.
    pub rank: Rank,
    /// When (an iteration or a world time).
    pub at: Moment,
}

/// What a host does with a robot its token trap stopped ([`FaultPlan::on_trapped`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrapAction {
    /// Kill it: it dies holding the token.
    Kill,
    /// Freeze it for this long, then release the trap.
    Freeze(u64),
    /// Let it go on (it is the last robot alive).
    Release,
}

/// All faults of a run.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultSchedule {
    /// Named kills.
    pub kills: Vec<Kill>,
    /// A periodic random kill.
    pub every: Option<KillEvery>,
    /// Kills at world times.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub timed_kills: Vec<TimedKill>,
    /// Freezes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub freezes: Vec<Freeze>,
    /// Restarts.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<Restart>,
}

impl FaultSchedule {
    /// Whether the schedule kills nobody.
    pub fn is_empty(&self) -> bool {
        self.kills.is_empty() && self.every.is_none() && self.timed_kills.is_empty() && self.freezes.is_empty() && self.restarts.is_empty()
    }

    /// A schedule of named kills only (the shape before freezes and timed kills existed).
    pub fn of_kills(kills: Vec<Kill>) -> FaultSchedule {
        FaultSchedule { kills, ..FaultSchedule::default() }
    }

    /// Adds a parsed `--kill` of the coverage mission: an iteration moment to [`Self::kills`], a
    /// world time to [`Self::timed_kills`]; `converged` is refused (coverage has no such moment).
    pub fn add_kill(&mut self, text: &str, spec: FaultSpec) -> Result<(), FaultSpecError> {
        match spec.at {
            Moment::Iteration(at_iteration) => {
                self.kills.push(Kill { rank: spec.rank, at_iteration, while_holding_token: spec.on_token });
            }
            Moment::WorldMs(at_ms) => self.timed_kills.push(TimedKill { rank: spec.rank, at_ms }),
            Moment::Converged => {
                return Err(FaultSpecError::Unsupported {
                    flag: "--kill",
                    text: text.to_owned(),
                    token: "converged".into(),
                    reason: "is a formation moment; a coverage kill takes an ITERATION or SECONDSs",
                })
            }
        }
        Ok(())
    }

    /// Every robot the schedule names, for range checks against the team.
    pub fn ranks(&self) -> impl Iterator<Item = Rank> + '_ {
        self.kills
            .iter()
            .map(|k| k.rank)
            .chain(self.timed_kills.iter().map(|k| k.rank))
            .chain(self.freezes.iter().map(|f| f.rank))
            .chain(self.restarts.iter().map(|r| r.rank))
    }

    /// A rank with two `:token` faults: the token trap is armed once per robot, so the second
    /// could never fire (refused rather than silently ignored).
    pub fn doubly_trapped_rank(&self) -> Option<Rank> {
        let mut seen = BTreeSet::new();
        let mut trapped = self
            .kills
            .iter()
            .filter(|k| k.while_holding_token)
            .map(|k| k.rank)
            .chain(self.freezes.iter().filter(|f| f.while_holding_token).map(|f| f.rank));
        trapped.find(|rank| !seen.insert(*rank))
    }

    /// Robots to kill because iteration `round` began, given who is still alive and the
    /// iteration of each robot's latest death (a named kill has fired once its robot died at
    /// or after the kill's iteration; a restarted robot can be killed again by a later one).
    /// Never kills the last survivor.
    pub fn victims_at_round_start(&self, round: u64, alive: &BTreeSet<Rank>, deaths: &BTreeMap<Rank, u64>) -> Vec<Rank> {
        let mut victims: Vec<Rank> = self
            .kills
            .iter()
            .filter(|k| !k.while_holding_token && k.at_iteration <= round && not_yet_fired(k, deaths) && alive.contains(&k.rank))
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
    pub fn victims_in_rounds(&self, after: u64, upto: u64, alive: &BTreeSet<Rank>, deaths: &BTreeMap<Rank, u64>) -> Vec<(Rank, u64)> {
        let mut alive = alive.clone();
        let mut deaths = deaths.clone();
        let mut victims = Vec::new();
        for round in after.saturating_add(1)..=upto {
            for victim in self.victims_at_round_start(round, &alive, &deaths) {
                alive.remove(&victim);
                deaths.insert(victim, round);
                victims.push((victim, round));
            }
        }
        victims
    }

    /// Whether `rank`, accepting the token in iteration `round`, must die now.
    pub fn kills_on_token(&self, rank: Rank, round: u64, deaths: &BTreeMap<Rank, u64>) -> bool {
        self.kills.iter().any(|k| k.while_holding_token && k.rank == rank && k.at_iteration <= round && not_yet_fired(k, deaths))
    }
}

/// Whether named kill `kill` has not fired yet: its robot has not died at or after its iteration.
fn not_yet_fired(kill: &Kill, deaths: &BTreeMap<Rank, u64>) -> bool {
    deaths.get(&kill.rank).is_none_or(|died| *died < kill.at_iteration)
}

/// The fault schedule's bookkeeping during a run: who is alive, who has been killed, which
/// iteration has begun. The orchestrator and the simulated host both feed it the run's
/// milestones and step-clock iterations and kill whom it names, so a kill fires at the same
/// moment of a run on both hosts.
#[derive(Debug, Clone)]
pub struct FaultPlan {
    schedule: FaultSchedule,
    alive: BTreeSet<Rank>,
    /// The robots dead now (killed or found dead, and not restarted since).
    killed: BTreeSet<Rank>,
    /// The iteration of each robot's latest death, for which named kills have fired.
    deaths: BTreeMap<Rank, u64>,
    /// The incarnation each restarted robot runs (absent: 0).
    incarnations: BTreeMap<Rank, Incarnation>,
    /// Indices into `schedule.restarts` that have fired.
    fired_restarts: BTreeSet<usize>,
    round: u64,
    /// Indices into `schedule.timed_kills` that have fired.
    fired_timed_kills: BTreeSet<usize>,
    /// Indices into `schedule.freezes` that have fired.
    fired_freezes: BTreeSet<usize>,
}

impl FaultPlan {
    /// The plan of `schedule` for a fleet of `team`.
    pub fn new(schedule: FaultSchedule, team: impl IntoIterator<Item = Rank>) -> FaultPlan {
        FaultPlan {
            schedule,
            alive: team.into_iter().collect(),
            killed: BTreeSet::new(),
            deaths: BTreeMap::new(),
            incarnations: BTreeMap::new(),
            fired_restarts: BTreeSet::new(),
            round: 0,
            fired_timed_kills: BTreeSet::new(),
            fired_freezes: BTreeSet::new(),
        }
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

    /// The robots dead now: killed (or found dead) and not restarted since.
    pub fn killed(&self) -> &BTreeSet<Rank> {
        &self.killed
    }

    /// The iteration from which `rank` must be stopped when it takes the token (a `:token` kill),
    /// for its driver's token trap ([`crate::host::Driver::trap_token_from`]).
    pub fn token_trap(&self, rank: Rank) -> Option<u64> {
        let kills = self
            .schedule
            .kills
            .iter()
            .filter(|k| k.while_holding_token && k.rank == rank && not_yet_fired(k, &self.deaths))
            .map(|k| k.at_iteration);
        let freezes = self.schedule.freezes.iter().filter(|f| f.while_holding_token && f.rank == rank).filter_map(|f| match f.at {
            Moment::Iteration(i) => Some(i),
            Moment::WorldMs(_) | Moment::Converged => None,
        });
        kills.chain(freezes).min()
    }

    /// `rank`'s token trap closed: kill it (a `:token` kill, unless it is the last robot), freeze
    /// it (a `:token` freeze, recorded as fired) or let it go on. Both hosts ask this one rule.
    pub fn on_trapped(&mut self, rank: Rank) -> TrapAction {
        let freeze = self
            .schedule
            .freezes
            .iter()
            .enumerate()
            .find(|(i, f)| f.while_holding_token && f.rank == rank && !self.fired_freezes.contains(i))
            .map(|(i, f)| (i, f.duration_ms));
        if let Some((index, duration_ms)) = freeze {
            self.fired_freezes.insert(index);
            return TrapAction::Freeze(duration_ms);
        }
        let killing = self.schedule.kills.iter().any(|k| k.while_holding_token && k.rank == rank && not_yet_fired(k, &self.deaths));
        if killing && self.may_kill(rank) {
            TrapAction::Kill
        } else {
            TrapAction::Release
        }
    }

    /// World time `now_ms` has come: the timed kills due (each once, never the last robot),
    /// with the iteration they die in.
    pub fn on_time(&mut self, now_ms: u64) -> Vec<(Rank, u64)> {
        let mut victims = Vec::new();
        for (index, kill) in self.schedule.timed_kills.iter().enumerate() {
            if kill.at_ms > now_ms || self.fired_timed_kills.contains(&index) {
                continue;
            }
            self.fired_timed_kills.insert(index);
            let alive_after = self.alive.len() - victims.len();
            if self.alive.contains(&kill.rank) && alive_after > 1 && !victims.iter().any(|(v, _)| *v == kill.rank) {
                victims.push((kill.rank, self.round));
            }
        }
        victims
    }

    /// The freezes (not `:token` ones) whose moment has come by iteration [`Self::round`] and
    /// world time `now_ms`, each `(rank, duration_ms)`, each once; a freeze of a dead robot is
    /// dropped. Hosts call it after every milestone, step-clock advance and timed wake-up.
    pub fn freezes_due(&mut self, now_ms: u64) -> Vec<(Rank, u64)> {
        let mut due = Vec::new();
        for (index, freeze) in self.schedule.freezes.iter().enumerate() {
            if freeze.while_holding_token || self.fired_freezes.contains(&index) {
                continue;
            }
            let come = match freeze.at {
                Moment::Iteration(i) => i <= self.round,
                Moment::WorldMs(t) => t <= now_ms,
                Moment::Converged => false,
            };
            if come {
                self.fired_freezes.insert(index);
                if self.alive.contains(&freeze.rank) {
                    due.push((freeze.rank, freeze.duration_ms));
                }
            }
        }
        due
    }

    /// The earliest world time at which a timed kill or freeze is still to fire, for the host's
    /// next wake-up.
    pub fn next_timed_ms(&self) -> Option<u64> {
        let kills = self.schedule.timed_kills.iter().enumerate().filter(|(i, _)| !self.fired_timed_kills.contains(i)).map(|(_, k)| k.at_ms);
        let freezes =
            self.schedule.freezes.iter().enumerate().filter(|(i, f)| !f.while_holding_token && !self.fired_freezes.contains(i)).filter_map(
                |(_, f)| match f.at {
                    Moment::WorldMs(t) => Some(t),
                    Moment::Iteration(_) | Moment::Converged => None,
                },
            );
        let restarts =
            self.schedule.restarts.iter().enumerate().filter(|(i, _)| !self.fired_restarts.contains(i)).filter_map(|(_, r)| match r.at {
                Moment::WorldMs(t) => Some(t),
                Moment::Iteration(_) | Moment::Converged => None,
            });
        kills.chain(freezes).chain(restarts).min()
    }

    /// The restarts whose moment has come by iteration [`Self::round`] and world time `now_ms`,
    /// each once, in the schedule's order. Hosts call it where they call
    /// [`Self::freezes_due`], and restart each robot named: kill it if it is alive (never
    /// refused, since it comes back at once), then [`Self::record_restart`] and start it again.
    pub fn restarts_due(&mut self, now_ms: u64) -> Vec<Rank> {
        let mut due = Vec::new();
        for (index, restart) in self.schedule.restarts.iter().enumerate() {
            if self.fired_restarts.contains(&index) {
                continue;
            }
            let come = match restart.at {
                Moment::Iteration(i) => i <= self.round,
                Moment::WorldMs(t) => t <= now_ms,
                Moment::Converged => false,
            };
            if come {
                self.fired_restarts.insert(index);
                due.push(restart.rank);
            }
        }
        due
    }

    /// `rank` was started again (after [`Self::record_death`] if it was alive): it is alive,
    /// and runs the returned incarnation, one more than its last.
    pub fn record_restart(&mut self, rank: Rank) -> Incarnation {
        let incarnation = self.incarnations.entry(rank).or_default();
        incarnation.0 = incarnation.0.saturating_add(1);
        self.killed.remove(&rank);
        self.alive.insert(rank);
        *incarnation
    }

    /// The incarnation `rank` runs (0 until it is restarted).
    pub fn incarnation(&self, rank: Rank) -> Incarnation {
        self.incarnations.get(&rank).copied().unwrap_or_default()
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
                self.schedule.victims_at_round_start(round, &self.alive, &self.deaths).into_iter().map(|v| (v, self.round)).collect()
            }
            Milestone::TokenTaken(round) => {
                if self.schedule.kills_on_token(rank, round, &self.deaths) && self.alive.len() > 1 && self.alive.contains(&rank) {
                    vec![(rank, self.round)]
                } else {
                    Vec::new()
                }
            }
            Milestone::LeftTeam | Milestone::CellKnown | Milestone::FirstCall => Vec::new(),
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
        let victims = self.schedule.victims_in_rounds(self.round, round, &self.alive, &self.deaths);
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
        if was_alive {
            self.deaths.insert(rank, self.round);
        }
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
        let schedule = FaultSchedule { kills: vec![], every: Some(KillEvery { iterations: 10, seed: 3 }), ..FaultSchedule::default() };
        let alive: BTreeSet<Rank> = [Rank(2)].into();
        assert!(schedule.victims_at_round_start(10, &alive, &BTreeMap::new()).is_empty());
        let alive: BTreeSet<Rank> = [Rank(0), Rank(1), Rank(2)].into();
        assert_eq!(schedule.victims_at_round_start(10, &alive, &BTreeMap::new()).len(), 1);
        assert!(schedule.victims_at_round_start(11, &alive, &BTreeMap::new()).is_empty());
    }

    #[test]
    fn the_grammar_reads_every_moment_and_names_the_bad_token() {
        assert_eq!(parse_fault("2@150").unwrap(), FaultSpec { rank: Rank(2), at: Moment::Iteration(150), on_token: false });
        assert_eq!(parse_fault("1@7:token").unwrap(), FaultSpec { rank: Rank(1), at: Moment::Iteration(7), on_token: true });
        assert_eq!(parse_fault("0@2.5s").unwrap().at, Moment::WorldMs(2500));
        assert_eq!(parse_fault("3@converged").unwrap().at, Moment::Converged);
        assert_eq!(
            parse_freeze("1@30+400").unwrap(),
            Freeze { rank: Rank(1), at: Moment::Iteration(30), while_holding_token: false, duration_ms: 400 }
        );
        assert!(parse_freeze("1@30:token+400").unwrap().while_holding_token);
        assert_eq!(parse_freeze("2@1.5s+20").unwrap().at, Moment::WorldMs(1500));
        assert_eq!(parse_kill_every("250").unwrap(), 250);
        assert_eq!(parse_kill_every("kill-every:40").unwrap(), 40);
        for (text, token) in [("x@1", "\"x\""), ("1@later", "\"later\""), ("1@2:later", "\"later\""), ("1@-3s", "\"-3s\"")] {
            let error = parse_fault(text).unwrap_err().to_string();
            assert!(error.contains(token), "{text}: {error}");
        }
        assert!(matches!(parse_fault("12"), Err(FaultSpecError::MissingAt { .. })));
        assert!(parse_fault("1@2.5s:token").unwrap_err().to_string().contains(":token"));
        assert!(parse_freeze("1@5").unwrap_err().to_string().contains("duration"));
        assert!(parse_freeze("1@5+soon").unwrap_err().to_string().contains("\"soon\""));
        assert!(parse_freeze("1@converged+5").is_err());
        assert!(parse_kill_every("kill-every:0").unwrap_err().to_string().contains("\"0\""));
        let mut schedule = FaultSchedule::default();
        assert!(schedule.add_kill("1@converged", parse_fault("1@converged").unwrap()).is_err());
        schedule.add_kill("1@2s", parse_fault("1@2s").unwrap()).unwrap();
        assert_eq!(schedule.timed_kills, vec![TimedKill { rank: Rank(1), at_ms: 2000 }]);
    }

    #[test]
    fn timed_faults_fire_once_at_their_time_and_token_freezes_take_the_trap() {
        let schedule = FaultSchedule {
            timed_kills: vec![TimedKill { rank: Rank(0), at_ms: 100 }, TimedKill { rank: Rank(1), at_ms: 100 }],
            freezes: vec![
                Freeze { rank: Rank(2), at: Moment::WorldMs(50), while_holding_token: false, duration_ms: 9 },
                Freeze { rank: Rank(1), at: Moment::Iteration(3), while_holding_token: true, duration_ms: 7 },
            ],
            ..FaultSchedule::default()
        };
        let mut plan = FaultPlan::new(schedule, (0..3).map(Rank));
        assert_eq!(plan.next_timed_ms(), Some(50));
        assert!(plan.freezes_due(49).is_empty());
        assert_eq!(plan.freezes_due(50), vec![(Rank(2), 9)]);
        assert!(plan.freezes_due(60).is_empty());
        assert_eq!(plan.next_timed_ms(), Some(100));
        assert_eq!(plan.token_trap(Rank(1)), Some(3));
        assert_eq!(plan.on_trapped(Rank(1)), TrapAction::Freeze(7));
        assert_eq!(plan.on_trapped(Rank(1)), TrapAction::Release);
        let victims = plan.on_time(100);
        assert_eq!(victims.len(), 2);
        for (victim, _) in &victims {
            plan.record_death(*victim);
        }
        assert!(plan.on_time(200).is_empty());
        assert_eq!(plan.next_timed_ms(), None);
    }

    #[test]
    fn a_restart_fires_once_and_a_later_kill_takes_the_new_incarnation() {
        assert_eq!(parse_restart("1@20").unwrap(), Restart { rank: Rank(1), at: Moment::Iteration(20) });
        assert_eq!(parse_restart("0@1.5s").unwrap().at, Moment::WorldMs(1500));
        assert!(parse_restart("1@20:token").unwrap_err().to_string().contains("\"token\""));
        assert!(parse_restart("1@converged").is_err());
        assert!(matches!(parse_restart("1"), Err(FaultSpecError::MissingAt { .. })));
        let schedule = FaultSchedule {
            kills: vec![
                Kill { rank: Rank(1), at_iteration: 5, while_holding_token: false },
                Kill { rank: Rank(1), at_iteration: 12, while_holding_token: false },
            ],
            restarts: vec![Restart { rank: Rank(1), at: Moment::Iteration(8) }, Restart { rank: Rank(2), at: Moment::WorldMs(40) }],
            ..FaultSchedule::default()
        };
        let mut plan = FaultPlan::new(schedule, (0..3).map(Rank));
        assert_eq!(plan.next_timed_ms(), Some(40));
        assert_eq!(plan.on_milestone(Rank(0), Milestone::IterationBegan(5)), vec![(Rank(1), 5)]);
        plan.record_death(Rank(1));
        assert!(plan.restarts_due(0).is_empty());
        plan.on_milestone(Rank(0), Milestone::IterationBegan(8));
        assert_eq!(plan.restarts_due(0), vec![Rank(1)]);
        assert_eq!(plan.record_restart(Rank(1)), Incarnation(1));
        assert!(plan.alive().contains(&Rank(1)) && !plan.killed().contains(&Rank(1)));
        // The kill at 5 has fired; the one at 12 takes the new incarnation.
        assert!(plan.on_milestone(Rank(0), Milestone::IterationBegan(9)).is_empty());
        assert_eq!(plan.on_milestone(Rank(0), Milestone::IterationBegan(12)), vec![(Rank(1), 12)]);
        assert_eq!(plan.restarts_due(40), vec![Rank(2)]);
        assert!(plan.restarts_due(50).is_empty());
        assert_eq!(plan.next_timed_ms(), None);
        assert_eq!(plan.incarnation(Rank(2)), Incarnation(0));
    }

    #[test]
    fn a_timed_kill_never_takes_the_last_robot() {
        let schedule = FaultSchedule {
            timed_kills: vec![TimedKill { rank: Rank(0), at_ms: 5 }, TimedKill { rank: Rank(1), at_ms: 5 }],
            ..FaultSchedule::default()
        };
        let mut plan = FaultPlan::new(schedule, (0..2).map(Rank));
        assert_eq!(plan.on_time(5), vec![(Rank(0), 0)]);
    }

    #[test]
    fn named_kills_fire_once() {
        let schedule = FaultSchedule {
            kills: vec![Kill { rank: Rank(1), at_iteration: 5, while_holding_token: false }],
            every: None,
            ..FaultSchedule::default()
        };
        let alive: BTreeSet<Rank> = [Rank(0), Rank(1)].into();
        assert!(schedule.victims_at_round_start(4, &alive, &BTreeMap::new()).is_empty());
        assert_eq!(schedule.victims_at_round_start(5, &alive, &BTreeMap::new()), vec![Rank(1)]);
        assert!(schedule.victims_at_round_start(6, &alive, &[(Rank(1), 5)].into()).is_empty());
    }

    #[test]
    fn several_iterations_at_once_kill_once_per_iteration_and_never_the_last() {
        let schedule = FaultSchedule { kills: Vec::new(), every: Some(KillEvery { iterations: 10, seed: 2 }), ..FaultSchedule::default() };
        let alive: BTreeSet<Rank> = (0..3).map(Rank).collect();
        // Iterations 1..=45 in one go: kills at 10 and 20, then only one robot is left.
        let victims = schedule.victims_in_rounds(0, 45, &alive, &BTreeMap::new());
        assert_eq!(victims.iter().map(|(_, round)| *round).collect::<Vec<_>>(), vec![10, 20]);
        assert_ne!(victims[0].0, victims[1].0);
    }
}
