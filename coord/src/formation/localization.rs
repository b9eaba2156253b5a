//! Where a formation robot's Look gets its positions (thesis 3.6.1, 3.6.2.2): from the world's
//! exact poses (`truth`), or only from an overhead camera's decoded configurations (`camera`),
//! and the host rule that makes a camera-fed Look safe ([`CameraGate`]).
//!
//! In the thesis's test bed a PC decodes the overhead camera's frames, and a robot pulls the
//! latest configuration when it is activated. Such a configuration has an age (it was captured a
//! frame period or more ago) and can be incomplete (a marker out of frame, not identified) or
//! stop coming (the localizer died). The rule every host applies, written once here so the
//! simulated and the live host cannot differ:
//!
//! 1. **Start.** A robot starts on the first configuration that shows every robot of the team
//!    ([`shows_team`]), so that all robots fix STATE's ring from the same picture. Until then it
//!    waits.
//! 2. **An arrival is seen before it is reported.** When the body reaches its goal, the node is
//!    told only once a configuration captured at or after that instant has been handed to it
//!    ([`CameraGate::handle_arrived`], [`CameraGate::handle_configuration`]). The activation
//!    cycle (a critical section for STATE's neighbours, a tick for DK's clock) therefore ends
//!    with the robot's new position in every later Look, as it does with exact poses; without it
//!    a neighbour could look at a frame taken while the robot was still driving.
//! 3. **Age limit.** A configuration received more than [`CameraRule::max_age_ms`] ago (host
//!    time) is stale: the host hands the node an empty view, in which the robot does not find
//!    itself, so it stays where it is (STATE and DK treat a robot missing from its own view as a
//!    silent activation). The next configuration ends it. A robot missing from a fresh
//!    configuration is in the same position: it does not move until it is seen.
//!
//! So a localizer that dies stops the team: robots whose body is still driving finish their
//! move but never see the arrival reported (their activation, and so their neighbours' forks or
//! DK's tick, stays open), and every other robot looks at an empty view. A host that must end
//! such a run (the orchestrator: `localizer_lost`) does so by watching the localizer process.

use serde::{Deserialize, Serialize};

use crate::formation::node::RobotId;
use crate::time::Millis;

/// Where robots' views come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Localization {
    /// The world's exact poses (the published CSC of `world::stage`).
    #[default]
    Truth,
    /// Only the configurations an overhead-camera localizer decodes from rendered frames.
    Camera,
}

impl Localization {
    /// Both, in the order reports list them.
    pub const ALL: [Localization; 2] = [Localization::Truth, Localization::Camera];

    /// The name on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            Localization::Truth => "truth",
            Localization::Camera => "camera",
        }
    }

    /// Parses a name produced by [`Localization::name`].
    pub fn parse(name: &str) -> Option<Localization> {
        Localization::ALL.into_iter().find(|l| l.name() == name)
    }
}

/// The camera rule's one parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraRule {
    /// A configuration received longer ago than this (host milliseconds) is stale.
    pub max_age_ms: u64,
}

/// Whether a configuration showing `seen` shows every robot of `team` (rule 1).
pub fn shows_team(seen: &[RobotId], team: &[RobotId]) -> bool {
    team.iter().all(|id| seen.contains(id))
}

/// One robot's host side of the camera rule (see the module docs): the held arrival and the age
/// of the latest configuration. World times are milliseconds of the world's clock (capture
/// stamps, arrivals); host times are the host's own clock (equal to world time on the simulated
/// host).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraGate {
    rule: CameraRule,
    /// When the latest configuration was received (host time).
    received: Option<Millis>,
    /// The latest configuration's capture time (world ms).
    captured_ms: Option<u64>,
    /// An arrival not yet reported, at this world time.
    held_arrival_ms: Option<u64>,
    /// Whether the node was handed an empty view because the configuration went stale.
    stale: bool,
}

impl CameraGate {
    /// A gate with no configuration yet.
    pub fn new(rule: CameraRule) -> Self {
        CameraGate { rule, received: None, captured_ms: None, held_arrival_ms: None, stale: false }
    }

    /// A configuration captured at world time `captured_ms` is handed to the node at host time
    /// `now`. Returns whether the held arrival is now to be reported (after the view).
    pub fn handle_configuration(&mut self, now: Millis, captured_ms: u64) -> bool {
        self.received = Some(now);
        self.stale = false;
        // Configurations can in principle come out of order (a restarted localizer): the
        // newest capture counts.
        self.captured_ms = Some(self.captured_ms.map_or(captured_ms, |c| c.max(captured_ms)));
        match self.held_arrival_ms {
            Some(at) if captured_ms >= at => {
                self.held_arrival_ms = None;
                true
            }
            _ => false,
        }
    }

    /// The body arrived at world time `at_ms`. Returns whether the node may be told now (a
    /// configuration captured at or after it was already handed over); otherwise the arrival is
    /// held for [`CameraGate::handle_configuration`].
    pub fn handle_arrived(&mut self, at_ms: u64) -> bool {
        if self.captured_ms.is_some_and(|c| c >= at_ms) {
            return true;
        }
        self.held_arrival_ms = Some(at_ms);
        false
    }

    /// Whether an arrival is held.
    pub fn holds_arrival(&self) -> bool {
        self.held_arrival_ms.is_some()
    }

    /// When the latest configuration goes stale (host time), unless it already has.
    pub fn poll_timeout(&self) -> Option<Millis> {
        if self.stale {
            return None;
        }
        self.received.map(|r| r.plus(self.rule.max_age_ms))
    }

    /// Called at host time `now`: returns true exactly once when the latest configuration has
    /// gone stale, when the host hands the node an empty view.
    pub fn handle_timeout(&mut self, now: Millis) -> bool {
        match self.poll_timeout() {
            Some(due) if now >= due => {
                self.stale = true;
                true
            }
            _ => false,
        }
    }

    /// Whether the node currently holds an empty view for want of a fresh configuration.
    pub fn is_stale(&self) -> bool {
        self.stale
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::coverage::Rank;

    #[test]
    fn an_arrival_waits_for_a_frame_captured_at_or_after_it() {
        let mut gate = CameraGate::new(CameraRule { max_age_ms: 1000 });
        assert!(!gate.handle_configuration(Millis(0), 0));
        assert!(!gate.handle_arrived(150), "no frame of the arrival yet");
        assert!(gate.holds_arrival());
        assert!(!gate.handle_configuration(Millis(100), 100), "a frame from before the arrival");
        assert!(gate.handle_configuration(Millis(200), 200), "the first frame after it releases it");
        assert!(!gate.holds_arrival());
        assert!(!gate.handle_configuration(Millis(300), 300), "released once");
        // A frame stamped at the instant of the arrival shows the body arrived.
        assert!(!gate.handle_arrived(400));
        assert!(gate.handle_configuration(Millis(400), 400));
        // An arrival older than the latest frame is reported at once.
        assert!(gate.handle_arrived(350));
    }

    #[test]
    fn a_configuration_goes_stale_once_after_the_age_limit() {
        let mut gate = CameraGate::new(CameraRule { max_age_ms: 500 });
        assert_eq!(gate.poll_timeout(), None, "nothing to age before the first configuration");
        gate.handle_configuration(Millis(1000), 40);
        assert_eq!(gate.poll_timeout(), Some(Millis(1500)));
        assert!(!gate.handle_timeout(Millis(1499)));
        assert!(gate.handle_timeout(Millis(1500)));
        assert!(gate.is_stale());
        assert!(!gate.handle_timeout(Millis(2000)), "stale is reported once");
        assert_eq!(gate.poll_timeout(), None);
        gate.handle_configuration(Millis(2100), 50);
        assert!(!gate.is_stale());
        assert_eq!(gate.poll_timeout(), Some(Millis(2600)));
    }

    #[test]
    fn the_team_starts_only_when_everyone_is_seen() {
        let team = [Rank(0), Rank(1), Rank(2)];
        assert!(!shows_team(&[Rank(0), Rank(2)], &team));
        assert!(shows_team(&[Rank(2), Rank(1), Rank(0), Rank(7)], &team));
        assert_eq!(Localization::parse("camera"), Some(Localization::Camera));
        assert_eq!(Localization::parse(Localization::Truth.name()), Some(Localization::Truth));
        assert_eq!(Localization::parse("gps"), None);
    }
}
