#!/usr/bin/env python3
"""Side-by-side timing of orthonav's FFT NCC and OpenCV's cv2.matchTemplate(TM_CCOEFF_NORMED).

Run outside CI:
    pip install opencv-python-headless numpy
    cargo build --release --example ncc_time
    python3 bench/ncc_vs_opencv.py [--naip ../shared/data/naip/m_4709963_se_14_1_20180716.tif]

Both sides get identical float32 inputs: a map window and a template cut from another place of
the same raster (crops of a NAIP year when --naip is given and OpenCV can read it, else seeded
noise smoothed to map-like texture). Sizes are those of the 600 m and 300 m AGL cases of the
thesis camera over a 5 m/px map with a +-100 m search (template ~95x95 / 48x48 px, window
+40 px). One thread on each side. Prints a JSON line per case and the ratio ours/OpenCV.
"""
import argparse, json, os, subprocess, sys, tempfile, time

import numpy as np
import cv2

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "examples", "ncc_time")


def source_raster(naip):
    if naip:
        img = cv2.imread(naip, cv2.IMREAD_UNCHANGED)
        if img is not None:
            if img.ndim == 3:
                img = img[:, :, :3].astype(np.float32) @ np.array([0.114, 0.587, 0.299], np.float32)
            return img.astype(np.float32)
    rng = np.random.default_rng(1)
    return cv2.GaussianBlur(rng.random((723, 934)).astype(np.float32) * 255, (0, 0), 2.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--naip", default=None)
    ap.add_argument("--repeats", type=int, default=200)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    src = source_raster(a.naip)
    out = []
    for (tw, th) in [(95, 95), (48, 48), (92, 68)]:
        ww, wh = tw + 40, th + 40
        win = np.ascontiguousarray(src[100:100 + wh, 120:120 + ww])
        tpl = np.ascontiguousarray(src[120:120 + th, 140:140 + tw])  # true offset (20, 20)
        t = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            ref = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
            t.append((time.perf_counter() - t0) * 1e3)
        cv_ms = float(np.median(t))
        with tempfile.TemporaryDirectory() as d:
            wp, tp, op = (os.path.join(d, n) for n in ("w.f32", "t.f32", "o.f32"))
            win.astype("<f4").tofile(wp)
            tpl.astype("<f4").tofile(tp)
            r = subprocess.run(["taskset", "-c", "0", EXE, wp, str(ww), str(wh), tp, str(tw), str(th),
                                str(a.repeats), op], capture_output=True, text=True, check=True)
            ours = json.loads(r.stdout)
            surf = np.fromfile(op, "<f4").reshape(ours["surface_h"], ours["surface_w"])
        diff = float(np.nanmax(np.abs(np.where(np.isfinite(surf), surf, 0) - ref)))
        row = {"template": [tw, th], "window": [ww, wh], "ours_ms": ours["median_ms"],
               "opencv_ms": cv_ms, "ratio_ours_over_opencv": ours["median_ms"] / cv_ms,
               "max_abs_score_diff": diff,
               "argmax_equal": bool(np.unravel_index(np.argmax(ref), ref.shape)
                                    == np.unravel_index(np.argmax(surf), surf.shape))}
        out.append(row)
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
