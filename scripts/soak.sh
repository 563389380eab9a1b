#!/usr/bin/env bash
# Soak benchmark: a 2-hour simulated flight replayed as fast as possible, memory sampled every
# second. The acceptance figures (reliability issue): peak RSS ≤ 300 MB and no growth after the
# first minute. A benchmark (docs/results/soak_and_fuzzing.md), not a CI test.
#
#   scripts/soak.sh            (DURATION_S=7200 by default; reuses the log while the scenario is unchanged)
#
# Writes under target/soak/: soak.toml (the derived scenario), soak.mcap (the log), out/ (the
# replay's outputs), report.json, rss.tsv (t_s, VmRSS kB, VmHWM kB) and rss.svg (RSS over time).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
DURATION_S=${DURATION_S:-7200}
DIR=target/soak
mkdir -p "$DIR"

nice -n 19 cargo build --release
BIN=$ROOT/target/release/orthonav

# The default flight, longer: only the description, the duration and the map paths change (the
# scenario's paths are relative to its folder, which is now target/soak/). The figure-eight is
# flown cycle after cycle for the whole duration (closed by construction, ≈ 150 s a cycle).
sed -e "s|^description = .*|description = \"Soak: the default flight for ${DURATION_S} s\"|" \
    -e "s|^duration_s = .*|duration_s = ${DURATION_S}.0|" \
    -e "s|^camera_map = \"|camera_map = \"$ROOT/data/|" \
    -e "s|^nav_map = \"|nav_map = \"$ROOT/data/|" \
    data/default.toml > "$DIR/soak.toml.new"
grep -q "^duration_s = ${DURATION_S}.0$" "$DIR/soak.toml.new"
# Replaced only when it changed, so that an existing log (46 min to simulate here) is reused.
if cmp -s "$DIR/soak.toml.new" "$DIR/soak.toml"; then
    rm "$DIR/soak.toml.new"
else
    mv "$DIR/soak.toml.new" "$DIR/soak.toml"
fi

LOG=$DIR/soak.mcap
if [ ! -s "$LOG" ] || [ "$DIR/soak.toml" -nt "$LOG" ]; then
    echo "simulating ${DURATION_S} s → $LOG"
    /usr/bin/time -f "simulate: %e s wall, %M kB max RSS" nice -n 19 "$BIN" simulate "$DIR/soak.toml" --output "$LOG"
fi
LOG_BYTES=$(stat -c %s "$LOG")

rm -rf "$DIR/out"
nice -n 19 "$BIN" replay "$LOG" --out "$DIR/out" --json > "$DIR/report.json" &
PID=$!
: > "$DIR/rss.tsv"
T0=$(date +%s.%N)
while kill -0 "$PID" 2>/dev/null; do
    if status=$(cat /proc/$PID/status 2>/dev/null); then
        rss=$(awk '/^VmRSS:/ {print $2}' <<<"$status")
        hwm=$(awk '/^VmHWM:/ {print $2}' <<<"$status")
        now=$(date +%s.%N)
        [ -n "$rss" ] && printf '%.1f\t%s\t%s\n' "$(echo "$now - $T0" | bc)" "$rss" "$hwm" >> "$DIR/rss.tsv"
    fi
    sleep 1
done
wait "$PID"

wall=$(grep -o '"wall_s":[0-9.e+-]*' "$DIR/report.json" | cut -d: -f2)
rtf=$(grep -o '"realtime_factor":[0-9.e+-]*' "$DIR/report.json" | cut -d: -f2)
digest=$(grep -o '"output_digest":"[0-9a-f]*"' "$DIR/report.json" | cut -d'"' -f4)
complete=$(grep -o '"complete":[a-z]*' "$DIR/report.json" | cut -d: -f2)
awk -v log_bytes="$LOG_BYTES" -v wall="$wall" -v rtf="$rtf" -v digest="$digest" -v complete="$complete" '
    { t[NR] = $1; rss[NR] = $2; if ($3 > hwm) hwm = $3; if ($2 > peak) peak = $2 }
    $1 <= 60 { at60 = $2 }
    $1 > 60 && ($2 > max_after || max_after == "") { max_after = $2 }
    END {
        mb = 1024
        printf "log:                 %.1f MB (%d bytes)\n", log_bytes / 1e6, log_bytes
        printf "replay wall time:    %s s (realtime factor %s), complete: %s\n", wall, rtf, complete
        printf "output digest:       %s\n", digest
        printf "samples:             %d (every 1 s)\n", NR
        printf "peak RSS (VmHWM):    %.1f MB\n", hwm / mb
        printf "RSS at 60 s:         %.1f MB\n", at60 / mb
        printf "RSS at the end:      %.1f MB (t = %.0f s)\n", rss[NR] / mb, t[NR]
        printf "growth after 60 s:   end − at 60 s = %+.1f MB; highest after 60 s − at 60 s = %+.1f MB\n", (rss[NR] - at60) / mb, (max_after - at60) / mb
        printf "verdict:             peak %s 300 MB\n", (hwm / mb <= 300 ? "≤" : ">")
    }' "$DIR/rss.tsv" | tee "$DIR/summary.txt"

# RSS over time as a small SVG (no plotting dependency).
awk 'BEGIN { w = 800; h = 300 }
    { t[NR] = $1; r[NR] = $2 / 1024; if ($1 > tmax) tmax = $1; if (r[NR] > rmax) rmax = r[NR] }
    END {
        if (NR == 0 || tmax == 0) exit
        ymax = (rmax > 300 ? rmax : 300) * 1.1
        printf "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%d\" height=\"%d\">\n", w + 60, h + 40
        printf "<rect x=\"50\" y=\"10\" width=\"%d\" height=\"%d\" fill=\"none\" stroke=\"black\"/>\n", w, h
        y300 = 10 + h - 300 / ymax * h
        printf "<line x1=\"50\" x2=\"%d\" y1=\"%.1f\" y2=\"%.1f\" stroke=\"red\" stroke-dasharray=\"4\"/>\n", 50 + w, y300, y300
        printf "<text x=\"55\" y=\"%.1f\" font-size=\"11\" fill=\"red\">300 MB</text>\n", y300 - 3
        printf "<polyline fill=\"none\" stroke=\"blue\" points=\""
        for (i = 1; i <= NR; i++) printf "%.1f,%.1f ", 50 + t[i] / tmax * w, 10 + h - r[i] / ymax * h
        printf "\"/>\n<text x=\"50\" y=\"%d\" font-size=\"12\">RSS (MB, 0–%.0f) over replay wall time (0–%.0f s)</text>\n</svg>\n", h + 30, ymax, tmax
    }' "$DIR/rss.tsv" > "$DIR/rss.svg"
echo "RSS samples: $DIR/rss.tsv, plot: $DIR/rss.svg"
