#!/usr/bin/env bash
# run.sh NAME SECONDS [BUILD_DIR] - run the libFuzzer harness lf_NAME for
# SECONDS seconds (NAME "all": each of them in turn), starting from the
# seed corpus tests/fuzz/corpus/NAME plus what earlier runs found
# (BUILD_DIR/fuzz/NAME/corpus).  BUILD_DIR (default build-fuzz) is set up
# on first use: clang, ASan + UBSan, -Dfuzz=true.  Prints executions and
# coverage per harness; exits 1 at the first finding, whose input is kept
# in BUILD_DIR/fuzz/NAME/ (rerun it: BUILD_DIR/tests/fuzz/lf_NAME FILE).
#   bash tests/fuzz/run.sh all 20        # what .ci/test runs
#   bash tests/fuzz/run.sh request 900   # a longer run of one harness
set -euo pipefail
cd "$(dirname "$0")/../.."
NAME=${1:?usage: run.sh NAME|all SECONDS [BUILD_DIR]}
SECS=${2:?usage: run.sh NAME|all SECONDS [BUILD_DIR]}
B=${3:-build-fuzz}
ALL=(request gridsrc form body shm plot3d shared)
if [ "$NAME" = all ]; then names=("${ALL[@]}"); else names=("$NAME"); fi
for n in "${names[@]}"; do
  [ -d "tests/fuzz/corpus/$n" ] || { echo "run.sh: no harness '$n' (have: ${ALL[*]})" >&2; exit 2; }
done
if [ ! -f "$B/build.ninja" ]; then
  CC=clang meson setup "$B" --buildtype=debugoptimized -Dfuzz=true \
    -Db_sanitize=address,undefined -Db_lundef=false -Dbrowser_tests=disabled -Dmpi=disabled >/dev/null
fi
ninja -C "$B" $(for n in "${names[@]}"; do echo "tests/fuzz/lf_$n"; done) >/dev/null
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:allocator_may_return_null=1
export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
for n in "${names[@]}"; do
  w="$B/fuzz/$n"
  mkdir -p "$w/corpus"
  log="$w/last.log"
  # -rss_limit_mb: the harnesses bound every allocation far below it;
  # -timeout: no single input may take 10 s (a hang is a finding).
  if ! "$B/tests/fuzz/lf_$n" -max_total_time="$SECS" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
       -print_final_stats=1 -artifact_prefix="$w/" "$w/corpus" "tests/fuzz/corpus/$n" >"$log" 2>&1; then
    echo "fuzz $n: FINDING (log $log)"; grep -E "ERROR|SUMMARY|Test unit written" "$log" | head -5
    exit 1
  fi
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  cov=$(grep -Eo 'cov: [0-9]+' "$log" | tail -1)
  echo "fuzz $n: $SECS s, $execs executions, $cov, corpus $(ls "$w/corpus" | wc -l) + $(ls "tests/fuzz/corpus/$n" | wc -l) seeds, no findings"
done
