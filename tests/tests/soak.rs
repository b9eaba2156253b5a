//! `orchestrator soak`: a few live runs with random kills, freezes and restarts, on both
//! transports. The report's counts are checked against the runs' own metrics.json files, and the
//! runs' processes and iceoryx2 files against the machine, so that a report that counted wrong
//! or a leak the soak did not see fails here.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Duration;

use fleet_tests::*;
use orchestrator::soak::leftovers::{iceoryx2_files, FleetFiles};
use serde_json::Value;

const LIMIT: Duration = Duration::from_secs(400);

fn counts(value: &Value) -> BTreeMap<String, u64> {
    value.as_object().unwrap().iter().map(|(k, v)| (k.clone(), v.as_u64().unwrap())).collect()
}

#[test]
fn three_soak_runs_report_what_their_metrics_say_and_leave_nothing() {
    let _guard = fleet_lock();
    let out = fresh_out("soak");
    let before = iceoryx2_files();
    let out_s = out.display().to_string();
    let mut child =
        spawn_orchestrator(&["soak", "--runs", "3", "--seed", "11", "--transport", "both", "--keep", "--json", "--out", &out_s]);
    let soak_pid = child.id();
    let output = wait_output(&mut child, LIMIT);
    let report = metrics_of(&output);
    assert!(output.status.success(), "{report:#}");
    assert_eq!((report["runs"].as_u64(), report["passed"].as_u64(), report["failed"].as_u64()), (Some(3), Some(3), Some(0)), "{report:#}");
    for count in ["hangs", "coverage_losses", "leaked_processes", "leaked_shm_files"] {
        assert_eq!(report[count], 0, "{count}: {report:#}");
    }
    assert_eq!(counts(&report["transports"]), BTreeMap::from([("iceoryx2".into(), 2), ("tcp".into(), 1)]));

    let records = report["run_records"].as_array().unwrap();
    assert_eq!(records.len(), 3);
    let mut drawn: BTreeMap<String, u64> = BTreeMap::new();
    let mut applied: BTreeMap<String, u64> = BTreeMap::new();
    let (mut recovered, mut unmeasured, mut excluded, mut longest) = (0u64, 0u64, 0u64, 0u64);
    let mut pids: BTreeSet<u32> = BTreeSet::from([soak_pid]);
    let mut fleets = Vec::new();
    for (index, record) in records.iter().enumerate() {
        let dir = PathBuf::from(record["dir"].as_str().unwrap());
        let metrics: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("run/metrics.json")).unwrap()).unwrap();
        assert_eq!(metrics["seed"], record["seed"]);
        assert_eq!(metrics["seed"].as_u64(), Some(11 + index as u64));
        assert_eq!(metrics["transport"], record["transport"]);
        assert_eq!(metrics["completed"], true, "{metrics:#}");
        assert_eq!(metrics["cells_unvisited"], 0, "{metrics:#}");
        for kind in record["faults"].as_array().unwrap() {
            *drawn.entry(kind.as_str().unwrap().to_owned()).or_insert(0) += 1;
        }
        for fault in metrics["faults"].as_array().unwrap() {
            let kind = fault["kind"].as_str().unwrap();
            let kind = if fault["holding_token"] == true { format!("{kind}_holding_token") } else { kind.to_owned() };
            *applied.entry(kind).or_insert(0) += 1;
        }
        for time in metrics["recovery_ms"].as_array().unwrap() {
            match time.as_u64() {
                Some(ms) => {
                    recovered += 1;
                    longest = longest.max(ms);
                }
                None => unmeasured += 1,
            }
        }
        excluded += metrics["excluded"].as_array().unwrap().len() as u64;
        // Every process the run started: the first ones are in its fleet.json, a restarted
        // robot's new one replaced the old there.
        let started: BTreeSet<u32> = record["started"]["pids"].as_array().unwrap().iter().map(|p| p.as_u64().unwrap() as u32).collect();
        assert!(started.is_superset(&fleet_pids(&dir.join("run")).into_iter().collect()), "{record:#}");
        pids.extend(&started);
        let replay = record["replay"].as_str().unwrap();
        assert!(replay.starts_with("orchestrator run --map ") && replay.contains(&format!("--seed {}", 11 + index)), "{replay}");
        if record["transport"] == "iceoryx2" {
            fleets.push(record["started"]["iceoryx2_fleet"].as_str().unwrap().to_owned());
            assert!(record["files_seen_while_running"].as_u64().unwrap() > 0, "the leak check saw no file of a running fleet: {record:#}");
        }
    }
    let mut faults_reported = counts(&report["faults"]);
    faults_reported.retain(|_, n| *n > 0);
    assert_eq!(faults_reported, drawn);
    assert_eq!(counts(&report["applied"]), applied);
    assert!(applied.values().sum::<u64>() > 0, "no fault was applied: {report:#}");
    assert_eq!(report["recoveries"]["count"].as_u64(), Some(recovered));
    assert_eq!(report["recoveries"]["unmeasured"].as_u64(), Some(unmeasured));
    if recovered > 0 {
        assert_eq!(report["recoveries"]["max_ms"].as_u64(), Some(longest));
    }
    assert_eq!(report["excluded"].as_u64(), Some(excluded));

    // Nothing of the soak is left on the machine: no process, no iceoryx2 file.
    let alive: Vec<u32> = pids.iter().copied().filter(|pid| process_exists(*pid)).collect();
    assert!(alive.is_empty(), "processes left: {alive:?}");
    for fleet in fleets {
        let files = FleetFiles { before: before.clone(), pids: pids.clone(), fleet: Some(fleet) };
        assert_eq!(files.now(), Vec::<PathBuf>::new());
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_soak_of_no_runs_is_refused_by_name() {
    let output = orchestrator(&["soak", "--runs", "0"], Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("--runs 0"), "{}", String::from_utf8_lossy(&output.stderr));
}
