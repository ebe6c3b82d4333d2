#!/bin/sh
# Run every fuzz target for RUNS inputs (default 1,000,000) on the stable toolchain
# (no sanitizer: libFuzzer's coverage instrumentation only), one after the other.
# Logs go to fuzz/logs/<target>.log; a crash leaves its input in fuzz/artifacts/<target>/.
set -e
cd "$(dirname "$0")"
RUNS=${RUNS:-1000000}
mkdir -p logs
cargo fuzz build --sanitizer none -O
for t in $(cargo fuzz list); do
    mkdir -p corpus/$t
    echo "== $t ($RUNS runs)"
    cargo fuzz run --sanitizer none -O $t -- -runs=$RUNS -max_len=4096 -print_final_stats=1 >logs/$t.log 2>&1 \
        || { echo "FAILED: $t (see fuzz/logs/$t.log)"; exit 1; }
    grep -E "^Done|stat::number_of_executed_units|stat::peak_rss_mb" logs/$t.log
done
