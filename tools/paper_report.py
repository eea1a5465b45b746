#!/usr/bin/env python3
"""Writes report.md for tools/reproduce-paper: every number the paper states
beside the one measured from our recordings, each with a tolerance and a
verdict. Standard library only. Exit status 1 if any check fails."""

import argparse
import csv
import json
import math
import os
import sys


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fnum(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def curve(table, p):
    """(k, v_s, q) of one p of the p0 = 0 study, sorted by density."""
    pts = [
        (fnum(r["density"]), fnum(r["mean_speed"]), fnum(r["flow"]))
        for r in table
        if abs(fnum(r["p"]) - p) < 1e-9 and fnum(r["p0"]) == 0.0
    ]
    return sorted(pts)


def modal_class(path):
    """The class with the largest count in one of the analyser's histogram CSVs."""
    best = None
    for r in rows(path):
        keys = list(r.keys())
        count = fnum(r.get("count", r[keys[1]]))
        if best is None or count > best[1]:
            best = (r[keys[0]], count)
    return best[0] if best else "?"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--quick", type=int, default=0)
    ap.add_argument("--fd-cells", type=int, required=True)
    ap.add_argument("--fd-step", type=float, required=True)
    ap.add_argument("--elapsed", type=int, default=0)
    a = ap.parse_args()
    out = a.out
    checks = []

    def check(name, paper, ours, ok, tol, fmt="{:.4f}"):
        shown = fmt.format(ours) if isinstance(ours, float) else str(ours)
        checks.append((name, paper, shown, tol, bool(ok)))

    fd = rows(os.path.join(out, "fundamental", "fundamental.csv"))
    one = curve(fd, 1.0)
    # A transition is located to within one density step of the sweep, plus 1/K.
    tol_k = a.fd_step + 1.0 / a.fd_cells
    plateau1 = [k for k, v, _ in one if abs(v - 1.0) < 0.01]
    plateau05 = [k for k, v, _ in one if abs(v - 0.5) < 0.01]
    k12 = max(plateau1) if plateau1 else math.nan
    k23 = min(plateau05) if plateau05 else math.nan
    k34 = max(plateau05) if plateau05 else math.nan
    check("transition (I) -> (II), p0 = 0, p = 1", "k = 1/3", k12, abs(k12 - 1 / 3) <= tol_k, f"+-{tol_k:.4f}")
    check("transition (II) -> (III), p0 = 0, p = 1", "k = 0.4", k23, abs(k23 - 0.4) <= tol_k, f"+-{tol_k:.4f}")
    check("transition (III) -> (IV), p0 = 0, p = 1", "k = 2/3", k34, abs(k34 - 2 / 3) <= tol_k, f"+-{tol_k:.4f}")
    reg1 = [v for k, v, _ in one if 0.05 <= k <= 0.30]
    reg3 = [v for k, v, _ in one if 0.42 <= k <= 0.64]
    m1 = sum(reg1) / len(reg1) if reg1 else math.nan
    m3 = sum(reg3) / len(reg3) if reg3 else math.nan
    check("plateau speed in region (I)", "1 cell/s", m1, abs(m1 - 1) <= 0.01, "+-0.01")
    check("plateau speed in region (III)", "0.5 cell/s", m3, abs(m3 - 0.5) <= 0.01, "+-0.01")
    for p in (0.0, 0.25, 0.5, 0.75, 0.9):
        c = curve(fd, p)
        v = c[0][1] if c else math.nan
        check(f"free-flow speed at k = {c[0][0]:.3f}, p = {p}", f"vmax - p = {5 - p}", v,
              abs(v - (5 - p)) <= 0.05, "+-0.05")
    # The heavily congested branch (IV): q depends on k alone.
    spread = 0.0
    for k, _, q in one:
        if k < 0.7:
            continue
        for p in (0.0, 0.25, 0.5, 0.75, 0.9):
            for k2, _, q2 in curve(fd, p):
                if abs(k2 - k) < 1e-9:
                    spread = max(spread, abs(q2 - q))
    check("jammed branch independent of p (largest difference of q from the p = 1 curve, k >= 0.7)", "0", spread, spread <= 1e-3, "<= 0.001")

    normal = rows(os.path.join(out, "normal", "fundamental.csv"))
    # The optimal time gap is the one at the critical density k_c, where the
    # free-flow branch carries its largest flow.
    k_c, gt_opt = max(
        ((fnum(r["flow"]), fnum(r["density"]), fnum(r["median_time_gap"])) for r in normal),
        default=(math.nan, math.nan, math.nan),
    )[1:]
    check(f"median time gap at the critical density k_c = {k_c:.3f}, normal conditions", "about 1.2 s",
          gt_opt, 1.0 <= gt_opt <= 1.5, "1.0 .. 1.5 s")
    for k, region, expected in (("0.25", "I", "2"), ("0.5", "III", "1"), ("0.8", "IV", "0")):
        path = os.path.join(out, "limiting", f"k{k}", "hist_space_gap.csv")
        mode = modal_class(path) if os.path.exists(path) else "missing"
        check(f"space-gap plateau in region ({region}), k = {k}", f"{expected} cells", mode,
              str(mode).strip() == expected, "exact")

    failed = [c for c in checks if not c[4]]
    md = []
    md.append("# The seed paper, reproduced from recordings\n")
    md.append(
        "Maerivoet & De Moor, *Non-concave fundamental diagrams and phase transitions in a "
        "stochastic traffic cellular automaton*. Every figure below was made by `tca` from "
        "`.mcap` recordings (`tools/reproduce-paper"
        + (" --quick" if a.quick else "")
        + f"`, {a.elapsed} s on this machine).\n"
    )
    md.append(f"**{len(checks) - len(failed)} of {len(checks)} checks pass.**\n")
    md.append("| quantity | paper | ours | tolerance | verdict |\n|---|---|---|---|---|")
    for name, paper, ours, tol, ok in checks:
        md.append(f"| {name} | {paper} | {ours} | {tol} | {'pass' if ok else 'FAIL'} |")
    figures = [
        ("Speeds under normal conditions (p0 = 0.5, p = 0.01) as a function of k", "normal/heatmap_speed.png"),
        ("Speed cross section at k = 0.1325", "normal/cross-section-k0.1325/hist_speed.png"),
        ("Speed cross section at k = 0.4000", "normal/cross-section-k0.4000/hist_speed.png"),
        ("Space gaps under normal conditions", "normal/heatmap_space_gap.png"),
        ("Time gaps under normal conditions", "normal/heatmap_time_gap.png"),
        ("Space-time diagram, p ramped from 0 to 1 over 580 s (p0 = 0, k = 0.1667)", "spacetime/ramp/spacetime.png"),
        ("(k, q) fundamental diagrams, p0 = 0, p = 0 .. 1", "fundamental/fundamental_kq.png"),
        ("Speeds for p0 = 0, p = 1", "limiting/heatmap_speed.png"),
        ("Space gaps for p0 = 0, p = 1", "limiting/heatmap_space_gap.png"),
        ("Time gaps for p0 = 0, p = 1", "limiting/heatmap_time_gap.png"),
        ("Region (I), k = 0.2", "spacetime/region-N60/spacetime.png"),
        ("Region (II), k = 1/3 + 1/K", "spacetime/region-N101/spacetime.png"),
        ("Region (III), k = 0.4 + 1/K", "spacetime/region-N121/spacetime.png"),
        ("Region (IV), k = 2/3 + 1/K", "spacetime/region-N201/spacetime.png"),
    ]
    md.append("\n## Figures\n")
    for title, path in figures:
        present = os.path.exists(os.path.join(out, path))
        md.append(f"### {title}\n\n" + (f"![{title}]({path})\n" if present else f"*missing: {path}*\n"))
        if not present:
            failed.append((title, "", "", "", False))
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    with open(os.path.join(out, "checks.json"), "w") as f:
        json.dump([dict(zip(("quantity", "paper", "ours", "tolerance", "pass"), c)) for c in checks], f, indent=1)
    for name, paper, ours, tol, ok in checks:
        print(f"{'pass' if ok else 'FAIL'}  {name}: paper {paper}, ours {ours} ({tol})")
    print(f"report: {os.path.join(out, 'report.md')}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
