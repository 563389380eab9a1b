#!/usr/bin/env bash
# Flights beyond the default: every pair of NAIP years as camera and navigation map, other
# heights, speeds, patterns and a longer flight. Each case is data/default.toml with a few fields
# changed, simulated and replayed GPS-denied; one line per case: horizontal RMS / max / final
# error (m), fixes fused of frames, NEES mean and the fraction within its 95 % bound, for the
# position (3 DOF) and its horizontal part (2 DOF).
#
#   scripts/flight_sweep.sh            (about 4 minutes on 2 cores; outputs in OUT)
#
# DATA (default ../shared/data/naip) holds the NAIP years; OUT defaults to out/flight_sweep.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=$(realpath "${DATA:-../shared/data/naip}")
OUT=${OUT:-out/flight_sweep}
mkdir -p "$OUT"
cargo build --release --quiet
B=target/release/orthonav
tile=m_4709963_se_14_1
# case CAMERA_YEAR MAP_YEAR NAME [sed expressions on data/default.toml]
case_() {
    local cam=$1 map=$2 name=$3
    shift 3
    sed -e "s|^camera_map = .*|camera_map = \"$DATA/${tile}_$cam.tif\"|" \
        -e "s|^nav_map = .*|nav_map = \"$DATA/${tile}_$map.tif\"|" "$@" data/default.toml >"$OUT/$name.toml"
    $B simulate "$OUT/$name.toml" -o "$OUT/$name.mcap" >/dev/null
    $B replay "$OUT/$name.mcap" --json --out "$OUT/$name" >"$OUT/$name.json" 2>/dev/null
    jq -r --arg n "$name" '"| \($n) | \(.horizontal_error_m.rms*100|round/100) / \(.horizontal_error_m.max*100|round/100) / \(.horizontal_error_m.final*100|round/100) | \(.fixes.accepted) of \(.fixes.frames) | \(.nees.mean*100|round/100), \(.nees.frac_within_95*100|round/100) | \(.nees.horizontal.mean*100|round/100), \(.nees.horizontal.frac_within_95*100|round/100) |"' "$OUT/$name.json"
    rm -f "$OUT/$name.mcap"
}
echo "| case | RMS / max / final (m) | fixes fused | NEES mean, within 95 % | north-east NEES (2 DOF) mean, within 95 % |"
echo "|---|---|---|---|---|"
case_ 20200831 20180716 default
for pair in "20160816 20180716" "20200831 20160816" "20160816 20200831" "20180716 20200831" "20180716 20160816"; do
    set -- $pair
    case_ "$1" "$2" "camera_${1:0:4}_map_${2:0:4}"
done
case_ 20200831 20180716 agl_200m -e 's/^height_agl_m = .*/height_agl_m = 200.0/' -e 's/^leg_length_m = .*/leg_length_m = 800.0/'
case_ 20200831 20180716 agl_450m -e 's/^height_agl_m = .*/height_agl_m = 450.0/'
case_ 20200831 20180716 agl_900m -e 's/^height_agl_m = .*/height_agl_m = 900.0/'
case_ 20200831 20180716 speed_40m_s -e 's/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/'
for seed in 1 2 3 4; do
    case_ 20200831 20180716 "speed_40m_s_seed$seed" -e 's/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/' \
        -e "s/^seed = .*/seed = $seed/"
done
case_ 20200831 20180716 racetrack -e 's/^pattern = .*/pattern = "racetrack"/'
case_ 20200831 20180716 racetrack_40m_s -e 's/^pattern = .*/pattern = "racetrack"/' -e 's/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/'
case_ 20200831 20180716 racetrack_40m_s_2km_legs -e 's/^pattern = .*/pattern = "racetrack"/' -e 's/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/' -e 's/^leg_length_m = .*/leg_length_m = 2000.0/'
case_ 20200831 20180716 lawnmower -e 's/^pattern = .*/pattern = "lawnmower"/'
case_ 20200831 20180716 600s_seed7 -e 's/^duration_s = .*/duration_s = 600.0/' -e 's/^seed = .*/seed = 7/'
