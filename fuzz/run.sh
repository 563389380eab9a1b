#!/usr/bin/env bash
# Builds the fuzz targets (nightly, AddressSanitizer: cargo-fuzz's default) and runs the given
# ones one after the other, each for $SECS seconds at the lowest CPU priority, on a working copy
# of its seed corpus (the seeds in fuzz/corpus/ stay small). Logs and corpora go to
# target/fuzz-logs/ and target/fuzz-corpus/ of the main workspace.
#
#   fuzz/run.sh [TARGET...]        (default: all five; SECS=600 by default)
set -euo pipefail
cd "$(dirname "$0")"
SECS=${SECS:-600}
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(dataflash ulog mcap_log geotiff config)
nice -n 19 cargo +nightly fuzz build
for t in "${TARGETS[@]}"; do
    corpus=../target/fuzz-corpus/$t
    mkdir -p "$corpus" ../target/fuzz-logs
    cp -n corpus/"$t"/* "$corpus"/ || true   # keeps what earlier runs found
    nice -n 19 cargo +nightly fuzz run "$t" "$corpus" -- \
        -max_total_time="$SECS" -print_final_stats=1 2>&1 | tee ../target/fuzz-logs/"$t".log |
        grep -E '^(Done|stat::)|panicked|ERROR|SUMMARY' || true
done
