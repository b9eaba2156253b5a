//! SCAFFOLD: to be replaced by the real implementation (see the issue). Not functional.

use serde::{Deserialize, Serialize};

use crate::coverage::node::{CoverageMessage, CoverageNode, NodeOutput, Peer, RobotSetup};
use crate::coverage::{BodyCommand, SenseReading};
use crate::time::Millis;

/// Messages of this algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Placeholder.
    Nothing,
}

/// Parameters.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {}

/// A robot.
#[derive(Debug)]
pub struct Robot {
    outputs: std::collections::VecDeque<NodeOutput>,
}

impl Robot {
    /// A robot at start-up.
    pub fn new(_setup: &RobotSetup) -> Self {
        Self { outputs: Default::default() }
    }
}

impl CoverageNode for Robot {
    fn handle_start(&mut self, _now: Millis) {
        self.outputs.push_back(NodeOutput::Body(BodyCommand::Sense));
    }
    fn handle_body_report(&mut self, _now: Millis, _reading: SenseReading) {}
    fn handle_message(&mut self, _now: Millis, _from: Peer, _message: CoverageMessage) {}
    fn handle_timeout(&mut self, _now: Millis) {}
    fn poll_output(&mut self) -> Option<NodeOutput> {
        self.outputs.pop_front()
    }
    fn poll_timeout(&self) -> Option<Millis> {
        None
    }
    fn is_finished(&self) -> bool {
        false
    }
}
