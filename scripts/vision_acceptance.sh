#!/usr/bin/env bash
# The vision acceptance grid: the 2018 map against frames rendered from every other NAIP year
# in DATA, at 600 m and 300 m above ground, over several seeds of 100 frames each. Prints one
# markdown table per matcher: success, precision and recall as median [min–max] over the seeds,
# and the precision pooled over all the seeds' accepted fixes (wrong / accepted).
#
#   scripts/vision_acceptance.sh [SEEDS] [MATCHERS] [-- extra vision_eval args]
#
#   SEEDS     default "1 2 3 4 5 6"
#   MATCHERS  default go-tiles6, the default matcher (comma separated, as --matchers)
#   e.g. scripts/vision_acceptance.sh "1 2 3" ncc,go-tiles6 -- --attitude-error gauss
#
# Raw JSON rows and per-frame CSVs (YEAR-AGL-SEED.csv, for examples/trust_curve.rs) go to OUT
# (default out/vision_acceptance). Last, each matcher's cells are held
# against the acceptance of the vision issue (pooled over the seeds): success >= 0.80 at 600 m
# and >= 0.45 at 300 m, precision of accepted fixes >= 0.99, recall >= 0.70 at 600 m.
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${1:-1 2 3 4 5 6}
MATCHERS=${2:-go-tiles6}
shift $(($# > 2 ? 2 : $#))
[[ ${1:-} == -- ]] && shift
DATA=${DATA:-../shared/data/naip}
MAP=${MAP:-$DATA/m_4709963_se_14_1_20180716.tif}
OUT=${OUT:-out/vision_acceptance}
RUN=${RUN:-}   # e.g. RUN="taskset -c 1 nice -n 10"
N=${N:-100}
mkdir -p "$OUT"
$RUN cargo build --release --quiet --example vision_eval
EVAL=target/release/examples/vision_eval
: >"$OUT/rows.jsonl"
for frames in "$DATA"/m_*.tif; do
    [[ $frames == "$MAP" ]] && continue
    year=$(basename "$frames" .tif | grep -o '[0-9]\{8\}$' | cut -c1-4)
    for agl in 600 300; do
        for seed in $SEEDS; do
            $RUN "$EVAL" --map "$MAP" --frames "$frames" --agl "$agl" --n "$N" --seed "$seed" \
                --matchers "$MATCHERS" --json "$OUT/$year-$agl-$seed.json" \
                --csv "$OUT/$year-$agl-$seed.csv" "$@" >/dev/null 2>&1
            jq -c --arg year "$year" --argjson seed "$seed" \
                '.[] | . + {year: $year, seed: $seed}' "$OUT/$year-$agl-$seed.json" >>"$OUT/rows.jsonl"
        done
    done
done
jq -rs '
  def r3: . * 1000 | round / 1000;
  def med: sort | .[(length / 2 | floor)];
  def cell(f): (map(f) | "\(med | r3) [\(min | r3)–\(max | r3)]");
  def ok: map(.precision * .accepted | round) | add;
  def acc: map(.accepted) | add;
  def mark(pass): if pass then "ok" else "SHORT" end;
  (group_by(.matcher)[] |
    "\n\(.[0].matcher)\n\n| frames | AGL | seeds | success | precision | pooled precision | recall | pipeline ms |\n|---|---|---|---|---|---|---|---|",
    (group_by([.year, -.agl_m])[] |
      "| \(.[0].year) | \(.[0].agl_m) m | \(length) | \(cell(.success)) | \(cell(.precision)) | \(ok / acc | r3) (\(acc - ok) of \(acc) wrong) | \(cell(.recall)) | \(map(.median_pipeline_ms) | med * 100 | round / 100) |")),
  "\nAgainst the acceptance (pooled over seeds):",
  (group_by(.matcher)[] | .[0].matcher as $m | group_by([.year, -.agl_m])[] |
    (map(.success) | add / length) as $s |
    (map(.recall) | add / length) as $r |
    (ok / acc) as $p |
    (if .[0].agl_m >= 600 then 0.80 else 0.45 end) as $smin |
    "\($m) \(.[0].year) \(.[0].agl_m) m: success \($s | r3) \(mark($s >= $smin)), precision \($p | r3) \(mark($p >= 0.99))" +
    (if .[0].agl_m >= 600 then ", recall \($r | r3) \(mark($r >= 0.70))" else "" end))
' "$OUT/rows.jsonl"
