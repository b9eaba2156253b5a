//! The view's picture of a live partition run (thesis 6.6): the floor, where each robot came to
//! rest after the dispersion (step 1), the size of the territory each discovered (step 3), the
//! auctions (step 4) and each robot's final territory once it reports it, folded from the same
//! robot events the run writes to `trace.jsonl`; then, as the orchestrator runs steps 5-11
//! centrally on the merged territories, each step as it completes ([`PartitionPicture::stage_done`],
//! with its time, the `stage_ms` of metrics.json) and at the end the final parts, each with the
//! robot it is assigned to and its area ([`PartitionPicture::parts_done`], the `parts` of
//! metrics.json and `parts.png`), so the page ends on the run's result and not on the fleet's
//! half of it.
//!
//! The same picture serves `orchestrator replay` of a finished live partition run
//! ([`crate::view::replay`]): its trace's robot events at their stamps, then its steps 5-11 and
//! parts as metrics.json and `parts.png` recorded them.

use coord::partition::robot::PartitionEvent;
use serde::Serialize;

use super::state::{Cursor, EventLog, ReplayControl, ReplayInfo, ReplayPosition, ViewEvent};

/// What the page needs once.
#[derive(Debug, Clone, Serialize)]
pub struct PartitionInit {
    /// Always `partition`: the page's choice of drawing.
    pub mission: &'static str,
    /// The method's name.
    pub algorithm: String,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Row-major, one character per cell: `#` blocked, `.` free.
    pub blocked: String,
    /// Team size.
    pub robots: u16,
    /// Metres per cell side.
    pub cell_m: f64,
    /// Set when the page shows a replay: `last_iteration` is the replay's steps (trace lines,
    /// then central steps, then the parts), the seek range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayInfo>,
}

/// One robot as its events tell it.
#[derive(Debug, Clone, Default)]
struct RobotView {
    placed: Option<u32>,
    discovered: Option<usize>,
    auctions: u64,
    territory: Option<Vec<(u32, u32)>>,
    killed: bool,
}

/// A robot in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct PartitionFrameRobot {
    /// Its rank.
    pub rank: u16,
    /// `dispersing`, `placed`, `discovered`, `finished` or `killed`.
    pub state: &'static str,
    /// Where it came to rest after the dispersion, `[row, col]`.
    pub placed: Option<[usize; 2]>,
    /// Cells of the territory it discovered in step 3.
    pub discovered_cells: Option<usize>,
    /// Auctions it held.
    pub auctions: u64,
    /// Cells of its final territory.
    pub territory_cells: Option<usize>,
    /// The final territory as runs `[first cell, length]` of row-major cell indices, sent once
    /// per reader.
    pub territory: Option<Vec<(u32, u32)>>,
}

/// A final part, as the page draws and lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FinalPart {
    /// The part's id (1..), as in metrics.json's `parts`.
    pub id: u32,
    /// The robot it is assigned to.
    pub robot: usize,
    /// Its area, square metres.
    pub area_m2: f64,
}

/// The final parts (steps 5-11), sent to a reader once.
#[derive(Debug, Clone, Serialize)]
pub struct FinalParts {
    /// Every part.
    pub parts: Vec<FinalPart>,
    /// The cells of each part as runs `[first cell, length, part id]` of row-major cell
    /// indices.
    pub runs: Vec<(u32, u32, u32)>,
}

/// A central step of the pipeline that has completed.
#[derive(Debug, Clone, Serialize)]
pub struct StageDone {
    /// Its name, as in metrics.json's `stage_ms`.
    pub stage: String,
    /// How long it took, milliseconds.
    pub ms: f64,
}

/// What a reader gets per tick.
#[derive(Debug, Clone, Serialize)]
pub struct PartitionFrame {
    /// Robots that have reported their final territory.
    pub finished: usize,
    /// Every robot.
    pub robots: Vec<PartitionFrameRobot>,
    /// New events.
    pub events: Vec<ViewEvent>,
    /// Why the fleet part ended, once it has.
    pub ended: Option<String>,
    /// Trace lines folded in.
    pub records: u64,
    /// Whether a replay is paused (a live partition run never is).
    pub paused: bool,
    /// A replay's position.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayPosition>,
    /// The central steps completed so far (steps 5-11; every frame has all of them).
    pub stages: Vec<StageDone>,
    /// The final parts, once computed; sent to each reader once.
    pub final_parts: Option<FinalParts>,
}

/// The run's picture.
#[derive(Debug, Clone)]
pub struct PartitionPicture {
    init: PartitionInit,
    robots: Vec<RobotView>,
    events: EventLog,
    ended: Option<String>,
    records: u64,
    /// The latest stamp folded in, ms since the robots started.
    last_t_ms: u64,
    stages: Vec<StageDone>,
    final_parts: Option<FinalParts>,
    /// The replay's pause, position and rebuild counter.
    pub(crate) control: ReplayControl,
}

impl PartitionPicture {
    /// The picture before the start: a `height` x `width` floor whose free cells `free` says.
    pub fn new(algorithm: String, height: usize, width: usize, free: impl Fn(usize) -> bool, robots: u16, cell_m: f64) -> PartitionPicture {
        let blocked = (0..height * width).map(|i| if free(i) { '.' } else { '#' }).collect();
        PartitionPicture {
            init: PartitionInit { mission: "partition", algorithm, rows: height, cols: width, blocked, robots, cell_m, replay: None },
            robots: vec![RobotView::default(); usize::from(robots)],
            events: EventLog::default(),
            ended: None,
            records: 0,
            last_t_ms: 0,
            stages: Vec::new(),
            final_parts: None,
            control: ReplayControl::default(),
        }
    }

    /// Makes this the picture of a replay described by `info`.
    pub fn set_replay(&mut self, info: ReplayInfo) {
        self.init.replay = Some(info);
        self.control.start();
    }

    /// Replaces the picture with `next` (a replay's seek), keeping the pause and bumping the
    /// generation so that every reader starts over.
    pub fn replace_with(&mut self, mut next: PartitionPicture) {
        self.control.hand_on_to(&mut next.control);
        *self = next;
    }

    /// What has been folded in, a replay's seek position: trace lines, central steps, and 1
    /// for the parts.
    pub fn steps(&self) -> u64 {
        self.records + self.stages.len() as u64 + u64::from(self.final_parts.is_some())
    }

    /// The page's `init`.
    pub fn init(&self) -> &PartitionInit {
        &self.init
    }

    fn note(&mut self, t_ms: u64, text: String) {
        self.events.push(ViewEvent { t_ms, text });
    }

    /// Folds robot `rank`'s event at `t_ms` in (the trace line's stamp). Events of unknown
    /// robots are ignored.
    pub fn record(&mut self, t_ms: u64, rank: u16, event: &PartitionEvent) {
        self.records += 1;
        self.last_t_ms = self.last_t_ms.max(t_ms);
        let Some(robot) = self.robots.get_mut(usize::from(rank)) else { return };
        match event {
            PartitionEvent::Placed { cell, .. } => robot.placed = Some(*cell),
            PartitionEvent::Discovered { territory_cells, portions } => {
                robot.discovered = Some(*territory_cells);
                let text = format!("robot {rank} discovered a territory of {territory_cells} cells and {portions} portions to auction");
                self.note(t_ms, text);
            }
            PartitionEvent::AuctionHeld { winner, portion_cells, .. } => {
                robot.auctions += 1;
                let to = winner.map_or("nobody bid".to_owned(), |w| format!("robot {w} won it"));
                self.note(t_ms, format!("robot {rank} auctioned {portion_cells} cells: {to}"));
            }
            PartitionEvent::Swept { dead, pieces } => {
                let dead: Vec<String> = dead.iter().map(u16::to_string).collect();
                self.note(t_ms, format!("robot {rank} swept the land of robots {} into {pieces} portions", dead.join(", ")));
            }
            PartitionEvent::Finished { territory, .. } => {
                robot.territory = Some(territory.0.clone());
                let cells = territory.len();
                self.note(t_ms, format!("robot {rank} finished with {cells} cells"));
            }
            PartitionEvent::FirstCall { .. } => {}
        }
    }

    /// A central step of the pipeline took `ms` milliseconds; its event is stamped after the
    /// fleet's last event and the steps before it.
    pub fn stage_done(&mut self, stage: &str, ms: f64) {
        self.last_t_ms += ms.max(0.0).round() as u64;
        self.stages.push(StageDone { stage: stage.to_owned(), ms });
        self.note(self.last_t_ms, format!("step {stage} done in {ms:.1} ms"));
    }

    /// The pipeline's final parts: `labels` gives each cell's part (1..=parts, 0 for none), and
    /// `parts` each part's robot and area, in id order.
    pub fn parts_done(&mut self, labels: &[u32], parts: Vec<FinalPart>) {
        let mut runs: Vec<(u32, u32, u32)> = Vec::new();
        for (cell, &part) in labels.iter().enumerate() {
            match runs.last_mut() {
                Some((first, len, id)) if *id == part && (*first + *len) as usize == cell => *len += 1,
                _ if part == 0 => {}
                _ => runs.push((cell as u32, 1, part)),
            }
        }
        let count = parts.len();
        self.note(self.last_t_ms, format!("the final {count} parts are assigned"));
        self.final_parts = Some(FinalParts { parts, runs });
    }

    /// A robot the orchestrator killed at its kill's moment.
    pub fn killed(&mut self, t_ms: u64, rank: u16) {
        if let Some(robot) = self.robots.get_mut(usize::from(rank)) {
            robot.killed = true;
            self.note(t_ms, format!("robot {rank} killed"));
        }
    }

    /// What is new for `cursor`, and the whole status. Each territory goes to a reader once
    /// (`cursor.robot_moves[r]` is 1 once it has been sent), and so do the final parts
    /// (`cursor.visits` is 1 once they have been sent).
    pub fn frame(&self, cursor: &mut Cursor) -> PartitionFrame {
        let final_parts = match (&self.final_parts, cursor.visits) {
            (Some(parts), 0) => {
                cursor.visits = 1;
                Some(parts.clone())
            }
            _ => None,
        };
        cursor.robot_moves.resize(self.robots.len(), 0);
        let cols = self.init.cols.max(1);
        let robots = self
            .robots
            .iter()
            .zip(cursor.robot_moves.iter_mut())
            .enumerate()
            .map(|(rank, (robot, sent))| {
                let territory = match (&robot.territory, *sent) {
                    (Some(runs), 0) => {
                        *sent = 1;
                        Some(runs.clone())
                    }
                    _ => None,
                };
                let state = match robot {
                    RobotView { killed: true, .. } => "killed",
                    RobotView { territory: Some(_), .. } => "finished",
                    RobotView { discovered: Some(_), .. } => "discovered",
                    RobotView { placed: Some(_), .. } => "placed",
                    _ => "dispersing",
                };
                PartitionFrameRobot {
                    rank: rank as u16,
                    state,
                    placed: robot.placed.map(|c| [c as usize / cols, c as usize % cols]),
                    discovered_cells: robot.discovered,
                    auctions: robot.auctions,
                    territory_cells: robot.territory.as_ref().map(|runs| runs.iter().map(|&(_, len)| len as usize).sum()),
                    territory,
                }
            })
            .collect();
        let events = self.events.since(&mut cursor.events);
        PartitionFrame {
            finished: self.finished(),
            robots,
            events,
            ended: self.ended.clone(),
            records: self.records,
            paused: self.control.paused(),
            replay: self.control.position(),
            stages: self.stages.clone(),
            final_parts,
        }
    }

    /// Marks the fleet part ended.
    pub fn end(&mut self, reason: &str) {
        self.ended = Some(reason.to_owned());
    }

    /// Whether it has ended.
    pub fn ended(&self) -> bool {
        self.ended.is_some()
    }

    /// Robots that have reported their final territory.
    pub fn finished(&self) -> usize {
        self.robots.iter().filter(|r| r.territory.is_some()).count()
    }

    /// Robots not killed.
    pub fn alive(&self) -> usize {
        self.robots.iter().filter(|r| !r.killed).count()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use coord::partition::robot::CellRuns;

    use super::*;

    #[test]
    fn territories_go_to_each_reader_once_and_states_follow_the_events() {
        let mut picture = PartitionPicture::new("mbcp".into(), 2, 3, |i| i != 4, 2, 0.5);
        assert_eq!(picture.init().blocked, "....#.");
        let mut reader = Cursor::default();
        picture.record(1, 0, &PartitionEvent::Placed { cell: 5, steps: 3 });
        picture.record(2, 0, &PartitionEvent::Discovered { territory_cells: 3, portions: 1 });
        picture.record(3, 0, &PartitionEvent::Finished { territory: CellRuns(vec![(0, 3), (5, 1)]), walked_cells: 9, kept_unsold: 0 });
        picture.killed(4, 1);
        let frame = picture.frame(&mut reader);
        assert_eq!(frame.robots[0].placed, Some([1, 2]));
        assert_eq!((frame.robots[0].state, frame.robots[0].territory_cells), ("finished", Some(4)));
        assert_eq!(frame.robots[0].territory.as_deref(), Some(&[(0, 3), (5, 1)][..]));
        assert_eq!(frame.robots[1].state, "killed");
        assert_eq!((frame.finished, frame.records, frame.events.len()), (1, 3, 3));
        let again = picture.frame(&mut reader);
        assert!(again.robots[0].territory.is_none() && again.events.is_empty());
        assert_eq!(picture.frame(&mut Cursor::default()).robots[0].territory_cells, Some(4));
    }

    #[test]
    fn the_central_steps_and_the_final_parts_follow_the_fleet_part() {
        let mut picture = PartitionPicture::new("mbcp".into(), 2, 3, |i| i != 4, 2, 0.5);
        picture.record(40, 0, &PartitionEvent::Placed { cell: 5, steps: 3 });
        let mut reader = Cursor::default();
        assert!(picture.frame(&mut reader).final_parts.is_none());
        picture.stage_done("clearance", 2.4);
        picture.stage_done("regions", 7.6);
        let parts = vec![FinalPart { id: 1, robot: 1, area_m2: 0.75 }, FinalPart { id: 2, robot: 0, area_m2: 0.5 }];
        picture.parts_done(&[1, 1, 2, 1, 0, 2], parts);
        let frame = picture.frame(&mut reader);
        assert_eq!(frame.stages.iter().map(|s| s.stage.as_str()).collect::<Vec<_>>(), ["clearance", "regions"]);
        assert_eq!(frame.events.iter().map(|e| e.t_ms).collect::<Vec<_>>(), [42, 50, 50], "after the fleet's last event");
        let sent = frame.final_parts.unwrap();
        assert_eq!(sent.runs, vec![(0, 2, 1), (2, 1, 2), (3, 1, 1), (5, 1, 2)]);
        assert_eq!(sent.parts.len(), 2);
        assert!(picture.frame(&mut reader).final_parts.is_none(), "the parts go to a reader once");
        assert!(picture.frame(&mut Cursor::default()).final_parts.is_some());
    }
}
