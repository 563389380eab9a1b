#!/usr/bin/env python3
"""Resample a north-up GeoTIFF by an integer factor (bilinear), keeping its georeference.

    python3 scripts/resample_map.py IN.tif OUT.tif FACTOR

Used to make a finer copy of a map (no new detail, only more pixels) for measuring what map
resolution costs in memory and time, e.g. the 5 m NAIP map at 1 m with FACTOR 5. Needs Pillow.
The pixel scale (tag 33550) is divided by FACTOR; the tiepoint and GeoKeys are copied.
"""
import sys

from PIL import Image, TiffImagePlugin


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    src, dst, factor = sys.argv[1], sys.argv[2], int(sys.argv[3])
    if factor < 1:
        sys.exit("FACTOR must be a whole number >= 1")
    im = Image.open(src)
    tags = im.tag_v2
    sx, sy, sz = tags[33550]
    info = TiffImagePlugin.ImageFileDirectory_v2()
    info[33550] = (sx / factor, sy / factor, sz)
    for tag in (33922, 34735, 34736):
        if tag in tags:
            info[tag] = tuple(tags[tag])
    if 34737 in tags:
        info[34737] = tags[34737]
    big = im.resize((im.size[0] * factor, im.size[1] * factor), Image.BILINEAR)
    big.save(dst, tiffinfo=info, compression="tiff_deflate")
    print(f"{dst}: {big.size[0]}x{big.size[1]} px at {sx / factor} m")


if __name__ == "__main__":
    main()
