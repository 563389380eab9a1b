#!/usr/bin/env bash
# Map scale benchmark: open time, peak resident memory and per-frame time of the default
# pipeline from one map tile to mosaics of 400 km² at 1 m and 0.5 m.
#
#   scripts/map_scale_bench.sh [WORK_DIR]        (default /tmp/orthonav-map-scale)
#   KEEP=1 scripts/map_scale_bench.sh            keep the generated mosaics afterwards
#   RESOLUTIONS=1 BUILD_ONLY=1 KEEP=1 scripts/map_scale_bench.sh   only build the 1 m set
#
# The mosaics are built as real ones are: each shared NAIP year (5 m) resampled (bilinear, so
# more pixels but no finer detail) to 1 m and to 0.5 m by gdal_translate as a tiled (512 px),
# deflate-compressed GeoTIFF; 24 copies of them, the three years in turn, relabelled side by
# side on a 6 × 4 grid (gdal_edit.py moves each copy's corner), and a VRT over them by
# gdalbuildvrt. The frames are rendered from a second VRT over the same files in which every
# grid cell reads the next tile (another year). Needs gdal-bin and python3-gdal
# (apt-get install gdal-bin python3-gdal). Disk: about 4 GB while it runs; removed at the end.
# Prints one JSON line per run (vision/examples/map_scale.rs).
set -euo pipefail

cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data/naip}
WORK=${1:-/tmp/orthonav-map-scale}
N=${N:-50}
AGL=${AGL:-600}
YEARS=(20160816 20180716 20200831)
COLS=6
ROWS=4
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target}
BIN=$CARGO_TARGET_DIR/release/examples/map_scale

command -v gdal_translate >/dev/null || { echo "gdal_translate not found (apt-get install gdal-bin python3-gdal)" >&2; exit 2; }
cargo build --release -q -p orthonav-vision --example map_scale

mkdir -p "$WORK"
cleanup() { [ "${KEEP:-0}" = 1 ] || rm -rf "$WORK"; }
trap cleanup EXIT

# The tile's size and corner (all years share the grid).
read -r W H ULX ULY <<<"$(/usr/bin/python3 - "$SHARED/m_4709963_se_14_1_${YEARS[0]}.tif" <<'EOF'
import sys
from osgeo import gdal
d = gdal.Open(sys.argv[1])
g = d.GetGeoTransform()
print(d.RasterXSize * g[1], d.RasterYSize * -g[5], g[0], g[3])
EOF
)"

build() { # RES: the years resampled, 24 relabelled copies, the two VRTs
  local res=$1 d=$WORK/r$1
  mkdir -p "$d/tiles"
  for y in "${YEARS[@]}"; do
    [ -f "$d/year_$y.tif" ] || gdal_translate -q -tr "$res" "$res" -r bilinear -co TILED=YES -co BLOCKXSIZE=512 \
      -co BLOCKYSIZE=512 -co COMPRESS=DEFLATE "$SHARED/m_4709963_se_14_1_$y.tif" "$d/year_$y.tif"
  done
  # The years differ by a few rows: crop them to the smallest height, so that every cell of
  # the frames' VRT can read another year's tile.
  local minh=999999 w h f
  for f in "$d"/year_*.tif; do
    h=$(gdalinfo "$f" | sed -n 's/^Size is [0-9]*, \([0-9]*\)/\1/p'); [ "$h" -lt "$minh" ] && minh=$h
  done
  for f in "$d"/year_*.tif; do
    h=$(gdalinfo "$f" | sed -n 's/^Size is [0-9]*, \([0-9]*\)/\1/p'); w=$(gdalinfo "$f" | sed -n 's/^Size is \([0-9]*\),.*/\1/p')
    if [ "$h" -gt "$minh" ]; then
      gdal_translate -q -srcwin 0 0 "$w" "$minh" -co TILED=YES -co BLOCKXSIZE=512 -co BLOCKYSIZE=512 \
        -co COMPRESS=DEFLATE "$f" "$f.crop.tif" && mv "$f.crop.tif" "$f"
    fi
  done
  [ -f "$d/cog_${YEARS[1]}.tif" ] || gdal_translate -q -of COG -co COMPRESS=DEFLATE "$d/year_${YEARS[1]}.tif" "$d/cog_${YEARS[1]}.tif"
  local k=0
  for ((r = 0; r < ROWS; r++)); do
    for ((c = 0; c < COLS; c++)); do
      local t; t=$(printf "%s/tiles/t_%02d.tif" "$d" $k)
      cp "$d/year_${YEARS[$((k % 3))]}.tif" "$t"
      /usr/bin/python3 - "$t" "$ULX" "$ULY" "$W" "$H" $c $r <<'EOF'
import sys
from osgeo import gdal
t, ulx, uly, w, h, c, r = sys.argv[1], *map(float, sys.argv[2:6]), int(sys.argv[6]), int(sys.argv[7])
d = gdal.Open(t, gdal.GA_Update)
g = list(d.GetGeoTransform())
g[0], g[3] = ulx + c * w, uly - r * h
d.SetGeoTransform(g)
d = None
EOF
      k=$((k + 1))
    done
  done
  # 2 × 2 (the first two tiles of the first two rows) and the whole 6 × 4 grid.
  gdalbuildvrt -q "$d/nav_4.vrt" "$d/tiles/t_00.tif" "$d/tiles/t_01.tif" "$d/tiles/t_06.tif" "$d/tiles/t_07.tif"
  gdalbuildvrt -q "$d/nav_24.vrt" "$d"/tiles/t_*.tif
  # Frames: every cell reads the next tile's file (the next year), same rectangles.
  for v in 4 24; do
    /usr/bin/python3 - "$d/nav_$v.vrt" "$d/frames_$v.vrt" <<'EOF'
import re, sys
text = open(sys.argv[1]).read()
names = sorted(set(re.findall(r"tiles/t_(\d\d)\.tif", text)))
nxt = {n: names[(i + 1) % len(names)] for i, n in enumerate(names)}
open(sys.argv[2], "w").write(re.sub(r"tiles/t_(\d\d)\.tif", lambda m: f"tiles/t_{nxt[m.group(1)]}.tif", text))
EOF
  done
  du -sh "$d" >&2
}

run() { echo "$("$BIN" --n "$N" --agl "$AGL" "$@")"; }

for res in ${RESOLUTIONS:-1 0.5}; do
  build $res
  d=$WORK/r$res
  [ "${BUILD_ONLY:-0}" = 1 ] && continue
  tile=(--map "$d/year_${YEARS[1]}.tif" --frames "$d/year_${YEARS[2]}.tif")
  echo "# $res m: one tile (tiled GeoTIFF), the same as a COG, 2 × 2 tiles, 6 × 4 tiles" >&2
  for frames in "" --track; do
    run "${tile[@]}" $frames
    run --map "$d/nav_4.vrt" --frames "$d/frames_4.vrt" $frames
    run --map "$d/nav_24.vrt" --frames "$d/frames_24.vrt" $frames
  done
  run --map "$d/cog_${YEARS[1]}.tif" --frames "$d/year_${YEARS[2]}.tif"
  echo "# $res m: the whole-map design on one tile" >&2
  run "${tile[@]}" --whole
  run "${tile[@]}" --whole --track
  [ "${KEEP:-0}" = 1 ] || rm -rf "$d"
done
[ "${BUILD_ONLY:-0}" = 1 ] && exit 0
echo "# 5 m: the shared tile itself (held whole under the default budget)" >&2
run --map "$SHARED/m_4709963_se_14_1_${YEARS[1]}.tif" --frames "$SHARED/m_4709963_se_14_1_${YEARS[2]}.tif"
run --map "$SHARED/m_4709963_se_14_1_${YEARS[1]}.tif" --frames "$SHARED/m_4709963_se_14_1_${YEARS[2]}.tif" --track
