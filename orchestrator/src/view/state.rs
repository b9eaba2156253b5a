//! The view's picture of a live coverage run, folded from the same trace records that go to
//! `trace.jsonl` (all of them, whatever `--trace` keeps in the file), so the page shows what the
//! trace says and nothing else.
//!
//! Every piece is bounded: the visit grid and the first-visit log by the map's cell count, each
//! robot's trail by [`TRAIL_CAP`], the recent events by [`EVENT_CAP`]. A [`Cursor`] is one
//! reader's position in the append-only parts; [`ViewState::frame`] gives what is new for it,
//! itself capped per frame, so a reader that fell behind catches up over several frames and a
//! reader that never reads costs nothing.
//!
//! On a ROS map the picture knows the map's frame ([`ViewState::in_frame`]) and gives every
//! robot's cell in metres in it too (`at_m`, the rule of the trace's `at_m`,
//! [`crate::maps::MapFrame::cell_centre`]).
//!
//! The same picture serves a live run (folded as the follow loop writes the trace) and a replay
//! of a finished one (`orchestrator replay`, [`crate::view::replay`], folded from `trace.jsonl`
//! at the replay's pace): one fold, so a replay shows exactly what the live view showed.

use std::collections::VecDeque;

use coord::coverage::fast::FastEvent;
use coord::coverage::node::CoverageEvent;
use coord::coverage::Rank;
use coord::grid::{Cell, GridSize};
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use serde::Serialize;

/// Cells of a robot's trail kept for readers that join late or fall behind (the page keeps the
/// whole trail it has seen).
pub const TRAIL_CAP: usize = 4096;
/// Recent recovery events kept.
pub const EVENT_CAP: usize = 64;
/// At most this many first visits in one frame.
pub const FRAME_VISITS_CAP: usize = 20_000;

/// What the page needs once: the map and the team.
#[derive(Debug, Clone, Serialize)]
pub struct ViewInit {
    /// The algorithm's name.
    pub algorithm: String,
    /// Grid rows.
    pub rows: u16,
    /// Grid columns.
    pub cols: u16,
    /// Row-major, one character per cell: `#` blocked, `.` free.
    pub blocked: String,
    /// Reachable free cells (the denominator of coverage %).
    pub free_cells: u64,
    /// Start cells `[row, col]` by rank.
    pub starts: Vec<[u16; 2]>,
    /// Set when the page shows a replay (`orchestrator replay`) rather than a live run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayInfo>,
    /// A ROS map's frame, in which the frames' `at_m` are; absent for a Moving AI map.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_frame: Option<crate::maps::MapFrame>,
}

/// What a replay's page needs to know of the whole trace.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayInfo {
    /// The highest iteration in the trace (the end of the seek range).
    pub last_iteration: u64,
    /// The last record's stamp, in trace milliseconds.
    pub end_ms: u64,
    /// Trace milliseconds per wall millisecond.
    pub speed: f64,
}

/// Where a replay stands.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ReplayPosition {
    /// The trace time shown, in milliseconds.
    pub t_ms: u64,
    /// Whether every record has been shown.
    pub finished: bool,
}

/// A picture's panel of events: the last [`EVENT_CAP`] kept, and a count of all, so that each
/// reader gets those it has not seen (fewer if it fell more than the cap behind).
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    kept: VecDeque<ViewEvent>,
    total: u64,
}

impl EventLog {
    /// Adds an event, forgetting the oldest kept one when full.
    pub fn push(&mut self, event: ViewEvent) {
        if self.kept.len() == EVENT_CAP {
            self.kept.pop_front();
        }
        self.kept.push_back(event);
        self.total += 1;
    }

    /// The events after the reader's count `seen`, which moves to the end.
    pub fn since(&self, seen: &mut u64) -> Vec<ViewEvent> {
        let new = self.total.saturating_sub(*seen).min(self.kept.len() as u64) as usize;
        *seen = self.total;
        self.kept.iter().skip(self.kept.len() - new).cloned().collect()
    }
}

/// What a picture knows of the replay that drives it, the same for every mission: whether it is
/// paused, where it stands, and the rebuild counter that makes every reader of an older generation
/// start over from the `init` event after a seek. A live run's picture keeps the default (never
/// a replay; a coverage run's operator pause sets `paused`).
#[derive(Debug, Clone, Default)]
pub struct ReplayControl {
    paused: bool,
    generation: u64,
    position: Option<ReplayPosition>,
}

impl ReplayControl {
    /// The picture is now a replay's, at its start.
    pub fn start(&mut self) {
        self.position = Some(ReplayPosition { t_ms: 0, finished: false });
    }

    /// Where the replay stands.
    pub fn set_position(&mut self, position: ReplayPosition) {
        self.position = Some(position);
    }

    /// The run or the replay was paused (`true`) or resumed.
    pub fn set_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// Whether it is paused.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// A replay's position; `None` for a live run.
    pub fn position(&self) -> Option<ReplayPosition> {
        self.position
    }

    /// The rebuild counter.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// `next` replaces the picture this one controls (a seek): it keeps the pause and starts a
    /// new generation.
    pub fn hand_on_to(&self, next: &mut ReplayControl) {
        next.generation = self.generation + 1;
        next.paused = self.paused;
    }
}

/// One robot as the trace tells it.
#[derive(Debug, Clone)]
struct RobotView {
    cell: Cell,
    /// The cell it is heading for: FAST's allotted (flagged) frontier, `target_selected`; the
    /// other algorithms' goal, `goal_set`.
    target: Option<Cell>,
    /// Moves seen so far; the trail holds the cells of the last `trail.len()` of them.
    moves: u64,
    trail: VecDeque<Cell>,
    /// `killed` or `excluded`, with the iteration.
    down: Option<(&'static str, u64)>,
}

/// A recovery event for the panel.
#[derive(Debug, Clone, Serialize)]
pub struct ViewEvent {
    /// Milliseconds into the run (the trace's stamp).
    pub t_ms: u64,
    /// What happened, in words.
    pub text: String,
}

/// The run's picture.
#[derive(Debug, Clone)]
pub struct ViewState {
    init: ViewInit,
    /// Per cell: 0 unvisited, `r + 1` first visited by robot `r`.
    visitor: Vec<u16>,
    /// Cell indices in the order of their first visit, with the visitor (starts first).
    first_visits: Vec<(u32, u16)>,
    robots: Vec<RobotView>,
    moves: u64,
    redundant_moves: u64,
    iteration: u64,
    token_holder: Option<u16>,
    token_to: Option<u16>,
    ring: Vec<u16>,
    epoch: u64,
    events: EventLog,
    ended: Option<String>,
    records: u64,
    /// The replay's pause, position and rebuild counter (a live run's pause too).
    pub(crate) control: ReplayControl,
}

/// One reader's position in the append-only parts of a [`ViewState`].
#[derive(Debug, Clone, Default)]
pub struct Cursor {
    pub(crate) visits: usize,
    pub(crate) robot_moves: Vec<u64>,
    pub(crate) events: u64,
}

/// A robot in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct FrameRobot {
    /// Its rank.
    pub rank: u16,
    /// Where it stands (where it stopped, if down).
    pub cell: [u16; 2],
    /// On a ROS map: the centre of `cell` in metres in the map frame, `[x, y]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_m: Option<[f64; 2]>,
    /// The cell it is heading for, `[row, col]`: FAST's flagged frontier (its last
    /// `target_selected`), the other algorithms' goal (`goal_set`); none once it is down.
    pub target: Option<[u16; 2]>,
    /// Moves it has made.
    pub moves: u64,
    /// `alive`, `killed` or `excluded`.
    pub state: &'static str,
    /// The iteration it went down in.
    pub down_at: Option<u64>,
    /// Whether `trail` restarts the trail (the reader fell behind more than [`TRAIL_CAP`]).
    pub trail_reset: bool,
    /// Cells entered since the reader's previous frame, oldest first.
    pub trail: Vec<[u16; 2]>,
}

/// What a reader gets per tick: the whole status, and what is new since its last frame.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// The highest iteration begun.
    pub iteration: u64,
    /// Visited cells (starts included).
    pub visited: u64,
    /// `100 * visited / free_cells`.
    pub coverage_pct: f64,
    /// Moves seen.
    pub moves: u64,
    /// Moves into visited cells.
    pub redundant_moves: u64,
    /// `100 * redundant_moves / free_cells`, as in metrics.json.
    pub redundancy_pct: f64,
    /// Robots alive.
    pub alive: usize,
    /// FAST: the robot in its critical section, if any.
    pub token_holder: Option<u16>,
    /// FAST: the robot the token was last released to.
    pub token_to: Option<u16>,
    /// FAST: the ring in order (the team in rank order until a ring is re-formed).
    pub ring: Vec<u16>,
    /// FAST: the ring configuration number.
    pub epoch: u64,
    /// Every robot.
    pub robots: Vec<FrameRobot>,
    /// New first visits: `[row, col, rank]`.
    pub visits: Vec<[u16; 3]>,
    /// New recovery events.
    pub events: Vec<ViewEvent>,
    /// Why the run ended, once it has.
    pub ended: Option<String>,
    /// Trace records folded in: the frame is the picture of the first `records` lines of a
    /// full `trace.jsonl`.
    pub records: u64,
    /// Whether the operator has paused the run (or the replay).
    pub paused: bool,
    /// A replay's position.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayPosition>,
}

impl ViewState {
    /// The picture before the first move: the robots on their start cells.
    pub fn new(algorithm: String, size: GridSize, blocked: &[bool], free_cells: u64, starts: &[Cell], fast: bool) -> ViewState {
        let cells = size.cell_count();
        let text: String = (0..cells).map(|i| if blocked.get(i).copied().unwrap_or(true) { '#' } else { '.' }).collect();
        let init = ViewInit {
            algorithm,
            rows: size.height,
            cols: size.width,
            blocked: text,
            free_cells,
            starts: starts.iter().map(|c| [c.row, c.col]).collect(),
            replay: None,
            map_frame: None,
        };
        let mut state = ViewState {
            init,
            visitor: vec![0; cells],
            first_visits: Vec::new(),
            robots: starts.iter().map(|c| RobotView { cell: *c, target: None, moves: 0, trail: VecDeque::new(), down: None }).collect(),
            moves: 0,
            redundant_moves: 0,
            iteration: 0,
            token_holder: None,
            token_to: None,
            ring: if fast { (0..starts.len() as u16).collect() } else { Vec::new() },
            epoch: 0,
            events: EventLog::default(),
            ended: None,
            records: 0,
            control: ReplayControl::default(),
        };
        for (rank, cell) in starts.iter().enumerate() {
            state.visit(*cell, rank as u16);
        }
        state
    }

    /// The picture of a run on a ROS map whose frame is `frame` (`None`: a map without one).
    pub fn in_frame(mut self, frame: Option<crate::maps::MapFrame>) -> ViewState {
        self.init.map_frame = frame;
        self
    }

    /// The map and the team.
    pub fn init(&self) -> &ViewInit {
        &self.init
    }

    fn index(&self, cell: Cell) -> Option<usize> {
        (cell.row < self.init.rows && cell.col < self.init.cols)
            .then(|| usize::from(cell.row) * usize::from(self.init.cols) + usize::from(cell.col))
    }

    fn visit(&mut self, cell: Cell, rank: u16) {
        if let Some(i) = self.index(cell) {
            if self.visitor[i] == 0 {
                self.visitor[i] = rank.saturating_add(1);
                self.first_visits.push((i as u32, rank));
            }
        }
    }

    fn note(&mut self, t_ms: u64, text: String) {
        self.events.push(ViewEvent { t_ms, text });
    }

    /// Folds one trace record in. Records of unknown robots are ignored.
    pub fn record(&mut self, record: &TraceRecord) {
        self.records += 1;
        let rank = record.rank.map(|r| r.0);
        match &record.event {
            TraceEvent::Host(HostEvent::Moved { to, round, redundant, .. }) => {
                let Some(r) = rank else { return };
                let Some(robot) = self.robots.get_mut(usize::from(r)) else { return };
                robot.cell = *to;
                robot.moves += 1;
                if robot.trail.len() == TRAIL_CAP {
                    robot.trail.pop_front();
                }
                robot.trail.push_back(*to);
                self.moves += 1;
                if *redundant {
                    self.redundant_moves += 1;
                }
                self.iteration = self.iteration.max(*round);
                self.visit(*to, r);
            }
            TraceEvent::Host(HostEvent::Killed { round, cell }) | TraceEvent::Host(HostEvent::Excluded { round, cell }) => {
                let Some(r) = rank else { return };
                let how = if matches!(record.event, TraceEvent::Host(HostEvent::Killed { .. })) { "killed" } else { "excluded" };
                if let Some(robot) = self.robots.get_mut(usize::from(r)) {
                    robot.down = Some((how, *round));
                    if let Some(cell) = cell {
                        robot.cell = *cell;
                    }
                }
                if self.token_holder == Some(r) {
                    self.token_holder = None;
                }
                self.note(record.t_ms, format!("robot {r} {how} at iteration {round}"));
            }
            TraceEvent::Host(HostEvent::Restarted { round, incarnation, cell }) => {
                let Some(r) = rank else { return };
                if let Some(robot) = self.robots.get_mut(usize::from(r)) {
                    robot.down = None;
                    if let Some(cell) = cell {
                        robot.cell = *cell;
                    }
                }
                if self.token_holder == Some(r) {
                    self.token_holder = None;
                }
                self.note(record.t_ms, format!("robot {r} restarted at iteration {round} (incarnation {incarnation})"));
            }
            TraceEvent::Host(HostEvent::CoverageComplete { round }) => {
                self.note(record.t_ms, format!("coverage complete at iteration {round}"));
            }
            TraceEvent::Host(HostEvent::Frozen { round, duration_ms, holding_token }) => {
                let Some(r) = rank else { return };
                let token = if *holding_token { " holding the token" } else { "" };
                self.note(record.t_ms, format!("robot {r} frozen for {duration_ms} ms{token} at iteration {round}"));
            }
            TraceEvent::Host(HostEvent::Thawed { round }) => {
                let Some(r) = rank else { return };
                self.note(record.t_ms, format!("robot {r} resumed at iteration {round}"));
            }
            TraceEvent::Host(HostEvent::Paused { round, .. }) => {
                self.note(record.t_ms, format!("paused by the operator at iteration {round}"));
            }
            TraceEvent::Host(HostEvent::Resumed { round, paused_ms, .. }) => {
                self.note(record.t_ms, format!("resumed at iteration {round} after a pause of {paused_ms} ms"));
            }
            TraceEvent::Fast(event) => self.fast(record.t_ms, rank, event),
            TraceEvent::Coverage(CoverageEvent::GoalSet { cell }) => self.set_target(rank, *cell),
            TraceEvent::Coverage(_) => {}
        }
    }

    fn set_target(&mut self, rank: Option<u16>, target: Option<Cell>) {
        if let Some(robot) = rank.and_then(|r| self.robots.get_mut(usize::from(r))) {
            robot.target = target;
        }
    }

    fn fast(&mut self, t_ms: u64, rank: Option<u16>, event: &FastEvent) {
        match event {
            FastEvent::TargetSelected { cell, .. } => self.set_target(rank, *cell),
            FastEvent::RoundStarted { round } => self.iteration = self.iteration.max(*round),
            FastEvent::TokenAccepted { epoch, .. } => {
                self.token_holder = rank;
                self.token_to = None;
                self.epoch = self.epoch.max(*epoch);
            }
            FastEvent::TokenReleased { to, .. } => {
                if self.token_holder == rank {
                    self.token_holder = None;
                }
                self.token_to = Some(to.0);
            }
            FastEvent::BeaconIssued { .. } => {
                if let Some(r) = rank {
                    self.note(t_ms, format!("robot {r} timed out waiting for the token and issued a beacon"));
                }
            }
            FastEvent::RingFormed { epoch, ring, removed, resume_from } => {
                self.ring = ring.iter().map(|r: &Rank| r.0).collect();
                self.epoch = self.epoch.max(*epoch);
                let removed: Vec<String> = removed.iter().map(|r| r.0.to_string()).collect();
                self.note(
                    t_ms,
                    format!(
                        "ring re-formed (configuration {epoch}) without [{}]; the token resumes from robot {}",
                        removed.join(", "),
                        resume_from.0
                    ),
                );
            }
            _ => {}
        }
    }

    /// Makes this the picture of a replay of a trace described by `info`.
    pub fn set_replay(&mut self, info: ReplayInfo) {
        self.init.replay = Some(info);
        self.control.start();
    }

    /// Replaces the picture with `next` (a replay's seek), keeping the pause and bumping the
    /// generation so that every reader starts over.
    pub fn replace_with(&mut self, mut next: ViewState) {
        self.control.hand_on_to(&mut next.control);
        *self = next;
    }

    /// The run ended for `reason`.
    pub fn end(&mut self, reason: &str) {
        self.ended = Some(reason.to_owned());
    }

    /// Whether the run has ended.
    pub fn ended(&self) -> bool {
        self.ended.is_some()
    }

    /// Visited cells, starts included.
    pub fn visited(&self) -> u64 {
        self.first_visits.len() as u64
    }

    /// `100 * visited / free_cells`.
    pub fn coverage_pct(&self) -> f64 {
        100.0 * self.visited().min(self.init.free_cells) as f64 / self.init.free_cells.max(1) as f64
    }

    /// Robots not marked killed or excluded.
    pub fn alive(&self) -> usize {
        self.robots.iter().filter(|r| r.down.is_none()).count()
    }

    /// The highest iteration begun, as the trace tells it.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// What is new for `cursor`, which moves past it.
    pub fn frame(&self, cursor: &mut Cursor) -> Frame {
        cursor.robot_moves.resize(self.robots.len(), 0);
        let end = self.first_visits.len().min(cursor.visits.saturating_add(FRAME_VISITS_CAP));
        let cols = u32::from(self.init.cols.max(1));
        let visits =
            self.first_visits[cursor.visits.min(end)..end].iter().map(|(i, r)| [(i / cols) as u16, (i % cols) as u16, *r]).collect();
        cursor.visits = end;
        let robots = self
            .robots
            .iter()
            .enumerate()
            .map(|(rank, robot)| {
                let seen = cursor.robot_moves[rank];
                let new = robot.moves.saturating_sub(seen);
                let trail_reset = new > robot.trail.len() as u64;
                let take = (new as usize).min(robot.trail.len());
                let trail = robot.trail.iter().skip(robot.trail.len() - take).map(|c| [c.row, c.col]).collect();
                cursor.robot_moves[rank] = robot.moves;
                FrameRobot {
                    rank: rank as u16,
                    cell: [robot.cell.row, robot.cell.col],
                    at_m: self.init.map_frame.map(|frame| frame.cell_centre(robot.cell)),
                    target: robot.target.filter(|_| robot.down.is_none()).map(|c| [c.row, c.col]),
                    moves: robot.moves,
                    state: robot.down.map_or("alive", |(how, _)| how),
                    down_at: robot.down.map(|(_, at)| at),
                    trail_reset,
                    trail,
                }
            })
            .collect();
        let events = self.events.since(&mut cursor.events);
        let free = self.init.free_cells.max(1) as f64;
        Frame {
            iteration: self.iteration,
            visited: self.visited(),
            coverage_pct: self.coverage_pct(),
            moves: self.moves,
            redundant_moves: self.redundant_moves,
            redundancy_pct: 100.0 * self.redundant_moves as f64 / free,
            alive: self.alive(),
            token_holder: self.token_holder,
            token_to: self.token_to,
            ring: self.ring.clone(),
            epoch: self.epoch,
            robots,
            visits,
            events,
            ended: self.ended.clone(),
            records: self.records,
            paused: self.control.paused(),
            replay: self.control.position(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn moved(rank: u16, from: (u16, u16), to: (u16, u16), round: u64, redundant: bool) -> TraceRecord {
        TraceRecord {
            t_ms: round,
            rank: Some(Rank(rank)),
            event: TraceEvent::Host(HostEvent::Moved { from: Cell::new(from.0, from.1), to: Cell::new(to.0, to.1), round, redundant }),
        }
    }

    fn state() -> ViewState {
        let size = GridSize { height: 2, width: 3 };
        ViewState::new("fast".into(), size, &[false; 6], 6, &[Cell::new(0, 0), Cell::new(1, 0)], true)
    }

    #[test]
    fn an_event_log_keeps_the_last_events_and_gives_each_reader_what_it_has_not_seen() {
        let mut log = EventLog::default();
        let event = |t_ms| ViewEvent { t_ms, text: String::new() };
        let (mut early, mut late) = (0, 0);
        log.push(event(1));
        assert_eq!(log.since(&mut early).len(), 1);
        for t in 2..=(EVENT_CAP as u64 + 10) {
            log.push(event(t));
        }
        // A reader further behind than the cap gets the kept events, the newest last.
        let behind = log.since(&mut late);
        assert_eq!((behind.len(), behind[0].t_ms, behind[EVENT_CAP - 1].t_ms), (EVENT_CAP, 11, EVENT_CAP as u64 + 10));
        assert_eq!(log.since(&mut early).len(), EVENT_CAP);
        log.push(event(0));
        assert_eq!(log.since(&mut late).len(), 1);
        assert!(log.since(&mut late).is_empty());
    }

    #[test]
    fn visits_and_trails_arrive_once_per_cursor() {
        let mut s = state();
        let mut a = Cursor::default();
        let first = s.frame(&mut a);
        assert_eq!(first.visits.len(), 2, "the start cells are visited");
        assert_eq!(first.ring, vec![0, 1]);
        s.record(&moved(0, (0, 0), (0, 1), 1, false));
        s.record(&moved(0, (0, 1), (0, 0), 2, true));
        let second = s.frame(&mut a);
        assert_eq!(second.visits, vec![[0, 1, 0]]);
        assert_eq!(second.robots[0].trail, vec![[0, 1], [0, 0]]);
        assert_eq!(second.redundant_moves, 1);
        assert_eq!(second.iteration, 2);
        assert!((second.coverage_pct - 50.0).abs() < 1e-9);
        let third = s.frame(&mut a);
        assert!(third.visits.is_empty() && third.robots[0].trail.is_empty());
        // A reader that joins now gets everything at once.
        let late = s.frame(&mut Cursor::default());
        assert_eq!(late.visits.len(), 3);
    }

    #[test]
    fn a_reader_far_behind_gets_a_trail_reset() {
        let mut s = state();
        let mut a = Cursor::default();
        s.frame(&mut a);
        for i in 0..(TRAIL_CAP as u64 + 10) {
            let (from, to) = if i % 2 == 0 { ((0, 0), (0, 1)) } else { ((0, 1), (0, 0)) };
            s.record(&moved(0, from, to, i + 1, i > 0));
        }
        let f = s.frame(&mut a);
        assert!(f.robots[0].trail_reset);
        assert_eq!(f.robots[0].trail.len(), TRAIL_CAP);
        assert!(!f.robots[1].trail_reset);
    }

    #[test]
    fn kills_mark_the_robot_where_it_stopped_and_ring_changes_are_events() {
        let mut s = state();
        let mut a = Cursor::default();
        s.record(&TraceRecord {
            t_ms: 5,
            rank: Some(Rank(1)),
            event: TraceEvent::Host(HostEvent::Killed { round: 3, cell: Some(Cell::new(1, 2)) }),
        });
        s.record(&TraceRecord {
            t_ms: 9,
            rank: Some(Rank(0)),
            event: TraceEvent::Fast(FastEvent::RingFormed { epoch: 1, ring: vec![Rank(0)], removed: vec![Rank(1)], resume_from: Rank(0) }),
        });
        let f = s.frame(&mut a);
        assert_eq!(f.robots[1].state, "killed");
        assert_eq!(f.robots[1].cell, [1, 2]);
        assert_eq!(f.robots[1].target, None, "a dead robot heads nowhere");
        assert_eq!(f.alive, 1);
        assert_eq!(f.ring, vec![0]);
        assert_eq!(f.events.len(), 2);
        assert!(s.frame(&mut a).events.is_empty());
    }

    #[test]
    fn on_a_ros_map_every_robot_is_also_in_metres_in_the_map_frame() {
        let frame = crate::maps::MapFrame { resolution_m: 0.5, cell_m: 1.0, origin: [-1.0, 2.0, 0.0], image_height_px: 4 };
        let mut s = state().in_frame(Some(frame));
        s.record(&moved(0, (0, 0), (0, 1), 1, false));
        let f = s.frame(&mut Cursor::default());
        assert_eq!(f.robots[0].at_m, Some(frame.cell_centre(Cell::new(0, 1))));
        assert_eq!(f.robots[0].at_m, Some([0.5, 3.5]));
        assert!(state().frame(&mut Cursor::default()).robots[0].at_m.is_none(), "no frame, no metres");
        assert!(serde_json::to_string(s.init()).unwrap().contains("\"map_frame\""));
    }

    #[test]
    fn each_robot_shows_its_flagged_frontier_or_goal() {
        let mut s = state();
        let target = |rank: u16, event: TraceEvent| TraceRecord { t_ms: 1, rank: Some(Rank(rank)), event };
        s.record(&target(0, TraceEvent::Fast(FastEvent::TargetSelected { cell: Some(Cell::new(1, 2)), seq: 1 })));
        s.record(&target(1, TraceEvent::Coverage(CoverageEvent::GoalSet { cell: Some(Cell::new(0, 2)) })));
        let f = s.frame(&mut Cursor::default());
        assert_eq!((f.robots[0].target, f.robots[1].target), (Some([1, 2]), Some([0, 2])));
        s.record(&target(0, TraceEvent::Fast(FastEvent::TargetSelected { cell: None, seq: 2 })));
        assert_eq!(s.frame(&mut Cursor::default()).robots[0].target, None, "no target: it holds none");
    }

    #[test]
    fn out_of_range_records_are_ignored() {
        let mut s = state();
        s.record(&moved(7, (0, 0), (0, 1), 1, false));
        s.record(&moved(0, (0, 0), (9, 9), 1, false));
        assert_eq!(s.visited(), 2);
    }
}
