# lib.sh - shared by the integration and client test scripts (sourced, bash).
#
# Needs: CVRD (the cvrd binary), WORK (a scratch directory, emptied here),
# CVRT (the tests/integration/cvrt tool) for jget only.  Every daemon listens
# on 127.0.0.1 port 0 (the kernel picks a free port; the daemon logs it) with
# a private shared-memory prefix that is removed on exit.  Checks print
# "ok ..." / "FAIL ..."; the script ends with finish, which prints the totals
# "N passed, N failed" and sets the exit code.
set -u
: "${CVRD:?}" "${WORK:?}"
rm -rf "$WORK"
mkdir -p "$WORK"
PREFIX="/cvrd-test-$$-"
pass=0
fail=0
ALL_PIDS=()
ok()  { pass=$((pass + 1)); echo "ok   $*"; }
bad() { fail=$((fail + 1)); echo "FAIL $*"; }
check() { local what=$1; shift; if "$@"; then ok "$what"; else bad "$what"; fi; }

cleanup() {
    for p in "${ALL_PIDS[@]}"; do kill -9 "$p" 2>/dev/null; done
    wait 2>/dev/null
    rm -f /dev/shm/"${PREFIX#/}"* 2>/dev/null
}
trap cleanup EXIT

# Sanitizer builds: a report in any daemon log is a failure (UBSan would
# otherwise only print and carry on).
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
finish() {
    if grep -l -E "runtime error:|AddressSanitizer|LeakSanitizer|ThreadSanitizer" "$WORK"/*.log 2>/dev/null; then
        bad "sanitizer report in a daemon log (above)"
    fi
    echo "$pass passed, $fail failed"
    [ "$fail" -eq 0 ] && [ "$pass" -gt 0 ]
    exit $?
}

# need_data: DATA = $CVR_DATA_DIR (meson sets it from the option data_dir),
# the NASA data.  Where that directory does not exist the script ends as
# skipped (exit 77, one line), or, with CVR_REQUIRE_DATA set (CI), as a
# failure; a directory without Blunt Fin is a failure.
need_data() {
    DATA=${CVR_DATA_DIR:-}
    if [ -z "$DATA" ] || [ ! -d "$DATA" ]; then
        if [ -n "${CVR_REQUIRE_DATA:-}" ] && [ "$CVR_REQUIRE_DATA" != 0 ]; then
            bad "no NASA data directory '$DATA' (meson option data_dir), and CVR_REQUIRE_DATA is set"
            finish
        fi
        echo "SKIP: no NASA data directory '$DATA' (meson option data_dir)"
        exit 77
    fi
    if [ ! -f "$DATA/bluntfin/bluntfinxyz.bin" ]; then
        bad "CVR_DATA_DIR='$DATA' must hold bluntfin/bluntfinxyz.bin"; finish
    fi
}

# start_daemon NAME [cvrd serve args...]: sets DPID, PORT, URL, LOG
# ($WORK/NAME.log); returns once cvrd has logged its address (it has loaded
# its grids by then).  The args come after lib.sh's own, so a --shm-prefix
# among them replaces the shared $PREFIX (daemons running side by side).
start_daemon() {
    local name=$1; shift
    LOG="$WORK/$name.log"
    "$CVRD" serve --listen 127.0.0.1:0 --shm-prefix "$PREFIX" "$@" >"$LOG" 2>&1 &
    DPID=$!
    ALL_PIDS+=("$DPID")
    for _ in $(seq 400); do
        PORT=$(sed -n 's|.*listening on http://127\.0\.0\.1:\([0-9]*\).*|\1|p' "$LOG" | head -1)
        if [ -n "$PORT" ]; then URL="http://127.0.0.1:$PORT"; return 0; fi
        kill -0 "$DPID" 2>/dev/null || break
        sleep 0.05
    done
    echo "cvrd ($name) did not start:"; cat "$LOG"
    return 1
}

# stop_daemon: SIGTERM, wait (bounded); returns cvrd's exit status.
stop_daemon() {
    kill -TERM "$DPID" 2>/dev/null
    wait_daemon
}
# wait_daemon: wait (bounded, 30 s) for cvrd to exit; its exit status.
wait_daemon() {
    for _ in $(seq 600); do kill -0 "$DPID" 2>/dev/null || break; sleep 0.05; done
    kill -0 "$DPID" 2>/dev/null && { echo "cvrd did not stop on SIGTERM"; kill -9 "$DPID"; }
    wait "$DPID"
}

# http METHOD PATH [curl args...]: CODE = status, body in $WORK/body,
# headers in $WORK/hdrs.  HEAD uses -I.  Bounded by 60 s.
http() {
    local m=$1 p=$2; shift 2
    local mflag=(-X "$m")
    [ "$m" = HEAD ] && mflag=(-I)
    CODE=$(curl -s -m 60 -o "$WORK/body" -D "$WORK/hdrs" -w '%{http_code}' "${mflag[@]}" "$@" "$URL$p")
}
# render_for_ms GRID MS [EXTRA]: sets RFM_JSON, a render request of GRID (EXTRA:
# more members, ',"k":v') sized so that it takes about MS on this daemon -
# measured with a 200x200 render first, so that a test that needs a render
# in flight gets one as long on a sanitized build as on a release build
# (RFM_SIDE: its width = height, 64..1600).
render_for_ms() {
    local g=$1 ms=$2 extra=${3:-} t0 t1
    t0=$(date +%s%N)
    curl -s -m 120 -o /dev/null -X POST "$URL/v1/render" -d "{\"grid\":\"$g\",\"width\":200,\"height\":200$extra}"
    t1=$(date +%s%N)
    RFM_SIDE=$(awk -v ms="$ms" -v d="$(( (t1 - t0) / 1000000 + 1 ))" \
        'BEGIN { s = int(200 * sqrt(ms / d)); if (s < 64) s = 64; if (s > 1600) s = 1600; print s }')
    RFM_JSON="{\"grid\":\"$g\",\"width\":$RFM_SIDE,\"height\":$RFM_SIDE$extra}"
}

# wait_metric REGEX: until a line of /metrics matches (bounded: ~30 s; the
# check that follows fails if it never does).
wait_metric() {
    local end=$((SECONDS + 30))
    while [ $SECONDS -lt $end ]; do curl -s -m 5 "$URL/metrics" | grep -q -- "$1" && return 0; sleep 0.02; done
    return 1
}
jget() { "${CVRT:?jget needs CVRT}" json "$WORK/body" "$1" 2>/dev/null; }
hdr()  { grep -i "^$1:" "$WORK/hdrs" | head -1 | cut -d' ' -f2- | tr -d '\r'; }
save() { cp "$WORK/body" "$WORK/$1"; }

# expect_status WHAT STATUS: CODE must equal STATUS.
expect_status() {
    if [ "$CODE" = "$2" ]; then ok "$1 -> $2"; else bad "$1 -> $CODE, want $2: $(head -c 300 "$WORK/body")"; fi
}
# expect_error WHAT STATUS CODE [FIELD]: status, JSON error code and field.
expect_error() {
    local what=$1 st=$2 code=$3 field=${4-}
    local got_code got_field msg
    got_code=$(jget error.code); got_field=$(jget error.field); msg=$(jget error.message)
    if [ "$CODE" != "$st" ] || [ "$got_code" != "$code" ]; then
        bad "$what -> $CODE $got_code, want $st $code: $(head -c 300 "$WORK/body")"
    elif [ -n "$field" ] && [ "$got_field" != "$field" ]; then
        bad "$what -> field '$got_field', want '$field'"
    elif [ -z "$msg" ]; then
        bad "$what -> no error message"
    else
        ok "$what -> $st $code${field:+ ($field)}"
    fi
}

# A render request for grid $1 with an explicit camera (so moving the
# vertices moves the picture: the default camera would follow the bounds).
fixed_camera='"camera":{"position":[0.5,0.5,4],"focal_point":[0.5,0.5,0.5],"view_angle":40}'
