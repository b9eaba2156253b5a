//! `orchestrator export DIR --mcap FILE`: a finished coverage run as an MCAP file, so Foxglove
//! or any MCAP tool can scrub through it.
//!
//! Every message is JSON (`message_encoding` `json`, schemas `jsonschema`), on these topics:
//! - `/map`: one `foxglove.Grid` at time 0, the map as an occupancy grid (field `occupancy`,
//!   one `uint8` per cell: 100 blocked, 0 free, the values of ROS's `nav_msgs/OccupancyGrid`),
//!   in the frame `map`, the grid's row 0 the map's bottom row so that y grows northwards. On a
//!   Moving AI map a cell is one unit wide and the grid's corner is at the frame's origin; on a
//!   ROS map (metrics.json's `map_frame`) a cell is `cell_m` metres wide and the grid lies where
//!   the map's YAML puts it (its `origin` and yaw), so the poses are in metres in the map frame;
//! - `/robots/N/pose`: `foxglove.PoseInFrame`, robot N at its start cell at time 0 and at every
//!   cell it enters, at the centre of the cell: on a Moving AI map x the column + 0.5 and y the
//!   rows counted from the bottom + 0.5, on a ROS map the cell's centre in metres in the map
//!   frame (the trace's `at_m`, by the same rule, [`crate::maps::MapFrame::cell_centre`]);
//! - `/token`: FAST's token events (`token_accepted`, `token_released`, `token_dropped`,
//!   `ring_formed`, `ring_adopted`), each the trace record as `trace.jsonl` has it (schema
//!   `mrc.TraceRecord`);
//! - `/kills`: `foxglove.Log` at level WARNING, one per kill and per exclusion;
//! - `/pauses`: `foxglove.Log` at level INFO, one per operator pause and one per resume of a
//!   live run (none for a simulated run, which has no pause).
//!
//! Log and publish times are the mission's clock in nanoseconds: the trace's `t_ms` less the
//! operator's pauses before it ([`super::timeline::MissionClock`], the clock of timeline.csv's
//! `mission_ms`), so scrubbing skips the stretches in which the fleet stood still and a pause is
//! one instant, marked on `/pauses` with its length; a simulated run's are its `t_ms`. Messages
//! are written in time order (records of one instant in trace order), since a live trace is
//! written in the order events arrived, each at its node's own stamp. The schemas are the field lists of Foxglove's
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

use super::timeline::MissionClock;
use super::verify::{load_run, load_terrain};
use crate::maps::MapFrame;

/// The frame a ROS map's run was recorded in: metrics.json's `map_frame` as the run wrote it,
/// else (a metrics file without one, or none) the frame of the map the config names, read
/// again; `None` for a Moving AI map.
pub fn recorded_frame(dir: &Path, map: &str, cell_size: Option<f64>) -> Option<MapFrame> {
    let recorded = std::fs::read_to_string(dir.join("metrics.json"))
        .ok()
        .and_then(|text| serde_json::from_str::<Value>(&text).ok())
        .and_then(|metrics| metrics.get("map_frame").cloned())
        .and_then(|frame| serde_json::from_value::<MapFrame>(frame).ok());
    recorded.or_else(|| crate::maps::load_framed(map, cell_size).ok().and_then(|(_, frame)| frame))
}

/// The map's topic.
pub const MAP_TOPIC: &str = "/map";
/// The token events' topic.
pub const TOKEN_TOPIC: &str = "/token";
/// The kills' topic.
pub const KILLS_TOPIC: &str = "/kills";
/// The operator's pauses' topic.
pub const PAUSES_TOPIC: &str = "/pauses";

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

/// A rotation by `yaw` about z, as a quaternion.
fn yaw_quaternion(yaw: f64) -> Value {
    let (sin, cos) = (yaw / 2.0).sin_cos();
    json!({ "x": 0.0, "y": 0.0, "z": sin, "w": cos })
}

/// The messages of a run on a map of `rows` x `cols` cells, `blocked` row-major, robots on
/// `starts`, from its `trace`, in time order; with `frame` (a ROS map's), in metres in it.
fn messages(
    rows: u16,
    cols: u16,
    blocked: &[bool],
    starts: &[Cell],
    trace: &[TraceRecord],
    frame: Option<&MapFrame>,
) -> anyhow::Result<Vec<Outgoing>> {
    let yaw = frame.map_or(0.0, |f| f.origin[2]);
    let orientation = yaw_quaternion(yaw);
    let centre = |cell: Cell| {
        let [x, y] = match frame {
            Some(frame) => frame.cell_centre(cell),
            None => [f64::from(cell.col) + 0.5, f64::from(rows) - f64::from(cell.row) - 0.5],
        };
        json!({ "position": { "x": x, "y": y, "z": 0.0 }, "orientation": orientation })
    };
    // The grid's lower-left corner: the frame's origin for a Moving AI map; on a ROS map the
    // bottom row's lower edge, which is above the image's when its height is not a whole number
    // of cells (the cells cover the image from its top edge).
    let (corner, cell_size) = match frame {
        Some(frame) => {
            let [x0, y0, _] = frame.origin;
            let lift = frame.image_height_px as f64 * frame.resolution_m - f64::from(rows) * frame.cell_m;
            let (sin, cos) = yaw.sin_cos();
            ([x0 - sin * lift, y0 + cos * lift], frame.cell_m)
        }
        None => ([0.0, 0.0], 1.0),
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
        "pose": { "position": { "x": corner[0], "y": corner[1], "z": 0.0 }, "orientation": orientation },
        "column_count": cols,
        "cell_size": { "x": cell_size, "y": cell_size },
        "row_stride": cols,
        "cell_stride": 1,
        "fields": [{ "name": "occupancy", "offset": 0, "type": 1 }],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    });
    let mut out: Vec<Outgoing> = vec![(0, MAP_TOPIC.to_owned(), grid)];
    for (rank, cell) in starts.iter().enumerate() {
        out.push((0, pose_topic(rank as u16), json!({ "timestamp": timestamp(0), "frame_id": "map", "pose": centre(*cell) })));
    }
    let mut clock = MissionClock::default();
    for record in trace {
        let mission_ms = clock.observe(record);
        let ns = mission_ms.saturating_mul(1_000_000);
        let log = |level: u8, message: String| json!({ "timestamp": timestamp(mission_ms), "level": level, "message": message, "name": "orchestrator", "file": "", "line": 0 });
        match (&record.event, record.rank) {
            (TraceEvent::Host(HostEvent::Moved { to, .. }), Some(rank)) => {
                out.push((ns, pose_topic(rank.0), json!({ "timestamp": timestamp(mission_ms), "frame_id": "map", "pose": centre(*to) })));
            }
            (TraceEvent::Host(event @ (HostEvent::Killed { round, .. } | HostEvent::Excluded { round, .. })), Some(rank)) => {
                let how = if matches!(event, HostEvent::Killed { .. }) { "killed" } else { "excluded" };
                out.push((ns, KILLS_TOPIC.to_owned(), log(3, format!("robot {rank} {how} at iteration {round}"))));
            }
            (TraceEvent::Host(HostEvent::Paused { round, .. }), _) => {
                let message = format!("paused by the operator at iteration {round} (trace time {} ms)", record.t_ms);
                out.push((ns, PAUSES_TOPIC.to_owned(), log(2, message)));
            }
            (TraceEvent::Host(HostEvent::Resumed { round, paused_ms, .. }), _) => {
                let message = format!("resumed at iteration {round} after a pause of {paused_ms} ms (trace time {} ms)", record.t_ms);
                out.push((ns, PAUSES_TOPIC.to_owned(), log(2, message)));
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
    let frame = recorded_frame(dir, &resolved.map, resolved.cell_size);
    let messages = messages(size.height, size.width, &blocked, &resolved.start_cells(), &trace, frame.as_ref())?;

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
    channels.insert(PAUSES_TOPIC.into(), writer.add_channel(log, PAUSES_TOPIC, "json", &no_metadata)?);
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
        "wrote {}: {total} messages (1 map, {poses} poses, {} token events, {} kills, {} pause events)",
        file.display(),
        counts.get(TOKEN_TOPIC).copied().unwrap_or(0),
        counts.get(KILLS_TOPIC).copied().unwrap_or(0),
        counts.get(PAUSES_TOPIC).copied().unwrap_or(0)
    );
    Ok(ExitCode::SUCCESS)
}
