#!/bin/bash
# tests/client/test_cvr.sh CVRD CVR EXAMPLE_SIM TEST_LIBCLIENT WORKDIR
#
# The `cvr` command, libcvrclient and the example simulator against a live
# cvrd on a free 127.0.0.1 port with a private --shm-prefix (segments removed
# at the end).  Needs $CVR_DATA_DIR (the NASA data: Blunt Fin is loaded;
# lib.sh's need_data skips or fails without it).
# Every check prints ok/FAIL; the last line is "N passed, N failed".
# Checks, daemons and cleanup are tests/integration/lib.sh's.
CVRD=$1 CVR=$2 SIM=$3 LIBTEST=$4 WORK=$5
. "$(dirname "$0")/../integration/lib.sh"

# cvrd_up NAME [args]: a daemon on the data dir with segments of its own
# (three run side by side), log $WORK/cvrd-NAME.log; sets URL_<NAME>.
cvrd_up() {
    local name=$1; shift
    start_daemon "cvrd-$name" --data-dir "$DATA" --shm-prefix "${PREFIX}${name}-" "$@" || return 1
    eval "URL_$name=\$URL"
}
# a port nobody listens on (for "server down")
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# run CMD...: stdout in $OUT, stderr in $ERR, status in $RC
run() { "$@" >"$WORK/out" 2>"$WORK/err"; RC=$?; OUT=$(cat "$WORK/out"); ERR=$(cat "$WORK/err"); }
one_line() { [ "$(printf '%s\n' "$ERR" | grep -c .)" -eq 1 ]; }
png_size() { od -An -tu1 -j16 -N8 "$1" | awk '{print $1*16777216+$2*65536+$3*256+$4 "x" $5*16777216+$6*65536+$7*256+$8}'; }
is_png() { [ "$(od -An -tx1 -N8 "$1" | tr -d ' \n')" = "89504e470d0a1a0a" ]; }
all_differ() {  # all_differ FILE...: every consecutive pair differs
    local prev=""; for f in "$@"; do
        [ -n "$prev" ] && cmp -s "$prev" "$f" && { echo "  identical: $prev $f"; return 1; }
        prev=$f; done; return 0; }
# exits_0 WHAT: the last run exited 0 (else its stderr is shown)
exits_0() { check "$1 exits 0" test $RC -eq 0; [ $RC -eq 0 ] || echo "  $ERR"; }
# numbers_after REGEX: the number after each match of "REGEX N" in $OUT, on one line
numbers_after() { grep -o "$1 [0-9]*" <<<"$OUT" | awk '{print $NF}' | tr '\n' ' '; }
# increasing N FLOOR LIST: LIST is N numbers, each greater than the one before
# it, the first greater than FLOOR (an empty FLOOR: no bound)
increasing() {
    awk -v n="$1" -v p="$2" '{ for (i = 1; i <= NF; i++) { if (p != "" && $i <= p) exit 1; p = $i } }
                             END { if (NF != n) exit 1 }' <<<"$3"
}

need_data
cvrd_up main || { bad "start cvrd"; finish; }
export CVR_SERVER=$URL_main
DEAD="http://127.0.0.1:$(free_port)"

# ---- --help and bad arguments ---------------------------------------------
for sub in "" grids load render delete stream; do
    run "$CVR" $sub --help
    check "cvr $sub --help exits 0 with usage" test $RC -eq 0 -a -n "$(grep -i usage <<<"$OUT")"
    # man-page sections: synopsis, options (each with its default), exit status, an example
    for sec in "^usage: cvr" "^Options:" "^Exit status:" "^Example:" "--server URL"; do
        grep -q -- "$sec" <<<"$OUT" || bad "cvr $sub --help has '$sec'"
    done
done
run "$CVR";                         check "no command: exit 2, one line" test $RC -eq 2 -a -n "$ERR"
run "$CVR" frobnicate;              check "unknown command: exit 2, one line" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" render bluntfin;         check "render without -o: exit 2, one line" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" render x -o a.png --size 10by10; check "render --size 10by10: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" render x -o a.png --zoom -1;     check "render --zoom -1: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" render x -o a.png --bogus;       check "unknown option: exit 2, names it" eval '[ $RC -eq 2 ] && one_line && grep -q -- --bogus <<<"$ERR"'
run "$CVR" stream x;                check "stream without --frames: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" stream x --frames 0;     check "stream --frames 0: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" stream x --frames 2 --shm --inline; check "stream --shm --inline: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" load x;                  check "load without --plot3d: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" delete;                  check "delete without id: exit 2" eval '[ $RC -eq 2 ] && one_line'
run "$CVR" --server ftp://x grids;  check "bad --server URL: exit 1, one line" eval '[ $RC -eq 1 ] && one_line'
run "$CVR" --token-file "$WORK/nope" grids; check "missing token file: exit 1, one line" eval '[ $RC -eq 1 ] && one_line'

# ---- server down ------------------------------------------------------------
for cmd in "grids" "load x --plot3d a.bin" "render x -o $WORK/x.png" "delete x" "stream x --frames 2"; do
    run "$CVR" --server "$DEAD" $cmd
    check "server down, cvr $cmd: exit 1, one line" eval '[ $RC -eq 1 ] && one_line && grep -qi connect <<<"$ERR"'
done
CVR_SERVER=$DEAD run "$CVR" grids
check "\$CVR_SERVER is the default server" eval '[ $RC -eq 1 ] && grep -q "${DEAD#http://}" <<<"$ERR"'

# ---- load / grids -----------------------------------------------------------
run "$CVR" load bluntfin --plot3d bluntfin/bluntfinxyz.bin --q bluntfin/bluntfinq.bin
check "cvr load bluntfin" eval '[ $RC -eq 0 ] && grep -q "40x32x32" <<<"$OUT" && grep -q density <<<"$OUT"'
run "$CVR" load bluntfin --plot3d bluntfin/bluntfinxyz.bin
check "load again: exit 1, 409 with the server's message" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 409" <<<"$ERR"'
run "$CVR" load bf2 --plot3d bluntfin/nonexistent.bin
check "load a missing file: exit 1, 4xx message" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 4" <<<"$ERR"'
run "$CVR" load evil --plot3d ../../../etc/passwd
check "load outside --data-dir: exit 1, HTTP 403" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 403" <<<"$ERR"'
run "$CVR" load "bad id!" --plot3d bluntfin/bluntfinxyz.bin
check "load with a bad id: exit 1, HTTP 400" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 400" <<<"$ERR"'
run "$CVR" grids
check "cvr grids lists bluntfin" eval '[ $RC -eq 0 ] && grep -q "^bluntfin .*40x32x32" <<<"$OUT"'
run "$CVR" grids bluntfin
check "cvr grids bluntfin shows bounds and density range" eval '[ $RC -eq 0 ] && grep -q bounds <<<"$OUT" && grep -q "density .*\[0.19" <<<"$OUT"'
run "$CVR" grids nosuchgrid
check "cvr grids nosuchgrid: exit 1, 404" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 404" <<<"$ERR"'

# ---- render -----------------------------------------------------------------
run "$CVR" render bluntfin -o "$WORK/r0.png" --size 200x150
check "cvr render --size 200x150 writes that PNG" eval '[ $RC -eq 0 ] && is_png "$WORK/r0.png" && [ "$(png_size "$WORK/r0.png")" = 200x150 ]'
check "cvr render prints generation and phase times" eval 'grep -q "generation [0-9]" <<<"$OUT" && grep -q "traversal" <<<"$OUT" && grep -q "encode" <<<"$OUT"'
run "$CVR" render bluntfin -o "$WORK/r1.png" --size 200x150 --azimuth 90 --elevation 20 --zoom 1.3
check "render with --azimuth/--elevation/--zoom" test $RC -eq 0
check "a different camera gives a different image" eval '! cmp -s "$WORK/r0.png" "$WORK/r1.png"'
run "$CVR" render bluntfin -o "$WORK/r2.png" --size 200x150 --field energy --preset "Inferno (matplotlib)"
check "render --field energy --preset Inferno" test $RC -eq 0
check "another field and preset give a different image" eval '! cmp -s "$WORK/r0.png" "$WORK/r2.png"'
cat >"$WORK/tf.json" <<'EOF'
{"preset": "Grayscale", "opacity_points": [0.19, 0.0, 2.0, 0.9, 4.98, 0.2], "unit_distance": 0.5}
EOF
run "$CVR" render bluntfin -o "$WORK/r3.png" --size 200x150 --tf "$WORK/tf.json"
check "render --tf FILE.json" eval '[ $RC -eq 0 ] && ! cmp -s "$WORK/r0.png" "$WORK/r3.png"'
cat >"$WORK/pvpreset.json" <<'EOF'
[{"Name": "two-tone", "ColorSpace": "RGB", "RGBPoints": [0, 0, 0, 1, 1, 1, 1, 0]}]
EOF
run "$CVR" render bluntfin -o "$WORK/r4.png" --size 200x150 --tf "$WORK/pvpreset.json"
check "render --tf with a ParaView preset export" eval '[ $RC -eq 0 ] && ! cmp -s "$WORK/r0.png" "$WORK/r4.png"'
echo '{"opacity_points": [1, 0.5, 0, 0.2]}' >"$WORK/unsorted.json"
run "$CVR" render bluntfin -o "$WORK/bad.png" --tf "$WORK/unsorted.json"
check "unsorted TF points: exit 1, HTTP 400 with the server's message" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 400" <<<"$ERR" && [ ! -e "$WORK/bad.png" ]'
echo '{not json' >"$WORK/broken.json"
run "$CVR" render bluntfin -o "$WORK/bad.png" --tf "$WORK/broken.json"
check "broken --tf JSON: exit 1, one line" eval '[ $RC -eq 1 ] && one_line'
run "$CVR" render bluntfin -o "$WORK/bad.png" --preset "No Such Preset"
check "unknown preset: exit 1, HTTP 400" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 400" <<<"$ERR"'
run "$CVR" render bluntfin -o "$WORK/bad.png" --field nosuch
check "unknown field: exit 1, HTTP 404" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 404" <<<"$ERR"'
run "$CVR" render nosuchgrid -o "$WORK/bad.png"
check "unknown grid: exit 1, HTTP 404 with the server's message" eval '[ $RC -eq 1 ] && one_line && grep -q "not_found (HTTP 404)" <<<"$ERR"'
run "$CVR" render bluntfin -o "$WORK/bad.png" --size 8192x8192
check "too many pixels: exit 1, 4xx" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 4" <<<"$ERR"'
echo '{"width": 64, "height": 32, "camera": {"azimuth": 45}}' >"$WORK/req.json"
run "$CVR" render bluntfin -o "$WORK/r5.png" --request "$WORK/req.json"
check "render --request raw JSON" eval '[ $RC -eq 0 ] && [ "$(png_size "$WORK/r5.png")" = 64x32 ]'
run "$CVR" render bluntfin -o "$WORK/nodir/x.png"
check "unwritable output: exit 1, one line" eval '[ $RC -eq 1 ] && one_line'

# ---- stream over HTTP and shared memory -------------------------------------
gen_of() { "$CVR" grids "$1" | awk '{for(i=1;i<NF;i++) if ($i=="gen") print $(i+1)}'; }
"$CVR" render bluntfin -o "$WORK/before-stream.png" --size 120x120 >/dev/null
for mode in http shm inline; do
    flag=""; [ $mode = shm ] && flag="--shm --shm-prefix ${PREFIX}main-"; [ $mode = inline ] && flag="--inline"
    g0=$(gen_of bluntfin)
    run "$CVR" stream bluntfin --frames 6 --size 120x120 --out "$WORK/frames-$mode" -v $flag
    exits_0 "cvr stream ($mode)"
    check "stream ($mode) summary: frames/s and p50/p90/p99" eval 'grep -q "($mode): 6 frames .* frames/s; latency p50 .* p90 .* p99" <<<"$OUT"'
    gens=$(numbers_after "^frame [0-9]* generation")
    check "stream ($mode) generations strictly increase: $gens" increasing 6 "$g0" "$gens"
    check "stream ($mode) wrote 6 PNG frames" eval '[ $(ls "$WORK/frames-$mode"/frame-*.png | wc -l) -eq 6 ]'
    check "stream ($mode) consecutive frames differ" all_differ "$WORK/frames-$mode"/frame-*.png
    g1=$(gen_of bluntfin); glast=${gens% }; glast=${glast##* }
    check "stream ($mode) restored the rest shape as a newer generation ($glast -> $g1)" test "$g1" -gt "${glast:-999999999}"
    "$CVR" render bluntfin -o "$WORK/after-$mode.png" --size 120x120 >/dev/null
    check "after stream ($mode) the grid renders as before" cmp -s "$WORK/before-stream.png" "$WORK/after-$mode.png"
done
run "$CVR" stream bluntfin --frames 4 --fps 10 --size 64x64 --keep
check "stream --fps 10 paces the frames (>= 0.3 s for 4)" eval '[ $RC -eq 0 ] && awk "/frames in/ { for(i=1;i<=NF;i++) if (\$i==\"in\") exit !(\$(i+1) >= 0.3) }" <<<"$OUT"'
run "$CVR" stream bluntfin --frames 2 --shm --shm-prefix /cvrt-nonexistent-
check "stream --shm with a wrong prefix: exit 1, one line" eval '[ $RC -eq 1 ] && one_line'
run "$CVR" stream nosuchgrid --frames 2
check "stream unknown grid: exit 1, HTTP 404" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 404" <<<"$ERR"'

# ---- delete -----------------------------------------------------------------
run "$CVR" delete bluntfin
check "cvr delete bluntfin" eval '[ $RC -eq 0 ] && ! "$CVR" grids | grep -q "^bluntfin "'
check "its shared memory is gone" eval '! ls /dev/shm/"${PREFIX#/}main-bluntfin" 2>/dev/null'
run "$CVR" delete bluntfin
check "delete again: exit 1, HTTP 404" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 404" <<<"$ERR"'

# ---- token ------------------------------------------------------------------
echo "t0ken-$$" >"$WORK/token"
echo "wrong" >"$WORK/wrong-token"
if cvrd_up auth --token-file "$WORK/token"; then
    run "$CVR" --server "$URL_auth" grids
    check "no token: exit 1, HTTP 401 with the server's message" eval '[ $RC -eq 1 ] && one_line && grep -q "HTTP 401" <<<"$ERR"'
    run "$CVR" --server "$URL_auth" --token-file "$WORK/wrong-token" grids
    check "wrong token: exit 1, HTTP 401" eval '[ $RC -eq 1 ] && grep -q "HTTP 401" <<<"$ERR"'
    run "$CVR" --server "$URL_auth" --token-file "$WORK/token" load bf --plot3d bluntfin/bluntfinxyz.bin --q bluntfin/bluntfinq.bin
    check "with --token-file: load works" test $RC -eq 0
    run "$CVR" render bf -o "$WORK/auth.png" --size 50x50 --server "$URL_auth" --token-file "$WORK/token"
    check "global options after the command, with token: render works" eval '[ $RC -eq 0 ] && is_png "$WORK/auth.png"'
    run "$CVR" --server "$URL_auth" --token-file "$WORK/token" stream bf --frames 3 --size 50x50 --shm
    check "with token: stream over shm (segment named by the daemon) works" eval '[ $RC -eq 0 ] && grep -q "(shm): 3 frames" <<<"$OUT"'
else
    bad "start cvrd with --token-file"
fi

# ---- overload: 503 is retried after Retry-After, then reported ---------------
if cvrd_up busy --max-queue 1 --threads 1; then
    curl -s -o /dev/null -X POST "$URL_busy/v1/grids/delta_wing/render" -d '{"width":2000,"height":2000,"sample_distance":0.001}' &
    BIG=$!
    # the big render (~20 s on one thread of a quiet machine: it must outlast cvr's three
    # retries after Retry-After; it is cancelled by the hang-up below) must hold the queue
    # before the next one is sent (bounded wait)
    for _ in $(seq 1500); do curl -s "$URL_busy/metrics" | grep -q '^cvrd_render_queue_depth 1' && break; sleep 0.02; done
    run "$CVR" --server "$URL_busy" render box -o "$WORK/busy.png" --size 30x30
    check "queue full: exit 1, one line naming the overload" eval '[ $RC -eq 1 ] && one_line && grep -q "overloaded (HTTP 503)" <<<"$ERR"'
    n503=$(grep -c "POST /v1/grids/box/render 503" "$WORK/cvrd-busy.log")
    check "cvr retried the 503 three times after Retry-After ($n503 attempts)" test "$n503" -eq 4
    kill $BIG 2>/dev/null; wait $BIG 2>/dev/null
else
    bad "start cvrd with --max-queue 1"
fi

# ---- libcvrclient and the example simulator ---------------------------------
run "$LIBTEST" "$URL_main" "${PREFIX}main-" "$DEAD"
echo "$OUT" | sed 's/^/  lib: /'
check "libcvrclient test ($(grep -c '^ok' <<<"$OUT") checks)" eval '[ $RC -eq 0 ] && grep -q "^[0-9]* passed, 0 failed" <<<"$OUT"'
for mode in http shm; do
    mkdir -p "$WORK/sim-$mode"
    if [ $mode = shm ]; then run "$SIM" --shm "$URL_main" "$WORK/sim-$mode" 5
    else run "$SIM" "$URL_main" "$WORK/sim-$mode" 5; fi
    exits_0 "example_sim ($mode)"
    check "example_sim ($mode) wrote 5 frames that differ" eval '[ $(ls "$WORK/sim-$mode"/*.png | wc -l) -eq 5 ] && all_differ "$WORK/sim-$mode"/*.png'
    sgens=$(numbers_after "generation")
    check "example_sim ($mode) frames carry increasing generations: $sgens" increasing 5 "" "$sgens"
    check "example_sim ($mode) deleted its grid" eval '! "$CVR" grids | grep -q "^example-sim "'
done

finish
