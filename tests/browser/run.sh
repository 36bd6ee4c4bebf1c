#!/bin/sh
# tests/browser/run.sh CVRD CVR OUTDIR - the meson entry point: install what is
# missing (setup.sh), then run the playwright tests with node's test runner.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
"$here/setup.sh"
export CVRD="$1" CVR="$2" CVR_BROWSER_OUT="$3"
mkdir -p "$CVR_BROWSER_OUT"
exec node --test --test-concurrency=1 "$here/browser.test.mjs"
