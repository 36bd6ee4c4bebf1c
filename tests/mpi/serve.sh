#!/usr/bin/env bash
# serve.sh CVRD WORK CVRT INSITU_PUB - `mpirun -n 3 cvrd serve --mpi` serves the images one
# cvrd serves (proto/MPI.md), on this machine only (loopback, shared memory).
#
# Two daemons side by side, the same requests to both: the 3-rank job's PNG
# must be byte for byte the one-process PNG (so its pixels are equal, well
# within 1/255) - the demo grid in 8 blocks under several cameras, a
# generated grid of 6 blocks with an IBLANK hole, after a PUT of one
# block's vertices (forwarded to the rank that owns the block), after a
# DELETE and a re-create under the same id with other blocks; walls (a
# face shared with another rank's block is none); multi-block PLOT3D files
# POSTed by path, whose blocks every rank reads itself (rank 0's
# cvrd_mpi_* counters: none sent, until a PUT); in situ, a simulator's
# publish into the shared memory of rank 2 (its own prefix "...-%r-"),
# rendered as one cvrd renders the same block PUT over HTTP.  Then the
# faults: a rank stopped with SIGSTOP makes the next multi-block render a
# 500 with the JSON error within the timeout, later ones at once; one-block
# grids, listings and uploads still work on rank 0; SIGTERM then ends the
# job within a bound.  Last, a rank killed with SIGKILL: Open MPI ends the
# whole job, within a bound.  Skipped (77) only without MPI.
set -u
CVRD=$1 WORK=$2 CVRT=${3:-} PUB=${4:-}
if [ "${3:-}" = "--no-mpi" ] || ! command -v mpirun >/dev/null 2>&1; then
  echo "SKIP: no MPI (cvr built without it, or no mpirun: install libopenmpi-dev openmpi-bin)"; exit 77
fi
source "$(dirname "$0")/../integration/lib.sh"
HERE=$(dirname "$0")
TIMEOUT_MS=60000   # the job that must match: no frame may time out on a loaded machine

# The job: rank 0 logs to $WORK/mpi.log like any daemon.
P0="/cvrd-mpitest-$$-"
MLOG="$WORK/mpi.log"
start_job() {
    : >"$MLOG"
    CVR_MPI_TEST_TIMEOUT=200 bash "$HERE/mpirun.sh" 3 "$CVRD" serve --mpi --mpi-timeout $TIMEOUT_MS --threads 1 \
        --listen 127.0.0.1:0 --shm-prefix "${P0}%r-" --data-dir "$D" >"$MLOG" 2>&1 &
    JPID=$!
    ALL_PIDS+=("$JPID")
    for _ in $(seq 400); do
        MPORT=$(sed -n 's|.*listening on http://127\.0\.0\.1:\([0-9]*\).*|\1|p' "$MLOG" | head -1)
        if [ -n "$MPORT" ] && [ "$(grep -c 'MPI: rank [12] of 3' "$MLOG")" = 2 ]; then MURL="http://127.0.0.1:$MPORT"; return 0; fi
        kill -0 "$JPID" 2>/dev/null || break
        sleep 0.05
    done
    echo "the MPI job did not start:"; cat "$MLOG"; return 1
}
rank_pid() { sed -n "s|.*MPI: rank $1 of 3 (pid \([0-9]*\),.*|\1|p" "$MLOG" | head -1; }
cleanup_job() {
    for r in 1 2; do p=$(rank_pid $r); [ -n "$p" ] && kill -CONT "$p" 2>/dev/null; done
    rm -f /dev/shm/"${P0#/}"* 2>/dev/null
}
trap 'cleanup_job; cleanup' EXIT

# multi-block PLOT3D files, read by path: a box in 6 blocks with IBLANK, a
# concave box in 4
D="$WORK/data"
mkdir -p "$D"
"$CVRT" p3d warped_box 22 18 14 3 1 2 le iblank "$D/wb6.xyz" "$D/wb6.q" || bad "cvrt p3d wb6"
"$CVRT" p3d concave_box 26 20 16 1 4 1 be noiblank "$D/cc4.xyz" "$D/cc4.q" || bad "cvrt p3d cc4"
start_daemon one --threads 1 --data-dir "$D" || { bad "one-process cvrd starts"; finish; }
start_job || { bad "the 3-rank job starts"; finish; }
ok "a 3-rank job and a one-process daemon serve"

# same QUERY: the PNG of both, byte for byte
same() {
    local q=$1 tag=$2
    curl -s -o "$WORK/one.png" -w '%{http_code}' "$URL/v1/render?$q" >"$WORK/one.code"
    curl -s -o "$WORK/mpi.png" -w '%{http_code}' "$MURL/v1/render?$q" >"$WORK/mpi.code"
    if [ "$(cat "$WORK/one.code")" = 200 ] && [ "$(cat "$WORK/mpi.code")" = 200 ] && cmp -s "$WORK/one.png" "$WORK/mpi.png"; then
        ok "$tag: the 3-rank PNG is the one-process PNG byte for byte"
    else
        bad "$tag: one-process $(cat "$WORK/one.code"), 3 ranks $(cat "$WORK/mpi.code"): $(head -c 300 "$WORK/mpi.png")"
    fi
}
# same_post JSON TAG: the same for a POST /v1/render
same_post() {
    local j=$1 tag=$2
    curl -s -o "$WORK/one.png" -w '%{http_code}' -X POST "$URL/v1/render" -d "$j" >"$WORK/one.code"
    curl -s -o "$WORK/mpi.png" -w '%{http_code}' -X POST "$MURL/v1/render" -d "$j" >"$WORK/mpi.code"
    if [ "$(cat "$WORK/one.code")" = 200 ] && [ "$(cat "$WORK/mpi.code")" = 200 ] && cmp -s "$WORK/one.png" "$WORK/mpi.png"; then
        ok "$tag: the 3-rank PNG is the one-process PNG byte for byte"
    else
        bad "$tag: one-process $(cat "$WORK/one.code"), 3 ranks $(cat "$WORK/mpi.code"): $(head -c 300 "$WORK/mpi.png")"
    fi
}
for cam in "azimuth=30&elevation=20" "azimuth=-70&elevation=55&zoom=1.4" "zoom=4"; do
    same "grid=demo_blocks&width=160&height=120&$cam" "demo_blocks (8 blocks) $cam"
done
same_post '{"grid": "demo_blocks", "width": 150, "height": 100, "tile_size": 16,
  "camera": {"azimuth": 115, "elevation": -25, "parallel_projection": true}}' "demo_blocks, parallel, tile 16"
same "grid=demo&width=96&height=80&azimuth=40" "demo (1 block: rank 0 alone)"

both() {   # both METHOD PATH [curl args]: the same request to each; status of each in $S1 $S2
    local m=$1 p=$2; shift 2
    S1=$(curl -s -o "$WORK/r1.json" -w '%{http_code}' -X "$m" "$URL$p" "$@")
    S2=$(curl -s -o "$WORK/r2.json" -w '%{http_code}' -X "$m" "$MURL$p" "$@")
}
both POST /v1/grids -H 'Content-Type: application/json' \
    -d '{"id": "hb", "generator": {"name": "warped_box", "dims": [17, 15, 13], "hole": true, "blocks": [3, 1, 2]}}'
check "POST a 6-block grid to both ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
same "grid=hb&width=150&height=110&azimuth=25&elevation=30" "hb (6 blocks, IBLANK)"
same_post '{"grid": "hb", "width": 150, "height": 110, "tile_size": 16, "camera": {"azimuth": 200, "elevation": -10}}' \
    "hb, tile 16"
# walls: a face one block shares with a block of another rank is inside the
# volume there too (the whole grid's shared faces travel with the frame)
same_post '{"grid": "hb", "width": 150, "height": 110, "camera": {"azimuth": 35, "elevation": 25},
  "surfaces": [{"face": "imin"}, {"face": "imax", "color": [0.9, 0.3, 0.2]}, {"face": "kmin"}, {"face": "kmax"}]}' \
    "hb with walls on the imin, imax, kmin, kmax faces of every block"
same_post '{"grid": "demo_blocks", "width": 140, "height": 100, "camera": {"azimuth": -40, "elevation": 35},
  "shading": {"ambient": 0.4},
  "surfaces": [{"face": "jmin", "color": [0.2, 0.6, 0.9]}, {"face": "imax", "block": 5}]}' \
    "demo_blocks with walls on the jmin faces and block 5's imax face"

# PLOT3D by path: every rank reads its own blocks from the file; rank 0
# sends none of them (its counters on GET /metrics), the images are equal
metric() {   # metric NAME: its value (sum over labels) on the job's /metrics
    curl -s "$MURL/metrics" | awk -v n="$1" '$1 == n || index($1, n "{") == 1 { s += $2 } END { print s + 0 }'
}
SENT0=$(metric cvrd_mpi_blocks_sent_total) BYTES0=$(metric cvrd_mpi_block_bytes_sent_total)
both POST /v1/grids -H 'Content-Type: application/json' -d '{"id": "f6", "plot3d": {"xyz": "wb6.xyz", "q": "wb6.q"}}'
check "POST the 6-block PLOT3D file by path to both ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
READ6=$(metric cvrd_mpi_blocks_read_total)
both POST /v1/grids -H 'Content-Type: application/json' -d '{"id": "c4", "plot3d": {"xyz": "cc4.xyz", "q": "cc4.q"}}'
check "POST the 4-block concave PLOT3D file by path to both ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
R1=$(curl -s "$MURL/metrics" | sed -n 's/^cvrd_mpi_blocks_read_total{rank="1"} //p')
R2=$(curl -s "$MURL/metrics" | sed -n 's/^cvrd_mpi_blocks_read_total{rank="2"} //p')
# by cell count, 6 and 4 blocks over 3 ranks: each rank owns at least one of each grid
check "ranks 1 and 2 read their blocks of both grids from the files themselves (rank 1: $R1, rank 2: $R2 of 10; f6: $READ6)" \
    [ "${R1:-0}" -ge 2 ] && [ "${R2:-0}" -ge 2 ] && [ $((R1 + R2)) -le 8 ] && [ "$READ6" -ge 2 ] && [ "$READ6" -le 5 ]
F2=$(curl -s "$URL/v1/grids/f6" | python3 -c 'import json, sys; print(json.load(sys.stdin)["fields"][2])')
same "grid=f6&width=150&height=110&azimuth=25&elevation=30" "f6 (6 blocks read by path, IBLANK)"
same "grid=f6&width=150&height=110&azimuth=-120&elevation=-20&field=$F2" "f6, the field $F2"
same "grid=c4&width=150&height=110&azimuth=70&elevation=15" "c4 (4 concave blocks read by path)"
check "rank 0 sent none of the blocks read from files ($(metric cvrd_mpi_blocks_sent_total) sent, $SENT0 before)" \
    [ "$(metric cvrd_mpi_blocks_sent_total)" = "$SENT0" ] && [ "$(metric cvrd_mpi_block_bytes_sent_total)" = "$BYTES0" ]
# an upload of every block's vertices: the next frame sends the changed blocks to their owners
curl -s -o "$WORK/f6.f32" "$URL/v1/grids/f6/vertices"
python3 - "$WORK/f6.f32" <<'PY'
import array, sys
a = array.array('f'); a.frombytes(open(sys.argv[1], 'rb').read())
for i in range(0, len(a), 3): a[i + 1] += 0.04 * a[i]
open(sys.argv[1], 'wb').write(a.tobytes())
PY
both PUT /v1/grids/f6/vertices -H 'Content-Type: application/octet-stream' --data-binary "@$WORK/f6.f32"
check "PUT every block's vertices of f6 ($S1 $S2)" [ "$S1" = 200 ] && [ "$S2" = 200 ]
same "grid=f6&width=150&height=110&azimuth=25&elevation=30" "f6 after the PUT"
SENT1=$(metric cvrd_mpi_blocks_sent_total)
check "the frame after the PUT sent the changed blocks ranks 1 and 2 own, once ($((SENT1 - SENT0)) = $READ6)" \
    [ $((SENT1 - SENT0)) -eq "$READ6" ]
same "grid=f6&width=150&height=110&azimuth=60&elevation=10" "f6 after the PUT, another camera"
check "and the next frame sent none ($(metric cvrd_mpi_blocks_sent_total) = $SENT1)" [ "$(metric cvrd_mpi_blocks_sent_total)" = "$SENT1" ]

# walls on faces shared in part (cvrt p3dpatch): block 1's imax meets the
# blocks after it - an L (half of it held by one block), two blocks (held
# whole by both together), five blocks with gaps between them (more than
# four rectangles: the cells as bits).  By cell count block 0 is rank 0's,
# block 1 rank 1's and the others rank 2's: the shared cells of block 1's
# face, found on rank 0, reach rank 1 with the frame.
for v in "l 2 0" "l2 2 0,1" "comb 9 0,2,4,6,8"; do
    set -- $v
    "$CVRT" p3dpatch warped_box 25 19 10 "$2" "$3" "$D/$1.xyz" "$D/$1.q" || bad "cvrt p3dpatch $v"
    both POST /v1/grids -H 'Content-Type: application/json' -d "{\"id\": \"$1\", \"plot3d\": {\"xyz\": \"$1.xyz\", \"q\": \"$1.q\"}}"
    check "POST the patched interface $1 to both ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
    for cam in '"azimuth": -50, "elevation": 25' '"azimuth": 20, "elevation": -30, "zoom": 1.3'; do
        same_post "{\"grid\": \"$1\", \"width\": 150, \"height\": 110, \"camera\": {$cam},
          \"surfaces\": [{\"face\": \"imax\", \"color\": [0.3, 0.9, 0.4]}, {\"face\": \"kmin\"}, {\"face\": \"jmax\"}]}" \
            "$1 ($2 cut, kept $3) with walls on imax, kmin, jmax, camera $cam"
    done
done

# a PUT of one block reaches its owner: positions of block 4 moved
curl -s -o "$WORK/b4.f32" "$URL/v1/grids/hb/blocks/4/vertices"
python3 - "$WORK/b4.f32" <<'PY'
import array, sys
a = array.array('f'); a.frombytes(open(sys.argv[1], 'rb').read())
for i in range(0, len(a), 3): a[i] += 0.05 * a[i + 2]
open(sys.argv[1], 'wb').write(a.tobytes())
PY
both PUT /v1/grids/hb/blocks/4/vertices -H 'Content-Type: application/octet-stream' --data-binary "@$WORK/b4.f32"
check "PUT block 4's vertices ($S1 $S2)" [ "$S1" = 200 ] && [ "$S2" = 200 ]
same "grid=hb&width=150&height=110&azimuth=25&elevation=30" "hb after the PUT of block 4"

# In situ: a simulator publishes a block into the segment of the rank that
# owns it, on its machine (here: every rank on this one, each its own
# prefix "...-%r-"); the next frame renders it, as one cvrd renders the
# same block PUT over HTTP
both POST /v1/grids -H 'Content-Type: application/json' \
    -d '{"id": "is", "generator": {"name": "warped_box", "dims": [19, 16, 13], "blocks": [2, 1, 3]}}'
check "POST a 6-block grid for the in-situ case ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
same "grid=is&width=150&height=110&azimuth=35&elevation=25" "is (6 blocks)"
Q=${P0#/}
N1=$(ls /dev/shm | grep -cE "^${Q}1-is(@[0-9]+)?\$") N2=$(ls /dev/shm | grep -cE "^${Q}2-is(@[0-9]+)?\$")
check "ranks 1 and 2 made the segments of the blocks they own ($N1, $N2)" [ "$N1" -ge 1 ] && [ "$N2" -ge 1 ] && [ $((N1 + N2)) -le 5 ]
SEG=$(ls /dev/shm | grep -E "^${Q}2-is@[0-9]+\$" | head -1)
B=${SEG##*@}
curl -s -o "$WORK/is.f32" "$URL/v1/grids/is/blocks/$B/vertices"
python3 - "$WORK/is.f32" <<'PY'
import array, sys
a = array.array('f'); a.frombytes(open(sys.argv[1], 'rb').read())
for i in range(0, len(a), 3): a[i] += 0.3 * a[i + 2] + 0.2   # moves the grid's bounds too
open(sys.argv[1], 'wb').write(a.tobytes())
PY
S=$(curl -s -o /dev/null -w '%{http_code}' -X PUT "$URL/v1/grids/is/blocks/$B/vertices" \
    -H 'Content-Type: application/octet-stream' --data-binary "@$WORK/is.f32")
check "one cvrd: PUT block $B ($S)" [ "$S" = 200 ]
SENT2=$(metric cvrd_mpi_blocks_sent_total)
G=$("$PUB" "${P0}2-" is "$B" "$WORK/is.f32" 2>&1)
check "a simulator published block $B into rank 2's shared memory (generation $G)" [ "$G" = 2 ]
same "grid=is&width=150&height=110&azimuth=35&elevation=25" "is after the publish into rank 2's segment"
same "grid=is&width=140&height=100&azimuth=-50&elevation=60" "is after the publish, another camera"
check "rank 0 sent nothing for it ($(metric cvrd_mpi_blocks_sent_total) = $SENT2)" [ "$(metric cvrd_mpi_blocks_sent_total)" = "$SENT2" ]
G0=$(curl -s "$MURL/v1/grids/is" | python3 -c 'import json, sys; print(json.load(sys.stdin)["generation"])')
check "rank 0's generation of the grid counts only what rank 0 saw ($G0)" [ "$G0" = 1 ]
# then an upload to rank 0 of the same block: newer, it wins (and is published into rank 2's segment)
python3 - "$WORK/is.f32" <<'PY'
import array, sys
a = array.array('f'); a.frombytes(open(sys.argv[1], 'rb').read())
for i in range(0, len(a), 3): a[i + 1] -= 0.1 * a[i]
open(sys.argv[1], 'wb').write(a.tobytes())
PY
both PUT "/v1/grids/is/blocks/$B/vertices" -H 'Content-Type: application/octet-stream' --data-binary "@$WORK/is.f32"
check "then PUT block $B to both ($S1 $S2)" [ "$S1" = 200 ] && [ "$S2" = 200 ]
same "grid=is&width=150&height=110&azimuth=35&elevation=25" "is after the PUT to rank 0 that followed"
G=$("$PUB" "${P0}2-" is "$B" "$WORK/is.f32" 2>&1)
check "rank 2's segment took the PUT as its generation 3, the next publish is 4 ($G)" [ "$G" = 4 ]

# DELETE and a new grid under the same id: no rank keeps the old blocks
both DELETE /v1/grids/hb
check "DELETE hb ($S1 $S2)" [ "$S1" = 204 ] && [ "$S2" = 204 ]
both POST /v1/grids -H 'Content-Type: application/json' \
    -d '{"id": "hb", "generator": {"name": "annulus", "blocks": [2, 2, 1]}}'
check "re-create hb as the annulus in 4 blocks ($S1 $S2)" [ "$S1" = 201 ] && [ "$S2" = 201 ]
same "grid=hb&width=150&height=110&azimuth=25&elevation=50" "hb re-created"
same "grid=hb&width=150&height=110&azimuth=25&elevation=50&field=linear" "hb re-created, its other field"

# SIGTERM to rank 0: it stops as one cvrd does and ends the other ranks
kill -TERM "$(sed -n 's|.*MPI: rank 0 of 3 (pid \([0-9]*\)).*|\1|p' "$MLOG" | head -1)"
for _ in $(seq 200); do kill -0 "$JPID" 2>/dev/null || break; sleep 0.1; done
wait "$JPID"; st=$?
check "SIGTERM to rank 0: the job ends, exit status 0 ($st)" [ "$st" = 0 ]
check "every rank ended" bash -c "! kill -0 $(rank_pid 1) 2>/dev/null && ! kill -0 $(rank_pid 2) 2>/dev/null"
LEFT=$(ls /dev/shm | grep -cE "^${Q}[12]-")
check "ranks 1 and 2 removed the segments of their blocks ($LEFT left)" [ "$LEFT" = 0 ]
rm -f /dev/shm/"${P0#/}"* 2>/dev/null

# ---- faults --------------------------------------------------------------
TIMEOUT_MS=3000
start_job || { bad "the 3-rank job starts with --mpi-timeout $TIMEOUT_MS"; finish; }
R2=$(rank_pid 2)
check "rank 2 named its pid" [ -n "$R2" ]
kill -STOP "$R2"
t0=$(date +%s%N)
S=$(curl -s -m 30 -o "$WORK/hang.json" -w '%{http_code}' "$MURL/v1/render?grid=demo_blocks&width=120&height=90")
ms=$(( ($(date +%s%N) - t0) / 1000000 ))
check "a stopped rank: the render is a 5xx ($S) within the timeout ($ms ms <= $TIMEOUT_MS + 3000)" \
    [ "${S:0:1}" = 5 ] && [ "$ms" -le $((TIMEOUT_MS + 3000)) ]
check "the error is JSON naming the failure: $(head -c 200 "$WORK/hang.json")" \
    grep -q '"error".*did not answer' "$WORK/hang.json"
t0=$(date +%s%N)
S=$(curl -s -m 30 -o "$WORK/down.json" -w '%{http_code}' "$MURL/v1/render?grid=demo_blocks&width=120&height=90")
ms=$(( ($(date +%s%N) - t0) / 1000000 ))
check "then every multi-block render fails at once ($S, $ms ms)" [ "${S:0:1}" = 5 ] && [ "$ms" -lt 1000 ] && \
    grep -q 'down' "$WORK/down.json"
S=$(curl -s -o /dev/null -w '%{http_code}' "$MURL/v1/render?grid=demo&width=64&height=64")
check "a one-block grid still renders on rank 0 ($S)" [ "$S" = 200 ]
S=$(curl -s -o /dev/null -w '%{http_code}' "$MURL/v1/grids")
check "listings still work ($S)" [ "$S" = 200 ]
kill -CONT "$R2"
kill -TERM "$JPID"
for _ in $(seq 200); do kill -0 "$JPID" 2>/dev/null || break; sleep 0.1; done
check "SIGTERM ends the job that is down within 20 s" bash -c "! kill -0 $JPID 2>/dev/null"
grep -q "down" "$MLOG" && ok "rank 0 logged why it aborts the job" || bad "no log line of the abort: $(tail -3 "$MLOG")"

rm -f /dev/shm/"${P0#/}"* 2>/dev/null
start_job || { bad "the 3-rank job starts again"; finish; }
same "grid=demo_blocks&width=100&height=80&azimuth=60" "a new job after the old one ended"
R1=$(rank_pid 1)
kill -KILL "$R1"
for _ in $(seq 200); do kill -0 "$JPID" 2>/dev/null || break; sleep 0.1; done
check "a killed rank ends the whole job (Open MPI) within 20 s" bash -c "! kill -0 $JPID 2>/dev/null"
S=$(curl -s -m 5 -o /dev/null -w '%{http_code}' "$MURL/v1/grids")
check "and nothing answers on its port any more ($S)" [ "$S" = 000 ]
finish
