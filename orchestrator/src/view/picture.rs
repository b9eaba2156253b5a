//! What one view server shows: the picture of a coverage run ([`ViewState`]), of a formation
//! run ([`FormationPicture`]) or of a partition run ([`PartitionPicture`]). The server, its guards, the control path and the event stream are
//! the same for both; only the page and the payload of its `init` and `frame` events differ.

use coord::trace::TraceRecord;

use super::formation::FormationPicture;
use super::partition::PartitionPicture;
use super::state::{Cursor, ReplayControl, ReplayPosition, ViewState, FRAME_VISITS_CAP};
use crate::formation::metrics::FormationTraceLine;

/// The picture a view serves.
#[derive(Debug, Clone)]
pub enum Picture {
    /// A coverage run, live or replayed.
    Coverage(ViewState),
    /// A formation run, live or replayed.
    Formation(FormationPicture),
    /// A live partition run: its fleet part (steps 1-4), then the central steps and the parts.
    Partition(PartitionPicture),
}

impl Picture {
    /// The mission's name, which picks the page.
    pub fn mission(&self) -> &'static str {
        match self {
            Picture::Coverage(_) => "coverage",
            Picture::Formation(_) => "formation",
            Picture::Partition(_) => "partition",
        }
    }

    /// The algorithm's name.
    pub fn algorithm(&self) -> String {
        match self {
            Picture::Coverage(state) => state.init().algorithm.clone(),
            Picture::Formation(picture) => picture.init().algorithm.to_owned(),
            Picture::Partition(picture) => picture.init().algorithm.clone(),
        }
    }

    /// The `init` event's JSON.
    pub fn init_json(&self) -> String {
        match self {
            Picture::Coverage(state) => serde_json::to_string(state.init()),
            Picture::Formation(picture) => serde_json::to_string(picture.init()),
            Picture::Partition(picture) => serde_json::to_string(picture.init()),
        }
        .unwrap_or_default()
    }

    /// The next `frame` event's JSON for `cursor`, and whether the reader has caught up with
    /// the picture (so that an ended run's stream may close after it).
    pub fn frame_json(&self, cursor: &mut Cursor) -> (String, bool) {
        match self {
            Picture::Coverage(state) => {
                let frame = state.frame(cursor);
                (serde_json::to_string(&frame).unwrap_or_default(), frame.visits.len() < FRAME_VISITS_CAP)
            }
            Picture::Formation(picture) => (serde_json::to_string(&picture.frame(cursor)).unwrap_or_default(), true),
            Picture::Partition(picture) => (serde_json::to_string(&picture.frame(cursor)).unwrap_or_default(), true),
        }
    }

    /// The replay's pause, position and rebuild counter, whatever the mission.
    fn control(&self) -> &ReplayControl {
        match self {
            Picture::Coverage(state) => &state.control,
            Picture::Formation(picture) => &picture.control,
            Picture::Partition(picture) => &picture.control,
        }
    }

    fn control_mut(&mut self) -> &mut ReplayControl {
        match self {
            Picture::Coverage(state) => &mut state.control,
            Picture::Formation(picture) => &mut picture.control,
            Picture::Partition(picture) => &mut picture.control,
        }
    }

    /// The rebuild counter (a replay's seek).
    pub fn generation(&self) -> u64 {
        self.control().generation()
    }

    /// Whether the run has ended.
    pub fn ended(&self) -> bool {
        match self {
            Picture::Coverage(state) => state.ended(),
            Picture::Formation(picture) => picture.ended(),
            Picture::Partition(picture) => picture.ended(),
        }
    }

    /// The run ended for `reason`.
    pub fn end(&mut self, reason: &str) {
        match self {
            Picture::Coverage(state) => state.end(reason),
            Picture::Formation(picture) => picture.end(reason),
            Picture::Partition(picture) => picture.end(reason),
        }
    }

    /// The operator paused or resumed the run or the replay (live formation and partition runs
    /// take no pause, and never get here paused).
    pub fn set_paused(&mut self, paused: bool) {
        self.control_mut().set_paused(paused);
    }

    /// Folds a coverage trace record in (a formation picture takes none).
    pub fn record(&mut self, record: &TraceRecord) {
        if let Picture::Coverage(state) = self {
            state.record(record);
        }
    }

    /// Folds a formation trace line in (a coverage picture takes none).
    pub fn record_formation(&mut self, line: &FormationTraceLine) {
        if let Picture::Formation(picture) = self {
            picture.record(line);
        }
    }

    /// Coverage: the highest iteration begun (0 for formation).
    pub fn iteration(&self) -> u64 {
        match self {
            Picture::Coverage(state) => state.iteration(),
            Picture::Formation(_) | Picture::Partition(_) => 0,
        }
    }

    /// Robots not marked down.
    pub fn alive(&self) -> usize {
        match self {
            Picture::Coverage(state) => state.alive(),
            Picture::Formation(picture) => picture.progress().2,
            Picture::Partition(picture) => picture.alive(),
        }
    }

    /// Coverage: visited cells, starts included (0 for formation).
    pub fn visited(&self) -> u64 {
        match self {
            Picture::Coverage(state) => state.visited(),
            Picture::Formation(_) | Picture::Partition(_) => 0,
        }
    }

    /// Coverage: reachable free cells (0 for formation).
    pub fn free_cells(&self) -> u64 {
        match self {
            Picture::Coverage(state) => state.init().free_cells,
            Picture::Formation(_) | Picture::Partition(_) => 0,
        }
    }

    /// Coverage: `100 * visited / free_cells` (0 for formation).
    pub fn coverage_pct(&self) -> f64 {
        match self {
            Picture::Coverage(state) => state.coverage_pct(),
            Picture::Formation(_) | Picture::Partition(_) => 0.0,
        }
    }

    /// A replay's position.
    pub fn set_position(&mut self, position: ReplayPosition) {
        self.control_mut().set_position(position);
    }

    /// A replay's seek position: coverage the iteration, formation the activations begun,
    /// partition the lines shown (trace lines, central steps, the parts).
    pub fn replay_steps(&self) -> u64 {
        match self {
            Picture::Coverage(state) => state.iteration(),
            Picture::Formation(picture) => picture.activations(),
            Picture::Partition(picture) => picture.steps(),
        }
    }

    /// A replay's seek: the picture becomes `next` (of the same mission), every reader starts
    /// over.
    pub fn replace_with(&mut self, next: Picture) {
        match (self, next) {
            (Picture::Coverage(state), Picture::Coverage(next)) => state.replace_with(next),
            (Picture::Formation(picture), Picture::Formation(next)) => picture.replace_with(next),
            (Picture::Partition(picture), Picture::Partition(next)) => picture.replace_with(next),
            // A replay seeks within its own run, whose mission does not change.
            (this, next) => *this = next,
        }
    }

    /// The formation picture, if this is one.
    pub fn formation(&self) -> Option<&FormationPicture> {
        match self {
            Picture::Formation(picture) => Some(picture),
            Picture::Coverage(_) | Picture::Partition(_) => None,
        }
    }

    /// The partition picture, if this is one.
    pub fn partition(&self) -> Option<&PartitionPicture> {
        match self {
            Picture::Partition(picture) => Some(picture),
            Picture::Coverage(_) | Picture::Formation(_) => None,
        }
    }

    /// The partition picture to fold into, if this is one.
    pub fn partition_mut(&mut self) -> Option<&mut PartitionPicture> {
        match self {
            Picture::Partition(picture) => Some(picture),
            Picture::Coverage(_) | Picture::Formation(_) => None,
        }
    }
}
