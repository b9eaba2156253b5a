#!/usr/bin/env python3
"""Tables 4.4-4.6 and 5.4-5.6 of docs/results/coverage.md, "The test-bed tables": the thesis's
percentage improvements (scripts/thesis-testbed-tables.json, transcribed from thesis 4.9.3 and
5.9.2) beside ours, from the runs.csv of configs/experiments/thesis-testbed.toml.

    scripts/testbed-table.py SWEEP_DIR                 one markdown section per thesis table
    scripts/testbed-table.py SWEEP_DIR --means         mean completion seconds per configuration

Completion time is `completion_ms` (the host's milliseconds at which the step that visited the
last free cell ended) in seconds, the test-bed's measure, for every algorithm alike; FAST's token
rounds and the others' step-clock iterations do not enter. Improvement is the thesis's,
100 (mean_b - mean_a) / mean_b, over runs paired by seed (both completed). p is the one-tailed
Wilcoxon signed-rank p-value for "a is lower than b", the sweep's own test
(signed_rank.wilcoxon_less: exact when at most 50 differences are left with no zero and no ties,
else the tie-corrected normal approximation), computed here so the script needs nothing beyond
the standard library.
"""

import csv
import json
import os
import sys
from collections import defaultdict

import signed_rank

HERE = os.path.dirname(os.path.abspath(__file__))


def load_runs(directory):
    runs = {}
    with open(os.path.join(directory, "runs.csv")) as f:
        for row in csv.DictReader(f):
            if row["completed"] != "true" or row["error"] or not row["completion_ms"]:
                continue
            key = (row["map"], int(row["robots"]), row["algorithm"])
            runs.setdefault(key, {})[int(row["seed"])] = (int(row["completion_ms"]) / 1000.0, float(row["redundancy_pct"]))
    return runs


def wilcoxon_less(pairs):
    """One-tailed p for "a < b" over (a, b) pairs: the sweep's test."""
    return signed_rank.wilcoxon_less(pairs)


def fmt_p(p):
    if p is None:
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.0e}"


def improvement(a, b):
    mean_a, mean_b = sum(a) / len(a), sum(b) / len(b)
    return 100.0 * (mean_b - mean_a) / mean_b if mean_b else float("nan")


def tables(directory):
    thesis = json.load(open(os.path.join(HERE, "thesis-testbed-tables.json")))
    runs = load_runs(directory)
    for name, table in thesis.items():
        m, a = table["map"], table["a"]
        title = " ".join(word.capitalize() for word in m.split("-"))
        print(f"### Table {name}: {a.upper()} against the others, {title}\n")
        print("| Robots | vs. | time: thesis | time: ours (p, n) | mean seconds: ours, a / b "
              "| non-overlap: thesis | redundancy: ours (p, n) |")
        print("|---:|---|---:|---:|---:|---:|---:|")
        for r in table["rows"]:
            ra, rb = runs.get((m, r["robots"], a), {}), runs.get((m, r["robots"], r["b"]), {})
            seeds = sorted(set(ra) & set(rb))
            if not seeds:
                print(f"| {r['robots']} | {r['b']} | {r['time_pct']:.2f}% | n/a | n/a | {r['redundancy_pct']:.2f}% | n/a |")
                continue
            cells = []
            for metric in (0, 1):
                pa = [ra[s][metric] for s in seeds]
                pb = [rb[s][metric] for s in seeds]
                p = wilcoxon_less(list(zip(pa, pb)))
                cells.append(f"{improvement(pa, pb):.1f}% (p={fmt_p(p)}, n={len(seeds)})")
                if metric == 0:
                    cells.append(f"{sum(pa) / len(pa):.0f} / {sum(pb) / len(pb):.0f}")
            print(f"| {r['robots']} | {r['b']} | {r['time_pct']:.2f}% | {cells[0]} | {cells[1]} "
                  f"| {r['redundancy_pct']:.2f}% | {cells[2]} |")
        print()


def means(directory):
    runs = load_runs(directory)
    by_map = defaultdict(list)
    for (m, robots, algorithm), seeds in runs.items():
        by_map[m].append((robots, algorithm, seeds))
    for m in sorted(by_map):
        print(f"#### {m}\n")
        print("| Robots | Algorithm | runs | completion s (mean) | redundancy % (mean) |")
        print("|---:|---|---:|---:|---:|")
        for robots, algorithm, seeds in sorted(by_map[m]):
            values = list(seeds.values())
            print(f"| {robots} | {algorithm} | {len(values)} | {sum(v[0] for v in values) / len(values):.0f} "
                  f"| {sum(v[1] for v in values) / len(values):.1f} |")
        print()


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    if "--means" in sys.argv[2:]:
        means(sys.argv[1])
    else:
        tables(sys.argv[1])
