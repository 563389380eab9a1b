#!/usr/bin/env python3
"""Tabulates the camera fixes of a replay against the simulated truth.

Reads the `fix against the truth` events that `orthonav replay` writes to stderr with
`RUST_LOG=orthonav::fix_trace=debug` (src/service/ins/fix_trace.rs) and prints, per kind of fix
(single frame / sequence) and per track shape (straight / turning), the RMS and maximum of:
the fix's error against the newest exposure's truth, the same error normalised by its claimed
sigma, the filter's relative error between the exposures (newest minus their mean, newest minus
oldest), the part of it a constant velocity error explains (velocity error x mean time back),
and the matcher's own error (the fix against the frames' mean truth).

    RUST_LOG=orthonav::fix_trace=debug orthonav replay LOG --config C.toml -o out 2> trace.log
    python3 scripts/fix_trace.py trace.log [--after-s T] [--turn-deg 15]
"""

import argparse
import math
import re
import sys

FIELD = re.compile(r"(\w+)=(\S+)")
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def parse(path):
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if "fix against the truth" not in line:
                continue
            row = {}
            for k, v in FIELD.findall(ANSI.sub("", line)):
                if v in ("true", "false"):
                    row[k] = v == "true"
                else:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        row[k] = v
            rows.append(row)
    return rows


def norm(r, a):
    return math.hypot(r[a + "_n"], r[a + "_e"])


def rms(xs):
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else float("nan")


def corr(xs, ys):
    n = len(xs)
    if n < 3:
        return float("nan")
    mx, my = sum(xs) / n, sum(ys) / n
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    return sxy / math.sqrt(sxx * syy) if sxx > 0 and syy > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--after-s", type=float, default=0.0, help="only fixes exposed after this")
    ap.add_argument("--turn-deg", type=float, default=15.0, help="turning: heading change over the span above this")
    ap.add_argument("--fused-only", action="store_true")
    a = ap.parse_args()
    rows = [r for r in parse(a.trace) if r.get("t_s", 0.0) >= a.after_s]
    if a.fused_only:
        rows = [r for r in rows if r.get("fused")]
    if not rows:
        sys.exit(f"{a.trace}: no fix events (RUST_LOG=orthonav::fix_trace=debug?)")
    cols = [
        "fixes", "fused", "span s", "fix err RMS/max m", "fix err / σ RMS", "within 2σ",
        "rel newest−mean RMS m", "rel newest−oldest RMS m", "δv·mean Δt RMS m", "corr(rel, δv·Δt)",
        "matcher err RMS m", "σ claimed median m", "|δv| RMS m/s", "σv median m/s", "yaw err RMS °",
    ]
    print("| kind | track | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for kind, pick in (("single", lambda r: r["frames"] == 1), ("sequence", lambda r: r["frames"] > 1)):
        for shape, sel in (
            ("all", lambda r: True),
            ("straight", lambda r: abs(r["turn_deg"]) < a.turn_deg),
            ("turning", lambda r: abs(r["turn_deg"]) >= a.turn_deg),
        ):
            rs = [r for r in rows if pick(r) and sel(r)]
            if not rs:
                continue
            fe = [norm(r, "fix_err") for r in rs]
            fz = []
            for r in rs:
                fz.append(math.hypot(r["fix_err_n"] / r["sigma_n"], r["fix_err_e"] / r["sigma_e"]))
            within = sum(1 for z in fz if z < 2.0) / len(fz)
            rel = [norm(r, "rel_mean") for r in rs]
            relo = [norm(r, "rel_oldest") for r in rs]
            lag = [norm(r, "lag_pred") for r in rs]
            relc = [r["rel_mean_n"] for r in rs] + [r["rel_mean_e"] for r in rs]
            lagc = [r["lag_pred_n"] for r in rs] + [r["lag_pred_e"] for r in rs]
            ce = [norm(r, "content_err") for r in rs]
            sig = sorted(math.hypot(r["sigma_n"], r["sigma_e"]) / math.sqrt(2) for r in rs)
            dv = [norm(r, "dv") for r in rs]
            sv = sorted(math.hypot(r["sigma_v_n"], r["sigma_v_e"]) / math.sqrt(2) for r in rs)
            yaw = [r["yaw_err_deg"] for r in rs]
            span = sum(r["span_s"] for r in rs) / len(rs)
            cells = [
                f"{len(rs)}", f"{sum(1 for r in rs if r['fused'])}", f"{span:.1f}",
                f"{rms(fe):.2f} / {max(fe):.2f}", f"{rms(fz):.2f}", f"{within:.2f}",
                f"{rms(rel):.2f}", f"{rms(relo):.2f}", f"{rms(lag):.2f}", f"{corr(relc, lagc):.2f}",
                f"{rms(ce):.2f}", f"{sig[len(sig) // 2]:.2f}", f"{rms(dv):.3f}",
                f"{sv[len(sv) // 2]:.3f}", f"{rms(yaw):.2f}",
            ]
            print(f"| {kind} | {shape} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
