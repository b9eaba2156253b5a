//! `sweep --shard K/N` and `sweep merge`: the merged files of a sweep's shards are the files of
//! the same sweep run whole, byte for byte but for the wall-clock columns (`wall_ms` in the
//! coverage and partition runs.csv and in the partition summary.json's cases); shards that are
//! not the parts of one sweep are refused with exit 2.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use fleet_tests::*;

const LIMIT: Duration = Duration::from_secs(600);

fn run(args: &[&str]) -> std::process::Output {
    let output = orchestrator(args, LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
    output
}

/// runs.csv without its `wall_ms` column.
fn csv_without_wall_clock(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let wall = header.iter().position(|c| *c == "wall_ms");
    let keep = |line: &str| -> String {
        // The fields before wall_ms never hold a comma (names and numbers), so splitting is safe
        // up to it; the rest of the line is kept whole.
        match wall {
            Some(column) => {
                let fields: Vec<&str> = line.splitn(column + 2, ',').collect();
                let mut kept: Vec<&str> = fields[..column].to_vec();
                kept.extend(fields.get(column + 1));
                kept.join(",")
            }
            None => line.to_owned(),
        }
    };
    std::iter::once(keep(&header.join(","))).chain(lines.map(keep)).collect::<Vec<_>>().join("\n")
}

/// A JSON file without any `wall_ms` key.
fn json_without_wall_clock(path: &Path) -> serde_json::Value {
    fn strip(value: &mut serde_json::Value) {
        match value {
            serde_json::Value::Object(object) => {
                object.remove("wall_ms");
                object.values_mut().for_each(strip);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut value: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    strip(&mut value);
    value
}

/// Runs `args` whole (into `DIR/whole`, moved there from the merge's own `--out`, so the
/// output path the formation summary.json records is the same) and as `shards` shards, merges
/// them, and compares.
fn merged_equals_whole(label: &str, args: &[&str], shards: u64) -> Vec<PathBuf> {
    let dir = fresh_out(label);
    std::fs::create_dir_all(&dir).unwrap();
    let merged = dir.join("sweep");
    let mut whole_args = vec!["sweep"];
    whole_args.extend(args);
    whole_args.extend(["--jobs", "1", "--out", merged.to_str().unwrap()]);
    let output = run(&whole_args);
    assert!(output.status.success(), "{label}: {}", String::from_utf8_lossy(&output.stderr));
    let whole = dir.join("whole");
    std::fs::rename(&merged, &whole).unwrap();
    let mut shard_dirs = Vec::new();
    for k in 1..=shards {
        let out = dir.join(format!("shard-{k}"));
        let shard = format!("{k}/{shards}");
        let mut shard_args = vec!["sweep"];
        shard_args.extend(args);
        shard_args.extend(["--jobs", "1", "--shard", &shard, "--out", out.to_str().unwrap()]);
        let output = run(&shard_args);
        assert!(output.status.success(), "{label} shard {shard}: {}", String::from_utf8_lossy(&output.stderr));
        assert!(out.join("shard.json").is_file());
        shard_dirs.push(out);
    }
    // Any order of the shard directories.
    let mut merge_args = vec!["sweep".to_owned(), "merge".to_owned()];
    merge_args.extend(shard_dirs.iter().rev().map(|d| d.display().to_string()));
    merge_args.extend(["--out".to_owned(), merged.display().to_string()]);
    let merge_args: Vec<&str> = merge_args.iter().map(String::as_str).collect();
    let output = run(&merge_args);
    assert!(output.status.success(), "{label} merge: {}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(csv_without_wall_clock(&merged.join("runs.csv")), csv_without_wall_clock(&whole.join("runs.csv")), "{label}: runs.csv");
    assert_eq!(
        std::fs::read_to_string(merged.join("report.md")).unwrap(),
        std::fs::read_to_string(whole.join("report.md")).unwrap(),
        "{label}: report.md"
    );
    assert_eq!(json_without_wall_clock(&merged.join("summary.json")), json_without_wall_clock(&whole.join("summary.json")), "{label}");
    if !label.contains("partition") {
        // Without wall-clock fields the summary is the same text, byte for byte.
        assert_eq!(std::fs::read(merged.join("summary.json")).unwrap(), std::fs::read(whole.join("summary.json")).unwrap(), "{label}");
    }
    shard_dirs
}

#[test]
fn merged_shards_give_the_files_of_the_whole_sweep_and_bad_sets_of_shards_are_refused() {
    let coverage = merged_equals_whole(
        "shards-coverage",
        &["--maps", "tiny-rooms", "--algorithms", "fast,bsa", "--robots", "2,3", "--seeds", "3", "--compare", "fast:bsa"],
        3,
    );
    let formation = merged_equals_whole(
        "shards-formation",
        &[
            "--mission",
            "formation",
            "--robots",
            "4",
            "--diameters",
            "1",
            "--placements",
            "best,random",
            "--activation-probabilities",
            "0.5",
            "--seeds",
            "2..3",
        ],
        2,
    );
    merged_equals_whole(
        "shards-partition",
        &["--mission", "partition", "--maps", "office", "--algorithms", "mbcp,kh", "--robots", "4", "--seeds", "2"],
        2,
    );

    let refused = |dirs: &[&PathBuf], needle: &str| {
        let out = fresh_out("merge-refused");
        let mut args = vec!["sweep".to_owned(), "merge".to_owned()];
        args.extend(dirs.iter().map(|d| d.display().to_string()));
        args.extend(["--out".to_owned(), out.display().to_string()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let output = run(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in {stderr}");
    };
    refused(&[&coverage[0], &coverage[1], &coverage[0]], "overlap");
    refused(&[&coverage[0], &coverage[2]], "shard 2/3 is missing");
    refused(&[&coverage[0], &formation[1]], "different sweeps");
    let not_a_shard = fresh_out("not-a-shard");
    std::fs::create_dir_all(&not_a_shard).unwrap();
    refused(&[&not_a_shard], "not a sweep shard");
    let output = run(&["sweep", "--shard", "4/3", "--seeds", "1"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("4/3"));
}
