#!/usr/bin/env python3
"""Puts a sweep's improvements beside the thesis's Tables 4.1-4.3 / 5.1-5.3.

Usage: scripts/compare-with-thesis.py SWEEP_DIR [SWEEP_DIR ...] > tables.md

Reads each SWEEP_DIR/summary.json (written by `orchestrator sweep`) and
scripts/thesis-tables.json (the thesis's printed tables, transcribed from
shared/seed/thesis.txt), and prints one markdown table per thesis table found
in the sweeps: the thesis's percentage improvement next to ours, with our
one-tailed Wilcoxon p-value and number of paired runs.
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main(dirs):
    thesis = json.load(open(os.path.join(HERE, "thesis-tables.json")))
    ours = {}
    for d in dirs:
        for c in json.load(open(os.path.join(d, "summary.json"))):
            ours[(c["map"], c["robots"], c["a"], c["b"], c["metric"])] = c
    for name, table in thesis.items():
        a, m = table["a"], table["map"]
        rows = [r for r in table["rows"] if (m, r["robots"], a, r["b"], "iterations") in ours]
        if not rows:
            continue
        print(f"### Table {name}: {a.upper()} against the others, {m}\n")
        print("| Robots | vs. | time: thesis | time: ours (p, n) | redundancy: thesis | redundancy: ours (p, n) |")
        print("|---:|---|---:|---:|---:|---:|")
        for r in rows:
            cells = []
            for metric, key in (("iterations", "time_pct"), ("redundancy_pct", "redundancy_pct")):
                c = ours.get((m, r["robots"], a, r["b"], metric))
                if c is None or c["improvement_pct"] is None:
                    mine = "n/a"
                else:
                    p = "n/a" if c["p_value"] is None else f"{c['p_value']:.2g}"
                    mine = f"{c['improvement_pct']:.1f}% (p={p}, n={c['n']})"
                cells += [f"{r[key]:.2f}%", mine]
            print(f"| {r['robots']} | {r['b']} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} |")
        print()


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
