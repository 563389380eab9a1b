#!/usr/bin/env python3
"""Relabel a north-up GeoTIFF's pixel size, scaling its world about an anchor point.

    python3 scripts/relabel_map.py IN.tif OUT.tif PIXEL_M (--anchor-of REF.tif | --anchor E,N)

A stand-in for a fine map with real structure at every pixel: the 5 m NAIP tile declared
0.5 m is a 467 x 362 m world whose every pixel holds imagery, for the matcher and the filter
at low altitude (a map resampled finer holds no finer detail). Every map point P moves to
A + s (P - A), s = PIXEL_M / the old pixel size, A the anchor (map CRS units): a similarity of
the real ground, so maps of one place relabelled about the same anchor stay registered to each
other as the originals are. Relabel every map of one flight (camera and navigation map, every
year) about the same anchor: `--anchor-of REF.tif` takes REF's upper-left corner. Each year's
own corner is not the same ground (NAIP corners move by a metre or two between years), and 5 m
tiles each scaled about their own corner disagree by (1 - s) times the corners' difference.

Only the pixel scale (tag 33550) and the tiepoint's map coordinates (33922) change; the GeoKeys
are copied, and the pixels are written as they are (deflate). Needs Pillow.
"""
import argparse
import sys

from PIL import Image, TiffImagePlugin


def corner(path):
    """The map coordinates of a GeoTIFF's pixel (0, 0) corner, its pixel scale."""
    tags = Image.open(path).tag_v2
    if 33550 not in tags or 33922 not in tags:
        sys.exit(f"{path}: needs ModelPixelScale (33550) and ModelTiepoint (33922)")
    tie = tuple(tags[33922])
    if len(tie) < 6 or tie[0] != 0 or tie[1] != 0:
        sys.exit(f"{path}: the tiepoint must be at pixel (0, 0), got {tie[:2]}")
    return tie, tuple(tags[33550])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", metavar="IN.tif")
    ap.add_argument("dst", metavar="OUT.tif")
    ap.add_argument("pixel_m", metavar="PIXEL_M", type=float)
    anchor = ap.add_mutually_exclusive_group(required=True)
    anchor.add_argument("--anchor-of", metavar="REF.tif", help="anchor at REF's upper-left corner")
    anchor.add_argument("--anchor", metavar="E,N", help="anchor in map CRS units")
    a = ap.parse_args()
    if not a.pixel_m > 0:
        sys.exit("PIXEL_M must be positive")
    if a.anchor_of:
        ref_tie, _ = corner(a.anchor_of)
        ae, an = ref_tie[3], ref_tie[4]
    else:
        try:
            ae, an = (float(v) for v in a.anchor.split(","))
        except ValueError:
            sys.exit(f"--anchor {a.anchor!r}: expected E,N (two numbers)")
    im = Image.open(a.src)
    tags = im.tag_v2
    tie, (sx, sy, sz) = corner(a.src)
    s = a.pixel_m / sx
    info = TiffImagePlugin.ImageFileDirectory_v2()
    info[33550] = (a.pixel_m, a.pixel_m * sy / sx, sz)
    info[33922] = (0.0, 0.0, tie[2], ae + s * (tie[3] - ae), an + s * (tie[4] - an), tie[5])
    for tag in (34735, 34736):
        if tag in tags:
            info[tag] = tuple(tags[tag])
    if 34737 in tags:
        info[34737] = tags[34737]
    im.save(a.dst, tiffinfo=info, compression="tiff_deflate")
    w, h = im.size
    print(
        f"{a.dst}: {w}x{h} px at {a.pixel_m} m ({w * a.pixel_m:.0f} x {h * a.pixel_m * sy / sx:.0f} m), "
        f"was {sx} m; corner E {info[33922][3]:.3f} N {info[33922][4]:.3f} (anchor E {ae:.3f} N {an:.3f})"
    )


if __name__ == "__main__":
    main()
