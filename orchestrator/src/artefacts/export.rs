//! `orchestrator export DIR --mcap FILE`: a finished coverage run as an MCAP file, so Foxglove
//! or any MCAP tool can scrub through it.
//!
//! Every message is JSON (`message_encoding` `json`, schemas `jsonschema`), on these topics:
//! - `/map`: one `foxglove.Grid` at time 0, the map as an occupancy grid (field `occupancy`,
//!   one `uint8` per cell: 100 blocked, 0 free, the values of ROS's `nav_msgs/OccupancyGrid`),
//!   in the frame `map`, a cell one unit wide, the grid's row 0 the map's bottom row so that y
//!   grows northwards;
//! - `/robots/N/pose`: `foxglove.PoseInFrame`, robot N at its start cell at time 0 and at every
//!   cell it enters, at the centre of the cell (x the column + 0.5, y the rows counted from the
//!   bottom + 0.5);
//! - `/token`: FAST's token events (`token_accepted`, `token_released`, `token_dropped`,
//!   `ring_formed`, `ring_adopted`), each the trace record as `trace.jsonl` has it (schema
//!   `mrc.TraceRecord`);
//! - `/kills`: `foxglove.Log` at level WARNING, one per kill and per exclusion.
//!
//! Log and publish times are the trace's `t_ms` in nanoseconds; messages are written in time
//! order (records of one instant in trace order), since a live trace is written in the order
//! events arrived, each at its node's own stamp. The schemas are the field lists of Foxglove's
//! well-known schemas of these names, written out here as JSON Schema. The export reads the
//! same files as `orchestrator verify` and needs a full trace.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use base64::Engine;
use coord::coverage::fast::FastEvent;
use coord::grid::Cell;
use coord::trace::{HostEvent, TraceEvent, TraceRecord};
use serde_json::{json, Value};

use super::verify::{load_run, load_terrain};

/// The map's topic.
pub const MAP_TOPIC: &str = "/map";
/// The token events' topic.
pub const TOKEN_TOPIC: &str = "/token";
/// The kills' topic.
pub const KILLS_TOPIC: &str = "/kills";

/// Robot `rank`'s pose topic.
pub fn pose_topic(rank: u16) -> String {
    format!("/robots/{rank}/pose")
}

const TIME: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const VECTOR3: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
const QUATERNION: &str =
    r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;

fn pose_schema() -> String {
    format!(r#"{{"type":"object","properties":{{"position":{VECTOR3},"orientation":{QUATERNION}}}}}"#)
}

fn grid_schema() -> String {
    format!(
        r#"{{"title":"foxglove.Grid","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{},"column_count":{{"type":"integer","minimum":0}},"cell_size":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}}}}}},"row_stride":{{"type":"integer","minimum":0}},"cell_stride":{{"type":"integer","minimum":0}},"fields":{{"type":"array","items":{{"type":"object","properties":{{"name":{{"type":"string"}},"offset":{{"type":"integer","minimum":0}},"type":{{"type":"integer","description":"NumericType: 1 UINT8"}}}}}}}},"data":{{"type":"string","contentEncoding":"base64"}}}}}}"#,
        pose_schema()
    )
}

fn pose_in_frame_schema() -> String {
    format!(
        r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{}}}}}"#,
        pose_schema()
    )
}

fn log_schema() -> String {
    format!(
        r#"{{"title":"foxglove.Log","type":"object","properties":{{"timestamp":{TIME},"level":{{"type":"integer","description":"LogLevel: 3 WARNING"}},"message":{{"type":"string"}},"name":{{"type":"string"}},"file":{{"type":"string"}},"line":{{"type":"integer","minimum":0}}}}}}"#
    )
}

const TRACE_RECORD_SCHEMA: &str = r#"{"title":"mrc.TraceRecord","description":"one line of trace.jsonl","type":"object","properties":{"t_ms":{"type":"integer"},"rank":{"type":["integer","null"]},"event":{"type":"object"}}}"#;

fn timestamp(t_ms: u64) -> Value {
    json!({ "sec": t_ms / 1000, "nsec": (t_ms % 1000) * 1_000_000 })
}

/// One message to write: (log time ns, topic, JSON).
type Outgoing = (u64, String, Value);

/// What the export wrote: messages per topic.
pub type Counts = BTreeMap<String, u64>;

/// The messages of a run on a map of `rows` x `cols` cells, `blocked` row-major, robots on
/// `starts`, from its `trace`, in time order.
fn messages(rows: u16, cols: u16, blocked: &[bool], starts: &[Cell], trace: &[TraceRecord]) -> anyhow::Result<Vec<Outgoing>> {
    let identity = json!({ "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 });
    let centre = |cell: Cell| {
        json!({
            "position": { "x": f64::from(cell.col) + 0.5, "y": f64::from(rows) - f64::from(cell.row) - 0.5, "z": 0.0 },
            "orientation": identity,
        })
    };
    // Row 0 of the grid is the map's bottom row.
    let mut data = Vec::with_capacity(blocked.len());
    for row in (0..usize::from(rows)).rev() {
        for col in 0..usize::from(cols) {
            data.push(if blocked.get(row * usize::from(cols) + col).copied().unwrap_or(true) { 100u8 } else { 0 });
        }
    }
    let grid = json!({
        "timestamp": timestamp(0),
        "frame_id": "map",
        "pose": { "position": { "x": 0.0, "y": 0.0, "z": 0.0 }, "orientation": identity },
        "column_count": cols,
        "cell_size": { "x": 1.0, "y": 1.0 },
        "row_stride": cols,
        "cell_stride": 1,
        "fields": [{ "name": "occupancy", "offset": 0, "type": 1 }],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    });
    let mut out: Vec<Outgoing> = vec![(0, MAP_TOPIC.to_owned(), grid)];
    for (rank, cell) in starts.iter().enumerate() {
        out.push((0, pose_topic(rank as u16), json!({ "timestamp": timestamp(0), "frame_id": "map", "pose": centre(*cell) })));
    }
    for record in trace {
        let ns = record.t_ms.saturating_mul(1_000_000);
        match (&record.event, record.rank) {
            (TraceEvent::Host(HostEvent::Moved { to, .. }), Some(rank)) => {
                out.push((ns, pose_topic(rank.0), json!({ "timestamp": timestamp(record.t_ms), "frame_id": "map", "pose": centre(*to) })));
            }
            (TraceEvent::Host(event @ (HostEvent::Killed { round, .. } | HostEvent::Excluded { round, .. })), Some(rank)) => {
                let how = if matches!(event, HostEvent::Killed { .. }) { "killed" } else { "excluded" };
                let message = format!("robot {rank} {how} at iteration {round}");
                out.push((
                    ns,
                    KILLS_TOPIC.to_owned(),
                    json!({ "timestamp": timestamp(record.t_ms), "level": 3, "message": message, "name": "orchestrator", "file": "", "line": 0 }),
                ));
            }
            (
                TraceEvent::Fast(
                    FastEvent::TokenAccepted { .. }
                    | FastEvent::TokenReleased { .. }
                    | FastEvent::TokenDropped { .. }
                    | FastEvent::RingFormed { .. }
                    | FastEvent::RingAdopted { .. },
                ),
                _,
            ) => {
                out.push((ns, TOKEN_TOPIC.to_owned(), serde_json::to_value(record).context("serialising a trace record")?));
            }
            _ => {}
        }
    }
    // Stable: records of one instant keep their trace order.
    out.sort_by_key(|(ns, _, _)| *ns);
    Ok(out)
}

/// Writes the run in `dir` to `file`; returns the messages written per topic.
pub fn export(dir: &Path, file: &Path) -> anyhow::Result<Counts> {
    let (resolved, trace) = load_run(dir)?;
    let terrain = load_terrain(dir, &resolved)?;
    let size = terrain.size();
    let blocked: Vec<bool> = (0..size.cell_count()).map(|i| !terrain.is_free(size.cell_at(i))).collect();
    let messages = messages(size.height, size.width, &blocked, &resolved.start_cells(), &trace)?;

    let handle = std::fs::File::create(file).with_context(|| format!("creating {}", file.display()))?;
    let options = mcap::WriteOptions::new().profile("").library(format!("orchestrator {}", crate::version()));
    let mut writer = options.create(BufWriter::new(handle)).with_context(|| format!("writing {}", file.display()))?;
    let no_metadata = BTreeMap::new();
    let mut schema = |name: &str, text: &str| writer.add_schema(name, "jsonschema", text.as_bytes());
    let grid = schema("foxglove.Grid", &grid_schema())?;
    let pose = schema("foxglove.PoseInFrame", &pose_in_frame_schema())?;
    let log = schema("foxglove.Log", &log_schema())?;
    let record = schema("mrc.TraceRecord", TRACE_RECORD_SCHEMA)?;
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    channels.insert(MAP_TOPIC.into(), writer.add_channel(grid, MAP_TOPIC, "json", &no_metadata)?);
    for rank in 0..resolved.robots {
        let topic = pose_topic(rank);
        let id = writer.add_channel(pose, &topic, "json", &no_metadata)?;
        channels.insert(topic, id);
    }
    channels.insert(TOKEN_TOPIC.into(), writer.add_channel(record, TOKEN_TOPIC, "json", &no_metadata)?);
    channels.insert(KILLS_TOPIC.into(), writer.add_channel(log, KILLS_TOPIC, "json", &no_metadata)?);
    let mut counts: Counts = channels.keys().map(|topic| (topic.clone(), 0)).collect();
    for (ns, topic, value) in messages {
        // Every topic a message goes to has a channel: poses only of ranks in the team.
        let Some(channel_id) = channels.get(&topic).copied() else { continue };
        let count = counts.entry(topic).or_default();
        let header = mcap::records::MessageHeader { channel_id, sequence: *count as u32, log_time: ns, publish_time: ns };
        let bytes = serde_json::to_vec(&value).context("serialising a message")?;
        writer.write_to_known_channel(&header, &bytes).with_context(|| format!("writing {}", file.display()))?;
        *count += 1;
    }
    writer.finish().with_context(|| format!("finishing {}", file.display()))?;
    Ok(counts)
}

/// `orchestrator export DIR --mcap FILE`.
pub fn execute(dir: &Path, file: &Path) -> anyhow::Result<ExitCode> {
    let counts = export(dir, file)?;
    let total: u64 = counts.values().sum();
    let poses: u64 = counts.iter().filter(|(topic, _)| topic.starts_with("/robots/")).map(|(_, n)| n).sum();
    println!(
        "wrote {}: {total} messages (1 map, {poses} poses, {} token events, {} kills)",
        file.display(),
        counts.get(TOKEN_TOPIC).copied().unwrap_or(0),
        counts.get(KILLS_TOPIC).copied().unwrap_or(0)
    );
    Ok(ExitCode::SUCCESS)
}
