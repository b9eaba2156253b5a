#!/usr/bin/env python3
"""Puts a formation sweep's results beside the thesis's Tables 3.1-3.5.

Usage: scripts/compare-formation-with-thesis.py SWEEP_DIR > tables.md

Reads SWEEP_DIR/summary.json (written by `orchestrator sweep --mission formation`, e.g. of
configs/experiments/thesis-ch3.toml) and scripts/thesis-ch3-tables.json (the thesis's printed
tables, transcribed from shared/seed/thesis.txt), and prints markdown: per circle size the
thesis's percentage improvement of STATE over DK next to ours (Tables 3.1-3.3), then the
thesis's Wilcoxon p-values next to ours (Tables 3.4-3.5), marking p < 0.05 with *.
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
PLACEMENTS = ["best", "random", "worst"]
PROBABILITIES = ["0.0", "0.25", "0.5", "1.0"]
SIZES = {"1": "small", "2": "medium", "3": "large"}


def star(p):
    return "*" if p is not None and p < 0.05 else ""


def p_text(p):
    if p is None:
        return "n/a"
    return f"{p:.6f}" if p >= 1e-6 else f"{p:.1e}"


def main(sweep):
    thesis = json.load(open(os.path.join(HERE, "thesis-ch3-tables.json")))
    ours = {}
    for c in json.load(open(os.path.join(sweep, "summary.json")))["comparisons"]:
        if c["robots"] != 5 or c["b"] != "dk":
            continue
        key = (str(int(c["diameter_m"])) if float(c["diameter_m"]).is_integer() else str(c["diameter_m"]),
               c["placement"], str(float(c["b_activation_probability"])), c["metric"])
        ours[key] = c
    for number, diameter in (("3.1", "1"), ("3.2", "2"), ("3.3", "3")):
        print(f"### Table {number}: STATE over DK, {SIZES[diameter]} circle ({diameter} m)\n")
        print("| Placement | STATE vs. | activations: thesis | activations: ours | time: thesis | time: ours |")
        print("|---|---|---:|---:|---:|---:|")
        for placement in PLACEMENTS:
            for p in PROBABILITIES:
                t = thesis["improvement"][diameter][placement][p]
                cells = []
                for metric, key in (("total_activations", "activations_pct"), ("max_time_s", "time_pct")):
                    c = ours.get((diameter, placement, p, metric))
                    mine = "n/a" if c is None or c["improvement_pct"] is None else f"{c['improvement_pct']:.2f}%"
                    cells += [f"{t[key]:.2f}%", mine]
                label = f"DK (P={float(p):g})"
                print(f"| {placement} | {label} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} |")
        print()
    for number, metric, key in (("3.4", "total_activations", "activations"), ("3.5", "max_time_s", "time")):
        print(f"### Table {number}: Wilcoxon p-values for {key} (* = p < 0.05)\n")
        print("| Circle | STATE vs. | best: thesis | best: ours | random: thesis | random: ours | worst: thesis | worst: ours |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for diameter in ("1", "2", "3"):
            for p in PROBABILITIES:
                cells = []
                for placement in PLACEMENTS:
                    t = thesis["p_values"][key][diameter][placement][p]
                    c = ours.get((diameter, placement, p, metric))
                    mine = "n/a" if c is None else p_text(c["p_value"]) + star(c["p_value"])
                    cells += [p_text(t) + star(t), mine]
                print(f"| {SIZES[diameter]} ({diameter} m) | P_r={float(p):g} | " + " | ".join(cells) + " |")
        print()


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
