#!/usr/bin/env python3
"""Writes the tiny GeoTIFF seeds of the `geotiff` fuzz target (standard library only).

Little-endian baseline TIFF, one strip, uncompressed, with the georeference tags orthonav reads:
ModelPixelScale + ModelTiepoint or ModelTransformation, GeoKeyDirectory, GDAL_NODATA.
Each seed file starts with one byte that the fuzz target uses to pick the gray conversion.
"""
import struct
import sys
from pathlib import Path

SHORT, LONG, ASCII, DOUBLE = 3, 4, 2, 12
SIZE = {SHORT: 2, LONG: 4, ASCII: 1, DOUBLE: 8}
FMT = {SHORT: "H", LONG: "I", DOUBLE: "d"}


def tiff(w, h, bands, pixels, geo_tags):
    tags = {
        256: (LONG, [w]),
        257: (LONG, [h]),
        258: (SHORT, [8] * bands),
        259: (SHORT, [1]),
        262: (SHORT, [1 if bands < 3 else 2]),
        273: (LONG, [0]),  # strip offset, patched below
        277: (SHORT, [bands]),
        278: (LONG, [h]),
        279: (LONG, [len(pixels)]),
        284: (SHORT, [1]),
    }
    if bands == 4:
        tags[338] = (SHORT, [2])
    tags.update(geo_tags)
    n = len(tags)
    ifd_size = 2 + 12 * n + 4
    extra = bytearray()
    data_base = 8 + ifd_size
    entries = []
    for tag in sorted(tags):
        typ, vals = tags[tag]
        raw = vals.encode() + b"\0" if typ == ASCII else b"".join(
            struct.pack("<" + FMT[typ], v) for v in vals
        )
        count = len(raw) // SIZE[typ]
        entries.append([tag, typ, count, raw])
    # Values that do not fit in 4 bytes go after the IFD; the pixels go last.
    for e in entries:
        if len(e[3]) > 4:
            off = data_base + len(extra)
            extra += e[3] + (b"\0" if len(e[3]) % 2 else b"")
            e[3] = struct.pack("<I", off)
    pix_off = data_base + len(extra)
    out = bytearray(b"II*\0" + struct.pack("<I", 8) + struct.pack("<H", n))
    for tag, typ, count, raw in entries:
        if tag == 273:
            raw = struct.pack("<I", pix_off)
        out += struct.pack("<HHI", tag, typ, count) + raw.ljust(4, b"\0")
    out += struct.pack("<I", 0) + extra + pixels
    return bytes(out)


def geokeys(*keys):
    flat = [1, 1, 0, len(keys)]
    for k, v in keys:
        flat += [k, 0, 1, v]
    return (SHORT, flat)


def main(out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gray = bytes((17 * i) % 256 for i in range(4 * 4))
    utm = tiff(4, 4, 1, gray, {
        33550: (DOUBLE, [5.0, 5.0, 0.0]),
        33922: (DOUBLE, [0.0, 0.0, 0.0, 485902.0, 5209248.0, 0.0]),
        34735: geokeys((1024, 1), (1025, 1), (3072, 26914)),
        42113: (ASCII, "0"),
    })
    rgba = bytes((31 * i) % 256 for i in range(3 * 2 * 4))
    geographic = tiff(3, 2, 4, rgba, {
        34264: (DOUBLE, [1e-5, 0, 0, -97.2, 0, -1e-5, 0, 47.0, 0, 0, 0, 0, 0, 0, 0, 1]),
        34735: geokeys((1024, 2), (1025, 2), (2048, 4326)),
    })
    (out / "utm-gray-4x4.tif").write_bytes(b"\0" + utm)
    (out / "geographic-rgba-3x2-nir.tif").write_bytes(b"\1" + geographic)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "fuzz/corpus/geotiff")
