#!/usr/bin/env python3
"""How long camera fixes err alike: the autocorrelation of fix errors against the lag between
their exposures, from replays of simulated logs.

    python3 scripts/fix_error_correlation.py [--max-lag S] [--bin S] [--json] NAV.mcap...

Every matched fix (fused or not) is put against the truth as `fix_errors.py` does. For each
flight and axis (north, east), the error's autocorrelation at lag L is the mean of e(t)·e(t+L)
over the pairs of fixes that far apart (in bins of `--bin` seconds), over the error's mean
square: the bias a flight's fixes share is kept, since the filter sees it as a correlated error.
The flights are pooled pair by pair. The integral time scale τ = ∫ρ dL, taken up to the first
lag where ρ falls below zero, is what `vision.fix_error_correlation_s` stands for: over a long
run, one independent fix per 2τ. Needs the `mcap` package (pip).
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fix_errors import fix_rows  # noqa: E402


def autocorrelation(flights, axis, max_lag_s, bin_s):
    """Pooled ρ per lag bin (bin centre, ρ, pairs) over the flights' fixes of one axis."""
    nbins = int(math.ceil(max_lag_s / bin_s))
    num = [0.0] * (nbins + 1)
    pairs = [0] * (nbins + 1)
    ms, n = 0.0, 0
    for rows in flights:
        t = [r["t"] for r in rows]
        e = [r[axis] for r in rows]
        for i in range(len(rows)):
            ms += e[i] * e[i]
            n += 1
            j = i
            while j < len(rows) and t[j] - t[i] <= max_lag_s + 0.5 * bin_s:
                k = int(round((t[j] - t[i]) / bin_s))
                if k <= nbins:
                    num[k] += e[i] * e[j]
                    pairs[k] += 1
                j += 1
    if n == 0 or ms == 0.0:
        return []
    ms /= n
    return [(k * bin_s, num[k] / pairs[k] / ms, pairs[k]) for k in range(nbins + 1) if pairs[k] > 0]


def integral_scale(rho, bin_s):
    """∫ρ dL from lag 0 to the first negative ρ (trapezoids over the bins that have pairs)."""
    tau, prev = 0.0, None
    for lag, r, _ in rho:
        if r < 0.0:
            break
        if prev is not None:
            tau += 0.5 * (prev[1] + r) * (lag - prev[0])
        prev = (lag, r)
    return tau


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap", nargs="+", metavar="NAV.mcap")
    ap.add_argument("--max-lag", type=float, default=30.0, metavar="S", help="longest lag (s), default 30")
    ap.add_argument("--bin", type=float, default=0.2, metavar="S", help="lag bin (s), default 0.2: the camera period")
    ap.add_argument("--json", action="store_true", help="one JSON object: ρ per lag and τ per axis")
    a = ap.parse_args()
    flights = [fix_rows(p) for p in a.mcap]
    flights = [f for f in flights if f]
    if not flights:
        sys.exit("no matched fix in the given files")
    out = dict(files=a.mcap, fixes=sum(len(f) for f in flights))
    for axis, name in (("en", "north"), ("ee", "east")):
        rho = autocorrelation(flights, axis, a.max_lag, a.bin)
        out[name] = dict(
            tau_s=integral_scale(rho, a.bin),
            rms_m=math.sqrt(sum(r[axis] ** 2 for f in flights for r in f) / out["fixes"]),
            rho=[dict(lag_s=round(l, 3), rho=round(r, 4), pairs=p) for l, r, p in rho],
        )
    if a.json:
        print(json.dumps(out))
        return
    print(f"{len(flights)} flights, {out['fixes']} matched fixes")
    marks = [0.2, 0.5, 1, 2, 5, 10, 20, 30]
    for name in ("north", "east"):
        o = out[name]
        by_lag = {r["lag_s"]: r["rho"] for r in o["rho"]}
        shown = "  ".join(f"ρ({m:g} s) {by_lag[round(m, 3)]:+.2f}" for m in marks if round(m, 3) in by_lag)
        print(f"{name}: RMS {o['rms_m']:.2f} m, integral time scale τ {o['tau_s']:.2f} s; {shown}")


if __name__ == "__main__":
    main()
