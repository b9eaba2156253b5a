//! [`Driver`]: the one loop body every host runs around a node.
//!
//! A host owns a driver per node and does three things with it: hands it inputs
//! ([`Driver::handle`]), wakes it at [`Driver::next_wakeup`] ([`Driver::wake`]), and carries
//! out what [`Driver::poll_effect`] returns (send, command the body, record an event). Two rules
//! of the host protocol live here and nowhere else:
//!
//! - **The hold.** A node that outputs [`Output::Hold`] is busy for that long (FAST's critical
//!   section on a real robot, 5.9.2): its later outputs are released when the hold ends, and
//!   inputs that arrive meanwhile wait in order (bounded by [`MAX_INPUTS_DURING_HOLD`]) and are
//!   handed over then. Both environments therefore delay the same things: everything the node
//!   does after accepting the token, the move and the token's departure included.
//! - **The token trap.** A `:token` kill (thesis 5.9.1's failure inside a critical section) must
//!   find the robot holding the token. With [`Driver::trap_token_from`] set, the driver stops the
//!   node the moment it reports taking the token in that iteration or later: the event goes out,
//!   then [`Effect::Trapped`], and nothing more (the token never leaves). The host then kills
//!   the robot: the simulated host at once, the orchestrator on seeing the event. Without the
//!   trap, a live robot would pass the token on before its SIGKILL arrived.
//! - **The pause.** An operator's pause of a live run ([`Driver::pause`], [`Driver::resume`])
//!   stops the node's clock ([`PauseClock`]): inputs that arrive meanwhile wait in order, as in a
//!   hold, no timer fires, and the node is handed mission time (host time less the paused time),
//!   so every deadline it set (FAST's τ1 and τ2, a hold's end) moves by the length of the pause.
//!   A node never learns that it was paused.

use std::collections::VecDeque;

use super::node::{Family, HostedNode, Input, Milestone, NodeId, Output};
use super::pause::PauseClock;
use crate::time::Millis;

/// Inputs kept while a node holds; more are dropped with a warning (a hold is milliseconds to
/// seconds long, and a robot's inbox gets a few messages per iteration).
pub const MAX_INPUTS_DURING_HOLD: usize = 4096;

/// What the host must carry out for a node.
#[derive(Debug, Clone)]
pub enum Effect<F: Family> {
    /// Send `message` to `to`.
    Send {
        /// The receiver.
        to: NodeId,
        /// The message.
        message: F::Message,
    },
    /// Command the node's body.
    Command(F::Command),
    /// Record the node's event.
    Event(F::Event),
    /// The token trap closed: the node holds the token and does nothing more. Kill it.
    Trapped,
}

/// One node and the host protocol around it.
#[derive(Debug)]
pub struct Driver<F: Family, N> {
    node: N,
    /// The end of a hold in progress, in mission time.
    busy_until: Option<Millis>,
    /// Host time less the paused time: the only time the node sees.
    clock: PauseClock,
    /// Inputs that arrived during a hold or a pause, in order.
    waiting: VecDeque<Input<F>>,
    effects: VecDeque<Effect<F>>,
    /// Stop the node when it takes the token in this iteration or later.
    trap_from: Option<u64>,
    /// Stop the node at this milestone (a partition kill's moment).
    trap_at: Option<Milestone>,
    trapped: bool,
    /// Inputs dropped because a hold's queue was full.
    dropped: u64,
}

impl<F: Family, N: HostedNode<F>> Driver<F, N> {
    /// A driver for `node`, which has not started yet.
    pub fn new(node: N) -> Self {
        Driver {
            node,
            busy_until: None,
            clock: PauseClock::default(),
            waiting: VecDeque::new(),
            effects: VecDeque::new(),
            trap_from: None,
            trap_at: None,
            trapped: false,
            dropped: 0,
        }
    }

    /// Arms the token trap: the node stops when it takes the token in iteration `round` or later.
    pub fn trap_token_from(&mut self, round: u64) {
        self.trap_from = Some(round);
    }

    /// Arms a milestone trap: the node stops the moment it reports `milestone` (its event goes
    /// out, then [`Effect::Trapped`]), as the token trap does. A partition kill at `walls` or
    /// `auction` uses it, so that the robot dies at that moment on both hosts whatever the
    /// delivery delays.
    pub fn trap_at(&mut self, milestone: Milestone) {
        self.trap_at = Some(milestone);
    }

    /// The node.
    pub fn node(&self) -> &N {
        &self.node
    }

    /// Whether the token trap has closed (the node is stopped for good).
    pub fn is_trapped(&self) -> bool {
        self.trapped
    }

    /// Whether a hold is in progress.
    pub fn is_holding(&self) -> bool {
        self.busy_until.is_some()
    }

    /// Inputs dropped so far because a hold's queue was full.
    pub fn dropped_inputs(&self) -> u64 {
        self.dropped
    }

    /// Whether a pause is in progress.
    pub fn is_paused(&self) -> bool {
        self.clock.is_paused()
    }

    /// Pauses the node at host time `now`: it takes no input and no timer fires until
    /// [`Driver::resume`]. A second pause is ignored.
    pub fn pause(&mut self, now: Millis) {
        self.clock.pause(now);
    }

    /// Ends a pause at host time `now`: the node's clock goes on from where it stood, and the
    /// inputs that arrived meanwhile are handed over in order (unless a hold is still in
    /// progress). Without a pause, nothing happens.
    pub fn resume(&mut self, now: Millis) {
        if self.clock.resume(now).is_none() || self.trapped {
            return;
        }
        let now = self.clock.mission(now);
        self.drain(now);
        self.hand_over_waiting(now);
    }

    /// Hands `input` to the node at host time `now` (or keeps it until a hold or a pause ends).
    pub fn handle(&mut self, now: Millis, input: Input<F>) {
        if self.trapped {
            return;
        }
        let now = self.clock.mission(now);
        if self.busy_until.is_some() || self.clock.is_paused() {
            if self.waiting.len() < MAX_INPUTS_DURING_HOLD {
                self.waiting.push_back(input);
            } else {
                self.dropped += 1;
                tracing::warn!(dropped = self.dropped, "input dropped: the queue of a holding node is full");
            }
            return;
        }
        self.node.handle(now, input);
        self.drain(now);
    }

    /// The next host instant the driver wants [`Driver::wake`]: the end of a hold, else the
    /// node's own timer. `None` once trapped, and while paused.
    pub fn next_wakeup(&self) -> Option<Millis> {
        if self.trapped || self.clock.is_paused() {
            return None;
        }
        self.busy_until.or_else(|| self.node.poll_timeout()).map(|at| self.clock.host(at))
    }

    /// Wakes the driver at host time `now`: ends a hold that is over (releasing the node's later
    /// outputs, then its waiting inputs) or fires the node's timer if it is due. Nothing happens
    /// while paused.
    pub fn wake(&mut self, now: Millis) {
        if self.trapped || self.clock.is_paused() {
            return;
        }
        let now = self.clock.mission(now);
        match self.busy_until {
            Some(until) if until <= now => {
                self.busy_until = None;
                self.drain(now);
                self.hand_over_waiting(now);
            }
            Some(_) => {}
            None => {
                if self.node.poll_timeout().is_some_and(|at| at <= now) {
                    self.node.handle(now, Input::Timeout);
                    self.drain(now);
                }
            }
        }
    }

    /// Hands the inputs that waited to the node at mission time `now`, until one starts a hold.
    fn hand_over_waiting(&mut self, now: Millis) {
        while self.busy_until.is_none() && !self.trapped {
            let Some(input) = self.waiting.pop_front() else { break };
            self.node.handle(now, input);
            self.drain(now);
        }
    }

    /// Opens a closed token trap again (the host may not kill the node after all: it is the last
    /// robot alive), releasing what the node does next.
    pub fn release_trap(&mut self, now: Millis) {
        let now = self.clock.mission(now);
        if self.trapped {
            self.trapped = false;
            self.trap_from = None;
            self.trap_at = None;
            self.drain(now);
        }
    }

    /// The next effect to carry out.
    pub fn poll_effect(&mut self) -> Option<Effect<F>> {
        self.effects.pop_front()
    }

    fn drain(&mut self, now: Millis) {
        while self.busy_until.is_none() && !self.trapped && !self.clock.is_paused() {
            let Some(output) = self.node.poll_output() else { break };
            match output {
                Output::Send { to, message } => self.effects.push_back(Effect::Send { to, message }),
                Output::Command(command) => self.effects.push_back(Effect::Command(command)),
                Output::Hold { ms } => {
                    if ms > 0 {
                        self.busy_until = Some(now.plus(ms));
                    }
                }
                Output::Event(event) => {
                    let milestone = F::milestone(&event);
                    let trapped = matches!(
                        (milestone, self.trap_from),
                        (Some(Milestone::TokenTaken(round)), Some(from)) if round >= from
                    ) || (milestone.is_some() && milestone == self.trap_at);
                    self.effects.push_back(Effect::Event(event));
                    if trapped {
                        self.trapped = true;
                        self.waiting.clear();
                        self.effects.push_back(Effect::Trapped);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::node::Milestone;

    /// A family of plain numbers: a message `n` makes the toy node hold for `n` ms, then echo.
    #[derive(Debug)]
    enum Toy {}
    impl Family for Toy {
        type Start = ();
        type Message = u64;
        type Observation = ();
        type Command = u64;
        type Event = u64;
        fn milestone(event: &u64) -> Option<Milestone> {
            Some(Milestone::TokenTaken(*event))
        }
    }

    #[derive(Debug, Default)]
    struct Echo {
        outputs: VecDeque<Output<Toy>>,
        timer: Option<Millis>,
    }
    impl HostedNode<Toy> for Echo {
        fn handle(&mut self, now: Millis, input: Input<Toy>) {
            match input {
                Input::Message { from, message } => {
                    self.outputs.push_back(Output::Event(message));
                    self.outputs.push_back(Output::Hold { ms: message });
                    self.outputs.push_back(Output::Command(now.0));
                    self.outputs.push_back(Output::Send { to: from, message });
                }
                Input::Timeout => self.outputs.push_back(Output::Command(now.0)),
                _ => {}
            }
        }
        fn poll_output(&mut self) -> Option<Output<Toy>> {
            self.outputs.pop_front()
        }
        fn poll_timeout(&self) -> Option<Millis> {
            self.timer
        }
    }

    fn drained(driver: &mut Driver<Toy, Echo>) -> Vec<String> {
        std::iter::from_fn(|| driver.poll_effect()).map(|e| format!("{e:?}")).collect()
    }

    #[test]
    fn a_hold_delays_the_later_outputs_and_the_inputs_that_arrive_meanwhile() {
        let mut driver = Driver::new(Echo::default());
        driver.handle(Millis(10), Input::Message { from: NodeId::Central, message: 5 });
        assert_eq!(drained(&mut driver), vec!["Event(5)"]);
        assert_eq!(driver.next_wakeup(), Some(Millis(15)));
        driver.handle(Millis(12), Input::Message { from: NodeId::Central, message: 0 });
        driver.wake(Millis(14));
        assert!(drained(&mut driver).is_empty(), "nothing leaves before the hold ends");
        driver.wake(Millis(15));
        // The held outputs first, stamped with the input's time; then the waiting input's.
        assert_eq!(
            drained(&mut driver),
            vec!["Command(10)", "Send { to: Central, message: 5 }", "Event(0)", "Command(15)", "Send { to: Central, message: 0 }"]
        );
        assert_eq!(driver.next_wakeup(), None);
    }

    #[test]
    fn the_token_trap_stops_the_node_after_the_event() {
        let mut driver = Driver::new(Echo::default());
        driver.trap_token_from(3);
        driver.handle(Millis(0), Input::Message { from: NodeId::Central, message: 0 });
        assert_eq!(drained(&mut driver).len(), 3, "iteration 0 is before the trap");
        driver.handle(Millis(1), Input::Message { from: NodeId::Central, message: 4 });
        assert_eq!(drained(&mut driver), vec!["Event(4)", "Trapped"]);
        driver.handle(Millis(2), Input::Message { from: NodeId::Central, message: 0 });
        driver.wake(Millis(100));
        assert!(drained(&mut driver).is_empty());
        assert!(driver.is_trapped());
        assert_eq!(driver.next_wakeup(), None);
    }

    #[test]
    fn a_pause_stops_the_nodes_clock_and_keeps_its_inputs_in_order() {
        let mut driver = Driver::new(Echo { timer: Some(Millis(7)), ..Echo::default() });
        driver.handle(Millis(2), Input::Message { from: NodeId::Central, message: 0 });
        assert_eq!(drained(&mut driver).len(), 3);
        driver.pause(Millis(5));
        assert!(driver.is_paused());
        assert_eq!(driver.next_wakeup(), None, "no timer fires while paused");
        driver.wake(Millis(50));
        driver.handle(Millis(60), Input::Message { from: NodeId::Central, message: 0 });
        assert!(drained(&mut driver).is_empty(), "a paused node takes no input");
        driver.resume(Millis(105));
        // The waiting input is handed over at the mission time of the pause (5), and the timer
        // set for 7 is now due 100 ms later on the host's clock.
        assert_eq!(drained(&mut driver), vec!["Event(0)", "Command(5)", "Send { to: Central, message: 0 }"]);
        assert_eq!(driver.next_wakeup(), Some(Millis(107)));
        driver.wake(Millis(106));
        assert!(drained(&mut driver).is_empty());
        driver.wake(Millis(107));
        assert_eq!(drained(&mut driver), vec!["Command(7)"], "the node sees mission time");
    }

    #[test]
    fn a_pause_during_a_hold_lengthens_the_hold_by_the_pause() {
        let mut driver = Driver::new(Echo::default());
        driver.handle(Millis(10), Input::Message { from: NodeId::Central, message: 5 });
        assert_eq!(drained(&mut driver), vec!["Event(5)"]);
        driver.pause(Millis(12));
        driver.resume(Millis(1012));
        assert!(drained(&mut driver).is_empty(), "the hold is not over");
        assert_eq!(driver.next_wakeup(), Some(Millis(1015)));
        driver.wake(Millis(1015));
        assert_eq!(drained(&mut driver), vec!["Command(10)", "Send { to: Central, message: 5 }"]);
    }

    /// The rule on the node it was made for: a FAST robot waiting for the token (τ1 armed) is
    /// paused for far longer than τ1 + τ2 and issues no beacon; after the resume its τ1 lies as
    /// far ahead as it did at the pause.
    #[test]
    fn a_paused_fast_robot_takes_no_pause_for_a_lost_token() {
        use crate::coverage::fast::PreferredDirection;
        use crate::coverage::fast::{FastEvent, FastTiming};
        use crate::coverage::node::{robot_node, Algorithm, AlgorithmParams, NodeEvent, RobotSetup};
        use crate::coverage::Rank;
        use crate::grid::{Cell, GridSize};
        use crate::host::node::CoverageFamily;

        let size = GridSize { height: 5, width: 5 };
        let timing = FastTiming { token_timeout_ms: 100, beacon_timeout_ms: 40 };
        let setup = RobotSetup {
            rank: Rank(0),
            team: vec![Rank(0), Rank(1)],
            size,
            preferred_direction: PreferredDirection::North,
            fast_timing: timing,
            seed: 1,
            params: AlgorithmParams::default(),
            token_hold_ms: 0,
            join: None,
        };
        let mut driver: Driver<CoverageFamily, _> = Driver::new(robot_node(Algorithm::Fast, &setup));
        let reading = |at| crate::coverage::testing::open_reading(size, at);
        let beacons = |driver: &mut Driver<CoverageFamily, _>| {
            std::iter::from_fn(|| driver.poll_effect())
                .filter(|e| matches!(e, Effect::Event(NodeEvent::Fast(FastEvent::BeaconIssued { .. }))))
                .count()
        };
        driver.handle(Millis(0), Input::Start(()));
        // The monitor senses, passes the token on and moves; once the step is done it waits for
        // the token, with τ1 armed.
        driver.handle(Millis(1), Input::Observation(reading(Cell::new(2, 2))));
        driver.handle(Millis(10), Input::Observation(reading(Cell::new(1, 2))));
        assert_eq!(beacons(&mut driver), 0);
        assert_eq!(driver.next_wakeup(), Some(Millis(110)));
        driver.pause(Millis(20));
        driver.wake(Millis(5_000));
        assert_eq!(beacons(&mut driver), 0, "a beacon during the pause");
        driver.resume(Millis(5_020));
        assert_eq!(driver.next_wakeup(), Some(Millis(5_110)), "τ1 lies 90 ms ahead after the pause, as at it");
        driver.wake(Millis(5_109));
        assert_eq!(beacons(&mut driver), 0);
        // Without the token, τ1 still runs out, 100 ms of mission time after it was armed.
        driver.wake(Millis(5_110));
        assert_eq!(beacons(&mut driver), 1);
    }

    #[test]
    fn a_due_timer_fires_once() {
        let mut driver = Driver::new(Echo { timer: Some(Millis(7)), ..Echo::default() });
        driver.wake(Millis(6));
        assert!(drained(&mut driver).is_empty());
        driver.wake(Millis(7));
        assert_eq!(drained(&mut driver), vec!["Command(7)"]);
    }
}
