//! `orchestrator bench --quick`: the smoke test of the bench. It checks that every section was
//! measured (positive sample counts) and that the fleets it started are gone; it never checks a
//! timing value, which depends on the machine.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use fleet_tests::*;

#[test]
fn quick_bench_measures_every_section_and_leaves_no_process() {
    let _guard = fleet_lock();
    let out = fresh_out("bench-quick");
    let out_s = out.display().to_string();
    let output = orchestrator(&["bench", "--quick", "--out", &out_s, "--json"], Duration::from_secs(300));
    assert!(output.status.success(), "bench failed:\n{}", String::from_utf8_lossy(&output.stderr));
    let report = metrics_of(&output);
    let on_disk: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    assert_eq!(report, on_disk, "the --json line is bench.json");
    assert_eq!(report["schema"], "mrc-bench/1");
    assert!(report["machine"]["nproc"].as_u64().unwrap() >= 1);
    let samples = |value: &serde_json::Value, what: &str| {
        let n = value["samples"].as_u64().unwrap_or_else(|| panic!("{what} has no sample count: {value}"));
        assert!(n > 0, "{what} has no samples");
        assert!(value["unit"].is_string(), "{what} has no unit");
        for key in ["p50", "p99", "mean"] {
            assert!(value[key].is_number(), "{what} has no {key}");
        }
    };
    let section = |name: &str| {
        let items = report[name].as_array().unwrap_or_else(|| panic!("no {name} section"));
        assert!(!items.is_empty(), "the {name} section is empty");
        items.clone()
    };
    let floor = section("floor");
    for (transport, path) in [("iceoryx2", "mailbox"), ("tcp", "mailbox"), ("tcp", "bare-socket")] {
        let entry = floor
            .iter()
            .find(|f| f["transport"] == transport && f["path"] == path)
            .unwrap_or_else(|| panic!("no {transport} {path} floor"));
        samples(&entry["round_trip"], &format!("floor {transport} {path}"));
    }
    let hops = section("token_hop");
    for transport in ["iceoryx2", "tcp"] {
        let hop = hops.iter().find(|h| h["transport"] == transport).unwrap_or_else(|| panic!("no {transport} token hop"));
        samples(&hop["hop"], "token hop");
        samples(&hop["critical_section"], "critical section");
        // The transport part, from the two processes' microsecond stamps of each token.
        let part = &hop["token_transport"];
        assert!(part["tokens"].as_u64().is_some_and(|n| n > 0), "{transport}: no token transport samples: {hop}");
        let ms = &part["ms"];
        assert!(ms["p50"].as_f64().unwrap() <= ms["max"].as_f64().unwrap(), "{transport}: {part}");
    }
    for ring in section("ring") {
        for key in ["ring_round", "kill_to_ring_formed", "kill_to_token_back"] {
            samples(&ring[key], key);
        }
    }
    for formation in section("formation") {
        samples(&formation["kill_to_survivor_notice"], "formation notice");
        samples(&formation["kill_to_all_noticed"], "formation all noticed");
    }
    let views = section("view");
    assert_eq!(views.len(), 1, "one view-cost measurement");
    let view = &views[0];
    samples(&view["without_view"], "runs without the view");
    samples(&view["with_view"], "runs with the view");
    let frames = view["frames_read"].as_array().unwrap();
    assert_eq!(frames.len(), view["pairs"].as_u64().unwrap() as usize);
    assert!(frames.iter().all(|f| f.as_u64().unwrap() > 0), "a page read every run with the view: {view}");
    assert!(view["ratio_of_medians"].as_f64().unwrap() > 0.0);
    // Whole simulated missions, each its own process: measured (positive CPU time and memory),
    // complete, and the same counts as the run's own metrics.json.
    let scale = section("scale");
    for algorithm in ["fast", "yamauchi", "state", "dk"] {
        assert!(scale.iter().any(|r| r["algorithm"] == algorithm), "no {algorithm} scale run: {scale:?}");
    }
    for run in &scale {
        assert!(run["moves"].as_u64().unwrap() > 0 && run["cpu_s"].as_f64().unwrap() > 0.0, "{run}");
        assert!(run["peak_rss_kib"].as_u64().unwrap() > 0, "{run}");
        let metrics: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("scale").join("runs").join(run["name"].as_str().unwrap()).join("metrics.json")).unwrap(),
        )
        .unwrap();
        if run["mission"] == "coverage" {
            assert_eq!(run["completed"], true, "{run}");
            assert_eq!(run["moves"], metrics["total_moves"], "{run}");
            if run["algorithm"] == "fast" {
                // The token's figures are the run's own, and the frames are at least what they carry.
                assert_eq!(run["token_updates_max"], metrics["token_updates_max"], "{run}");
                let updates = run["token_updates_max"].as_u64().unwrap();
                assert!(updates > 0 && run["token_frame_bytes_max"].as_u64().unwrap() > 2 * updates, "{run}");
                let side = run["side"].as_u64().unwrap();
                assert!(run["full_map_frame_bytes"].as_u64().unwrap() > side * side, "{run}");
            } else {
                assert!(run["token_frame_bytes_max"].is_null(), "{run}");
            }
        } else {
            assert_eq!(run["moves"], metrics["total_activations"], "{run}");
        }
    }
    assert!(section("scale_growth").iter().all(|g| g["exponent"].is_number() && g["points"].as_u64().unwrap() >= 2));
    let ratios = section("ratios");
    for name in ["token_transport_vs_floor_iceoryx2", "token_transport_vs_floor_tcp", "token_transport_vs_bare_tcp"] {
        assert!(ratios.iter().any(|r| r["name"] == name && r["value"].as_f64().is_some_and(|v| v > 0.0)), "no ratio {name}: {ratios:?}");
    }
    // Listed, not asserted empty: another developer's fleet may hold /dev/shm entries meanwhile.
    assert!(report["dev_shm_new_entries"].is_array());
    // Every fleet the bench started is gone.
    let fleets = std::fs::read_dir(out.join("fleets")).unwrap();
    let mut checked = 0;
    for fleet in fleets {
        let path = fleet.unwrap().path();
        // The view section's fleets are one level down, a directory per run of each pair.
        if path.file_name().is_some_and(|n| n == "view") {
            for run in std::fs::read_dir(&path).unwrap() {
                assert_fleet_gone(&run.unwrap().path());
                checked += 1;
            }
            continue;
        }
        assert_fleet_gone(&path);
        checked += 1;
    }
    assert!(checked >= 9, "expected hop, ring, formation and view fleets, found {checked}");
}
