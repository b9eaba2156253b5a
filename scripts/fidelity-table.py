#!/usr/bin/env python3
"""Tables of docs/results/coverage.md, "What moves CAC's improvement" and the two FAST sections
after it, from sweep directories (runs.csv and summary.json as `orchestrator sweep` writes them).

    scripts/fidelity-table.py ch4 DEFAULT_DIR NAME=DIR ...    CAC's improvement per switch
    scripts/fidelity-table.py effect ALGORITHM DEFAULT_DIR NAME=DIR ...
                                                             the switch's effect on the algorithm
    scripts/fidelity-table.py fast DEFAULT_DIR SWITCH_DIR     FAST re-selection, per map and team
    scripts/fidelity-table.py clock FAILURE_DIR CH5_DIR       FAST on the step clock
    scripts/fidelity-table.py cac-switch DEFAULT_DIR SWITCH_DIR
                                     CAC's improvement with SWITCH_DIR's CAC rows against
                                     DEFAULT_DIR's baselines (a switch that changes only CAC)
    scripts/fidelity-table.py idle NAME=DIR ...              CAC's cycles and idle steps per team

Improvement is the thesis's, 100 (mean_b - mean_a) / mean_b over runs paired by seed. The
p-values of the "effect" table are two-sided Wilcoxon signed-rank tests over every pair (normal
approximation with tie correction, zero differences dropped); the cells counted by "cac-switch"
use the sweep's own one-tailed test (signed_rank.wilcoxon_less). Both are computed here so the
script needs nothing beyond the standard library.
"""

import csv
import json
import math
import sys
from collections import defaultdict

import signed_rank

MAPS = ["free-world", "outdoor", "office"]


def rows(directory):
    with open(f"{directory}/runs.csv") as f:
        return list(csv.DictReader(f))


def summary(directory):
    with open(f"{directory}/summary.json") as f:
        return json.load(f)


def wilcoxon_two_sided(differences):
    d = [x for x in differences if x != 0]
    n = len(d)
    if n == 0:
        return 1.0
    ranks, tie_term = signed_rank.ranks_of(d)
    mean = n * (n + 1) / 4
    var = signed_rank.variance(n, tie_term)
    if var <= 0:
        return 1.0
    z = (abs(signed_rank.w_plus(d, ranks) - mean) - 0.5) / math.sqrt(var)
    return max(0.0, min(1.0, math.erfc(max(z, 0.0) / math.sqrt(2))))


def fmt_p(p):
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.0e}"


def ch4(default_dir, named):
    baselines = ["burgard", "puig", "yamauchi"]
    print("| setting | " + " | ".join(f"CAC vs {b}: mean improvement (range)" for b in baselines)
          + " | " + " | ".join(f"cells CAC faster at p<0.05 / worse at p>0.95 ({b})" for b in baselines) + " |")
    print("|---|" + "---:|" * (2 * len(baselines)))
    for name, directory in [("default", default_dir)] + named:
        comps = [c for c in summary(directory) if c["metric"] == "iterations" and c["a"] == "cac"]
        means, counts = [], []
        for b in baselines:
            imp = [c["improvement_pct"] for c in comps if c["b"] == b]
            better = sum(1 for c in comps if c["b"] == b and c["p_value"] < 0.05)
            worse = sum(1 for c in comps if c["b"] == b and c["p_value"] > 0.95)
            means.append(f"{sum(imp) / len(imp):+.1f}% ({min(imp):+.1f} to {max(imp):+.1f})")
            counts.append(f"{better} / {worse} of {len(imp)}")
        print(f"| {name} | " + " | ".join(means) + " | " + " | ".join(counts) + " |")


def paired(default_rows, switch_rows, algorithm, column):
    key = lambda r: (r["map"], r["robots"], r["seed"])
    base = {key(r): float(r[column]) for r in default_rows if r["algorithm"] == algorithm and r["completed"] == "true"}
    new = {key(r): float(r[column]) for r in switch_rows if r["algorithm"] == algorithm and r["completed"] == "true"}
    keys = sorted(set(base) & set(new))
    return [base[k] for k in keys], [new[k] for k in keys]


def effect(algorithm, default_dir, named):
    default_rows = rows(default_dir)
    print(f"| setting | {algorithm} runs completed | mean iterations: default → setting (p) | mean redundancy_pct: default → setting (p) |")
    print("|---|---:|---:|---:|")
    for name, directory in named:
        switch_rows = rows(directory)
        done = sum(1 for r in switch_rows if r["algorithm"] == algorithm and r["completed"] == "true")
        total = sum(1 for r in switch_rows if r["algorithm"] == algorithm)
        cells = []
        for column in ["iterations", "redundancy_pct"]:
            a, b = paired(default_rows, switch_rows, algorithm, column)
            p = wilcoxon_two_sided([y - x for x, y in zip(a, b)])
            cells.append(f"{sum(a) / len(a):.0f} → {sum(b) / len(b):.0f} (p={fmt_p(p)})" if column == "iterations"
                         else f"{sum(a) / len(a):.1f}% → {sum(b) / len(b):.1f}% (p={fmt_p(p)})")
        print(f"| {name} | {done} of {total} | " + " | ".join(cells) + " |")


def mean(values):
    return sum(values) / len(values) if values else float("nan")


def fast(default_dir, switch_dir):
    d, s = rows(default_dir), rows(switch_dir)
    print("| map | robots | iterations: on-arrival → every-section | redundancy_pct | mean updates per token | most updates in a token (9N) |")
    print("|---|---:|---:|---:|---:|---:|")
    for m in MAPS:
        for n in ["2", "4", "6", "8", "10"]:
            pick = lambda rs, c: [float(r[c]) for r in rs if r["algorithm"] == "fast" and r["map"] == m and r["robots"] == n and r[c] != ""]
            cells = []
            for c, f in [("iterations", "{:.0f}"), ("redundancy_pct", "{:.1f}%"), ("token_updates_mean", "{:.1f}")]:
                cells.append(f"{f.format(mean(pick(d, c)))} → {f.format(mean(pick(s, c)))}")
            cells.append(f"{max(pick(d, 'token_updates_max')):.0f} → {max(pick(s, 'token_updates_max')):.0f} ({9 * int(n)})")
            print(f"| {m} | {n} | " + " | ".join(cells) + " |")
    for c in ["iterations", "redundancy_pct"]:
        a, b = paired(d, s, "fast", c)
        print(f"\nall {len(a)} pairs, {c}: {mean(a):.2f} → {mean(b):.2f}, two-sided Wilcoxon p={fmt_p(wilcoxon_two_sided([y - x for x, y in zip(a, b)]))}")


def clock(failure_dir, ch5_dir):
    f, c5 = rows(failure_dir), rows(ch5_dir)
    print("| map | robots | FAST rounds | FAST step clock | Burgard | Yamauchi | FAST vs Burgard: rounds / step clock | FAST vs Yamauchi: rounds / step clock | no failures: FAST rounds / step clock |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m in MAPS:
        for n in ["2", "4", "6", "8", "10"]:
            sel = lambda rs, a, c: [float(r[c]) for r in rs if r["algorithm"] == a and r["map"] == m and r["robots"] == n and r["completed"] == "true"]
            rounds, steps = mean(sel(f, "fast", "iterations")), mean(sel(f, "fast", "step_clock_iterations"))
            bur, yam = mean(sel(f, "burgard", "iterations")), mean(sel(f, "yamauchi", "iterations"))
            imp = lambda a, b: 100 * (b - a) / b
            calm_r, calm_s = mean(sel(c5, "fast", "iterations")), mean(sel(c5, "fast", "step_clock_iterations"))
            print(f"| {m} | {n} | {rounds:.0f} | {steps:.0f} | {bur:.0f} | {yam:.0f} | {imp(rounds, bur):+.1f}% / {imp(steps, bur):+.1f}% "
                  f"| {imp(rounds, yam):+.1f}% / {imp(steps, yam):+.1f}% | {calm_r:.0f} / {calm_s:.0f} |")


def one_tailed_less(pairs):
    """p for "a < b" over (a, b) pairs: the sweep's own one-tailed Wilcoxon signed-rank test
    (signed_rank.wilcoxon_less), so a cell counts as the sweep's summary.json would count it."""
    p = signed_rank.wilcoxon_less(pairs)
    return 1.0 if p is None else p


def cac_switch(default_dir, switch_dir):
    d, s = rows(default_dir), rows(switch_dir)
    key = lambda r: (r["map"], r["robots"], r["seed"])
    cac = {key(r): float(r["iterations"]) for r in s if r["algorithm"] == "cac" and r["completed"] == "true"}
    cells = []
    for b in ["burgard", "puig", "yamauchi"]:
        base = {key(r): float(r["iterations"]) for r in d if r["algorithm"] == b and r["completed"] == "true"}
        imps, better, worse = [], 0, 0
        for m in MAPS:
            for n in ["2", "4", "6", "8", "10"]:
                ks = [k for k in sorted(cac) if k[0] == m and k[1] == n and k in base]
                pa, pb = [cac[k] for k in ks], [base[k] for k in ks]
                imps.append(100 * (mean(pb) - mean(pa)) / mean(pb))
                p = one_tailed_less(list(zip(pa, pb)))
                better += p < 0.05
                worse += p > 0.95
        cells.append((b, mean(imps), min(imps), max(imps), better, worse))
    print(" | ".join(f"CAC vs {b}: {m:+.1f}% ({lo:+.1f} to {hi:+.1f}), {bt} / {wr} cells" for b, m, lo, hi, bt, wr in cells))


IDLE = ["completion", "end_activation", "slowest_step", "map_report", "allocation"]


def idle(named):
    print("| setting | robots | cycles | iterations | idle steps per robot: " + " | ".join(IDLE) + " | total idle |")
    print("|---|---:|---:|---:|" + "---:|" * (len(IDLE) + 1))
    for name, directory in named:
        rs = [r for r in rows(directory) if r["algorithm"] == "cac" and r["completed"] == "true" and r["cac_cycles"] != ""]
        for n in ["2", "4", "6", "8", "10"]:
            sel = [r for r in rs if r["robots"] == n]
            parts = [mean([float(r[f"cac_idle_steps_{c}"]) for r in sel]) for c in IDLE]
            print(f"| {name} | {n} | {mean([float(r['cac_cycles']) for r in sel]):.1f} | {mean([float(r['iterations']) for r in sel]):.0f} | "
                  + " | ".join(f"{x:.1f}" for x in parts) + f" | {sum(parts):.1f} |")


def named_dirs(args):
    return [tuple(a.rsplit("=", 1)) for a in args]


if __name__ == "__main__":
    command, args = sys.argv[1], sys.argv[2:]
    if command == "ch4":
        ch4(args[0], named_dirs(args[1:]))
    elif command == "effect":
        effect(args[0], args[1], named_dirs(args[2:]))
    elif command == "fast":
        fast(args[0], args[1])
    elif command == "clock":
        clock(args[0], args[1])
    elif command == "cac-switch":
        cac_switch(args[0], args[1])
    elif command == "idle":
        idle(named_dirs(args))
    else:
        sys.exit(f"unknown command {command!r}: expected ch4, effect, fast, clock, cac-switch or idle")
