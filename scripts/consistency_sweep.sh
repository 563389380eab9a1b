#!/usr/bin/env bash
# Filter consistency over many flights: each case is data/default.toml with a few fields changed,
# simulated with seeds 1..N and replayed GPS-denied. One flight's NEES rests on few independent
# samples (its errors are slow, and the baro datum's error is a single draw per flight), so the
# consistency of a case is read over its seeds: the mean over flights of each flight's mean
# position NEES (3 DOF; 3 for a consistent filter), its median and range, the fraction of all
# epochs inside the χ²(3) 95 % bound (0.95 for a consistent filter), and the same means for the
# horizontal (2 DOF) and vertical (1 DOF) parts.
#
#   scripts/consistency_sweep.sh [N]      (N seeds per case, default 16; about 7 minutes on 2 cores)
#
# SAME_GROUND=1 flies every seed over the map's centre instead (the scenario's own place).
# OUT defaults to out/consistency_sweep; the per-flight reports stay there as SEED_CASE.json.
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-16}
OUT=${OUT:-out/consistency_sweep}
mkdir -p "$OUT"
cargo build --release --quiet
data=$(realpath data)

# The cases: name, then sed expressions on data/default.toml.
cases=(
    "default"
    "speed_40m_s|s/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/"
    "racetrack_40m_s|s/^pattern = .*/pattern = \"racetrack\"/;s/^ground_speed_m_s = .*/ground_speed_m_s = 40.0/"
)

# One flight: CASE_SPEC SEED. The pattern's centre moves with the seed, up to 500 m east and
# 600 m north of the map's centre (the camera's view stays on the map), so that the flights see
# different ground: the two years' misregistration along a track is the same on every flight
# over it, and flights over one track would measure that track rather than the filter.
flight() {
    set -euo pipefail
    local spec=$1 seed=$2 name=${1%%|*} edits=
    [[ $spec == *"|"* ]] && edits=${spec#*|}
    local base="$OUT/${seed}_$name" east north
    read -r east north < <(awk -v s="$seed" -v e0="$map_center_east_m" -v n0="$map_center_north_m" \
        -v k="$spread" 'BEGIN { srand(s); printf "%.1f %.1f\n", e0 + k * 1000 * (rand() - 0.5), n0 + k * 1200 * (rand() - 0.5) }')
    sed -e "s|^camera_map = \"\(.*\)\"|camera_map = \"$data/\1\"|" \
        -e "s|^nav_map = \"\(.*\)\"|nav_map = \"$data/\1\"|" \
        -e "s/^seed = .*/seed = $seed/" -e "$edits" \
        -e "s/^\[flight\]/[flight]\ncenter_east_m = $east\ncenter_north_m = $north/" \
        data/default.toml >"$base.toml"
    target/release/orthonav simulate "$base.toml" -o "$base.mcap" >/dev/null ||
        { echo "$base.toml: simulation failed" >&2; return 1; }
    target/release/orthonav replay "$base.mcap" --json --out "$base" >"$base.json" 2>/dev/null
    rm -f "$base.mcap"
}
# The camera map's centre (UTM 14N, m), from its georeference.
read -r map_center_east_m map_center_north_m < <(target/release/orthonav info data/naip_2020.tif |
    awk '/centre/ { print $2, $3 }')
export -f flight
spread=1
[[ ${SAME_GROUND:-0} == 1 ]] && spread=0
export OUT data map_center_east_m map_center_north_m spread

for c in "${cases[@]}"; do
    for s in $(seq 1 "$N"); do printf '%s\t%s\n' "$c" "$s"; done
done | xargs -P 2 -d '\n' -n 1 bash -c 'IFS=$'"'"'\t'"'"' read -r spec seed <<<"$0"; flight "$spec" "$seed"'

echo "| case | flights | NEES mean over flights | per flight: median [range] | epochs within 95 % | north-east (2 DOF): mean, within 95 % | down (1 DOF): mean, within 95 % | RMS median [range] (m) |"
echo "|---|---|---|---|---|---|---|---|"
for c in "${cases[@]}"; do
    name=${c%%|*}
    jq -s -r --arg n "$name" '
        def r2: . * 100 | round / 100;
        def mean: add / length | r2;
        def med: sort | if length % 2 == 1 then .[length / 2 | floor]
                 else (.[length / 2 - 1] + .[length / 2]) / 2 end;
        [.[].nees.mean] as $m | [.[].horizontal_error_m.rms] as $r
        | "| \($n) | \(length) | \($m | mean) | \($m | med | r2) [\($m | min | r2)–\($m | max | r2)] | \([.[].nees.frac_within_95] | mean) | \([.[].nees.horizontal.mean] | mean), \([.[].nees.horizontal.frac_within_95] | mean) | \([.[].nees.vertical.mean] | mean), \([.[].nees.vertical.frac_within_95] | mean) | \($r | med | r2) [\($r | min | r2)–\($r | max | r2)] |"
    ' "$OUT"/*_"$name".json
done
