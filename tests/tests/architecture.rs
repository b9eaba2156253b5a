//! The dependency invariants of ARCHITECTURE.md, checked on the resolved dependency graph.
//!
//! `cargo metadata` gives the graph cargo would build (every platform, every feature the
//! workspace enables); this test walks its normal edges (`dep_kinds[].kind == null`: not dev, not
//! build) from a crate and fails, naming the whole path, when a crate it must not link is reached:
//!
//! - `coord`, `world`, `sim-host` and `localizer` are IO-free: no tokio, iceoryx2, mio or clap,
//!   however deep (the `localizer` binary is the separate package `localizer-cli`);
//! - `bridge` (the robot bridge's protocol, odometry, controller, the bridge process's stop rule
//!   and the emulated firmware) is IO-free too, and has no serial port (that is `bridge-serial`);
//! - `wire` holds messages, frames and transports only: no clap or tracing-subscriber (process
//!   start-up is `fleet-process`'s).
//!
//! Each check first asserts that the crate is in the workspace, and a control check asserts the
//! walk does find what is really there (world-server reaches tokio through wire, sim-host reaches
//! the image decoder through world), so an empty or misread graph cannot pass.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

/// The workspace's resolved graph: package names by id, and each package's normal dependencies.
#[derive(Debug)]
struct Graph {
    /// Package id -> package name.
    names: BTreeMap<String, String>,
    /// Package id -> ids of its normal (not dev, not build) dependencies.
    normal_deps: BTreeMap<String, Vec<String>>,
    /// Workspace member name -> package id.
    members: BTreeMap<String, String>,
}

impl Graph {
    /// Runs `cargo metadata` on this workspace once per test binary.
    fn get() -> &'static Graph {
        static GRAPH: OnceLock<Graph> = OnceLock::new();
        GRAPH.get_or_init(Graph::load)
    }

    fn load() -> Graph {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent: the workspace root");
        let output = Command::new(env!("CARGO"))
            .args(["metadata", "--format-version", "1", "--manifest-path"])
            .arg(root.join("Cargo.toml"))
            .output()
            .expect("running cargo metadata");
        assert!(output.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&output.stderr));
        let metadata: Value = serde_json::from_slice(&output.stdout).expect("cargo metadata prints JSON");

        let names: BTreeMap<String, String> = metadata["packages"]
            .as_array()
            .expect("metadata.packages")
            .iter()
            .map(|p| (p["id"].as_str().unwrap().to_owned(), p["name"].as_str().unwrap().to_owned()))
            .collect();
        let members = metadata["workspace_members"]
            .as_array()
            .expect("metadata.workspace_members")
            .iter()
            .map(|id| {
                let id = id.as_str().unwrap().to_owned();
                (names[&id].clone(), id)
            })
            .collect();
        let mut normal_deps = BTreeMap::new();
        for node in metadata["resolve"]["nodes"].as_array().expect("metadata.resolve.nodes: cargo metadata ran without --no-deps") {
            let deps = node["deps"]
                .as_array()
                .expect("resolve.nodes[].deps")
                .iter()
                .filter(|dep| dep["dep_kinds"].as_array().expect("deps[].dep_kinds").iter().any(|kind| kind["kind"].is_null()))
                .map(|dep| dep["pkg"].as_str().unwrap().to_owned())
                .collect();
            normal_deps.insert(node["id"].as_str().unwrap().to_owned(), deps);
        }
        Graph { names, normal_deps, members }
    }

    /// The shortest normal-dependency path from workspace member `from` to a package named `to`,
    /// as package names, if there is one. Panics if `from` is not a workspace member.
    fn path(&self, from: &str, to: &str) -> Option<Vec<String>> {
        let start = self.members.get(from).unwrap_or_else(|| panic!("{from} is not a workspace member: {:?}", self.members.keys()));
        let mut parent: BTreeMap<&str, &str> = BTreeMap::new();
        let mut queue = VecDeque::from([start.as_str()]);
        parent.insert(start, start);
        while let Some(id) = queue.pop_front() {
            if self.names[id] == to {
                let mut path = vec![self.names[id].clone()];
                let mut at = id;
                while parent[at] != at {
                    at = parent[at];
                    path.push(self.names[at].clone());
                }
                path.reverse();
                return Some(path);
            }
            for dep in self.normal_deps.get(id).map(Vec::as_slice).unwrap_or_default() {
                if !parent.contains_key(dep.as_str()) {
                    parent.insert(dep, id);
                    queue.push_back(dep);
                }
            }
        }
        None
    }

    /// Fails with every forbidden package `crate_name` reaches, each with its path.
    fn assert_free_of(&self, crate_name: &str, forbidden: &[&str], why: &str) {
        let found: Vec<String> = forbidden.iter().filter_map(|bad| self.path(crate_name, bad)).map(|path| path.join(" -> ")).collect();
        assert!(found.is_empty(), "{crate_name} must not depend on {forbidden:?} ({why}), but:\n  {}", found.join("\n  "));
    }
}

/// The async runtime, the shared-memory transport, the poller under both, the argument parser.
const IO_CRATES: [&str; 4] = ["tokio", "iceoryx2", "mio", "clap"];

#[test]
fn coord_is_io_free() {
    Graph::get().assert_free_of("coord", &IO_CRATES, "the algorithms never do IO");
}

#[test]
fn world_is_io_free() {
    Graph::get().assert_free_of("world", &IO_CRATES, "the simulated host runs the world unchanged");
}

#[test]
fn sim_host_is_io_free() {
    Graph::get().assert_free_of("sim-host", &IO_CRATES, "the simulated host has virtual time and simulated delivery only");
}

#[test]
fn localizer_is_io_free() {
    Graph::get().assert_free_of(
        "localizer",
        &IO_CRATES,
        "the world-server renders with it and any host decodes with it; the command line is localizer-cli's",
    );
}

#[test]
fn bridge_is_io_free() {
    let mut forbidden = IO_CRATES.to_vec();
    forbidden.push("serialport");
    Graph::get().assert_free_of(
        "bridge",
        &forbidden,
        "the e-puck's protocol, odometry, controller, the bridge process's stop rule and emulated firmware are IO-free; the serial port is bridge-serial's",
    );
}

#[test]
fn wire_has_no_process_start_up() {
    Graph::get().assert_free_of("wire", &["clap", "tracing-subscriber"], "flags and logging set-up belong to fleet-process");
}

/// The walk finds real transitive dependencies, so the checks above cannot pass on an empty or
/// misread graph.
#[test]
fn the_walk_finds_what_is_there() {
    let graph = Graph::get();
    let to_tokio = graph.path("world-server", "tokio").expect("world-server reaches tokio");
    assert_eq!(to_tokio.first().map(String::as_str), Some("world-server"));
    assert_eq!(to_tokio.last().map(String::as_str), Some("tokio"));
    assert!(graph.path("wire", "iceoryx2").is_some(), "wire reaches iceoryx2");
    // Two edges deep: sim-host -> world -> image (or, as short, through localizer).
    let to_image = graph.path("sim-host", "image").expect("sim-host reaches image through world or localizer");
    assert_eq!(to_image.len(), 3, "{to_image:?}");
    assert!(to_image[1] == "world" || to_image[1] == "localizer", "{to_image:?}");
    assert_eq!(graph.path("world", "image").expect("world reads images"), ["world", "image"]);
    // Dev-dependencies are not followed: world's tests use tempfile, its library does not.
    assert!(graph.path("world", "tempfile").is_none(), "dev-dependencies are not normal edges");
    assert!(graph.path("fleet-process", "clap").is_some(), "fleet-process carries the argument parser");
    assert_eq!(graph.path("localizer-cli", "localizer").expect("the binary uses the library"), ["localizer-cli", "localizer"]);
    assert!(graph.path("localizer-cli", "clap").is_some(), "the localizer's argument parser is in its binary package");
    // The simulated host renders and decodes camera frames with the IO-free library itself.
    assert_eq!(graph.path("sim-host", "localizer").expect("sim-host uses the localizer"), ["sim-host", "localizer"]);
}

/// Hosts carry an algorithm's messages and events without looking inside them: the rules that
/// depend on what an event means (the hold, the token trap, the fault schedule's milestones) are
/// `coord::host`'s and the families'. The host sources (not their tests) must not name FAST's or
/// any other algorithm's message or event types.
#[test]
fn hosts_do_not_look_inside_algorithms() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent: the workspace root");
    let hosts = [
        "robot-node/src/lib.rs",
        "robot-node/src/formation.rs",
        "robot-node/src/partition.rs",
        "sim-host/src/lib.rs",
        "sim-host/src/formation.rs",
        "sim-host/src/camera.rs",
        "world-server/src/floor_server.rs",
        "localizer/cli/src/serve.rs",
        "sim-host/src/partition.rs",
        "world-server/src/server.rs",
        "world-server/src/partition_server.rs",
    ];
    let forbidden = [
        "FastEvent",
        "FastMessage",
        "PhilosopherMessage",
        "FormationMessage::",
        "PartitionMessage::",
        "PartitionEvent::",
        "PartitionObservation::",
    ];
    let mut read = 0;
    for host in hosts {
        let text = std::fs::read_to_string(root.join(host)).unwrap_or_else(|e| panic!("reading {host}: {e}"));
        read += 1;
        // Only the host code, not a `#[cfg(test)] mod tests` at its end.
        let code = text.split("#[cfg(test)]").next().unwrap_or_default();
        for name in forbidden {
            assert!(!code.contains(name), "{host} names `{name}`: a host must not look inside an algorithm's messages or events");
        }
    }
    assert_eq!(read, hosts.len());
    // The check can fail: the module that owns the rules does name them.
    let owner = std::fs::read_to_string(root.join("coord/src/coverage/node.rs")).expect("reading coord/src/coverage/node.rs");
    assert!(owner.contains("FastEvent"), "the family that classifies events names them");
}
