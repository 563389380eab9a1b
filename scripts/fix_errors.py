#!/usr/bin/env python3
"""Camera fixes against the truth, from a replay's nav.mcap of a simulated log.

    python3 scripts/fix_errors.py [--denied-after S] [--csv OUT.csv] [--json] NAV.mcap...

For every matched fix (`/nav/fix`: local north/east, 1-sigma, exposure time) the truth at the
exposure (`/truth/location`, interpolated) is put in the same local frame through the nearest
published state (`/nav/state` carries both its geodetic and its local position; the few metres
between them are converted with the ellipsoid's radii of curvature). Prints, before and after
GPS denial: the fixes' mean error north/east (a bias), their scatter about it, the error along
and across the track, the median 1-sigma the fixes were given, and the mean of the squared
normalised error (2 for fixes whose sigma is right). The denial time is the replay's
`gps_denied_after_s` from the report.json beside the nav.mcap, unless given. Needs the `mcap`
package (pip).
"""
import argparse
import bisect
import json
import math
import os
import statistics as stats
import sys

from mcap.reader import make_reader

A_WGS84 = 6378137.0
E2_WGS84 = 6.69437999014e-3


def radii_m(lat_rad):
    """Meridian and prime-vertical radii of curvature (m) at a latitude."""
    w = 1.0 - E2_WGS84 * math.sin(lat_rad) ** 2
    return A_WGS84 * (1.0 - E2_WGS84) / w**1.5, A_WGS84 / math.sqrt(w)


def stamp_s(d):
    return d["timestamp"]["sec"] + d["timestamp"]["nsec"] * 1e-9


def read(path):
    truth, states, fixes = [], [], []
    with open(path, "rb") as f:
        topics = ["/truth/location", "/nav/state", "/nav/fix"]
        for _, ch, msg in make_reader(f).iter_messages(topics=topics):
            d = json.loads(msg.data)
            if ch.topic == "/truth/location":
                truth.append((stamp_s(d), d["latitude"], d["longitude"], d["vel_ned_m_s"]))
            elif ch.topic == "/nav/state":
                states.append((stamp_s(d), d["lat_deg"], d["lon_deg"], d["pos_ned_m"]))
            else:
                fixes.append(d)
    if not truth:
        sys.exit(f"{path}: no /truth/location (a replay of a simulated log has it)")
    return truth, states, fixes


class Series:
    def __init__(self, rows):
        self.rows = rows
        self.t = [r[0] for r in rows]

    def around(self, t):
        i = min(max(bisect.bisect_left(self.t, t), 1), len(self.t) - 1)
        a, b = self.rows[i - 1], self.rows[i]
        w = 0.0 if b[0] == a[0] else min(max((t - a[0]) / (b[0] - a[0]), 0.0), 1.0)
        return a, b, w

    def nearest(self, t):
        i = min(max(bisect.bisect_left(self.t, t), 1), len(self.t) - 1)
        return self.rows[i] if abs(self.t[i] - t) < abs(self.t[i - 1] - t) else self.rows[i - 1]


def fix_rows(path):
    truth, states, fixes = read(path)
    tr, st = Series(truth), Series(states)
    rows = []
    for d in fixes:
        if not d["matched"] or d["north_east_m"] is None:
            continue
        t = d["exposure"] * 1e-9
        a, b, w = tr.around(t)
        lat = a[1] + w * (b[1] - a[1])
        lon = a[2] + w * (b[2] - a[2])
        vn = a[3][0] + w * (b[3][0] - a[3][0])
        ve = a[3][1] + w * (b[3][1] - a[3][1])
        s = st.nearest(t)
        rm, rn = radii_m(math.radians(s[1]))
        tn = s[3][0] + math.radians(lat - s[1]) * rm
        te = s[3][1] + math.radians(lon - s[2]) * rn * math.cos(math.radians(s[1]))
        fn, fe = d["north_east_m"]
        sn, se = d["sigma_north_east_m"]
        rows.append(dict(t=t, en=fn - tn, ee=fe - te, sn=sn, se=se, vn=vn, ve=ve, fused=d["fused"]))
    return rows


def summary(rows):
    en = [r["en"] for r in rows]
    ee = [r["ee"] for r in rows]
    along, cross = [], []
    for r in rows:
        sp = math.hypot(r["vn"], r["ve"]) or 1.0
        un, ue = r["vn"] / sp, r["ve"] / sp
        along.append(r["en"] * un + r["ee"] * ue)
        cross.append(-r["en"] * ue + r["ee"] * un)
    z2 = [(r["en"] / r["sn"]) ** 2 + (r["ee"] / r["se"]) ** 2 for r in rows]
    sd = lambda x: stats.pstdev(x) if len(x) > 1 else 0.0
    return dict(
        fixes=len(rows),
        fused=sum(r["fused"] for r in rows),
        mean_north_m=stats.fmean(en),
        mean_east_m=stats.fmean(ee),
        sd_north_m=sd(en),
        sd_east_m=sd(ee),
        rms_horizontal_m=math.sqrt(stats.fmean([a * a + b * b for a, b in zip(en, ee)])),
        mean_along_m=stats.fmean(along),
        sd_along_m=sd(along),
        mean_across_m=stats.fmean(cross),
        sd_across_m=sd(cross),
        median_sigma_north_m=stats.median(r["sn"] for r in rows),
        median_sigma_east_m=stats.median(r["se"] for r in rows),
        mean_z2=stats.fmean(z2),
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap", nargs="+", metavar="NAV.mcap")
    ap.add_argument("--denied-after", type=float, metavar="S", help="GPS denial time (s); default: report.json's")
    ap.add_argument("--csv", metavar="OUT.csv", help="write every fix's error (of the first file)")
    ap.add_argument("--json", action="store_true", help="one JSON object per file and phase")
    a = ap.parse_args()
    for i, path in enumerate(a.mcap):
        rows = fix_rows(path)
        denied = a.denied_after
        if denied is None:
            report = os.path.join(os.path.dirname(path), "report.json")
            try:
                with open(report) as f:
                    denied = json.load(f)["gps_denied_after_s"]
            except (OSError, KeyError, ValueError):
                sys.exit(f"{path}: no report.json beside it with gps_denied_after_s: give --denied-after")
        if a.csv and i == 0:
            with open(a.csv, "w") as f:
                f.write("exposure_s,error_north_m,error_east_m,sigma_north_m,sigma_east_m,fused\n")
                for r in rows:
                    f.write(f"{r['t']:.3f},{r['en']:.4f},{r['ee']:.4f},{r['sn']:.4f},{r['se']:.4f},{int(r['fused'])}\n")
        for phase, sel in (("before_denial", lambda r: r["t"] < denied), ("after_denial", lambda r: r["t"] >= denied)):
            part = [r for r in rows if sel(r)]
            if not part:
                continue
            s = summary(part)
            if a.json:
                print(json.dumps(dict(file=path, phase=phase, **s)))
                continue
            print(
                f"{path} {phase}: {s['fixes']} matched, {s['fused']} fused; mean error N {s['mean_north_m']:+.2f} "
                f"E {s['mean_east_m']:+.2f} m, scatter N {s['sd_north_m']:.2f} E {s['sd_east_m']:.2f} m; "
                f"along {s['mean_along_m']:+.2f} ± {s['sd_along_m']:.2f}, across {s['mean_across_m']:+.2f} ± "
                f"{s['sd_across_m']:.2f} m; RMS {s['rms_horizontal_m']:.2f} m; sigma N {s['median_sigma_north_m']:.2f} "
                f"E {s['median_sigma_east_m']:.2f} m; mean z² {s['mean_z2']:.2f} (2 if right)"
            )


if __name__ == "__main__":
    main()
