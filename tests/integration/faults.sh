#!/usr/bin/env bash
# faults.sh - cvrd under crashes and neighbours, on 127.0.0.1:
#   1. two daemons whose prefixes overlap ("P" and "Px-"): neither lists,
#      deletes or re-attaches the other's grids;
#   2. kill -9 during POST /v1/grids, many times: after a restart every id
#      is either absent and creatable or present and whole;
#   3. kill -9 of a shared-memory writer (cvr stream --shm) mid-publish and
#      of the daemon mid-PUT: the grid is at its last complete generation;
#   4. SIGTERM under load: every request in flight gets its whole 200.
# usage: faults.sh CVRD CVRT CVR WORKDIR   (bounded: ~40 s)
CVRD=$1 CVRT=$2 CVR=$3 WORK=$4
. "$(dirname "$0")/lib.sh"

# ---- 1. overlapping prefixes ------------------------------------------------
B_PREFIX="${PREFIX}x-"
start_daemon neighbour --shm-prefix "$B_PREFIX" --no-demo || { bad "start B"; finish; }
B_PID=$DPID B_URL=$URL
curl -s -o /dev/null -X POST "$B_URL/v1/grids" -d '{"id":"foo","generator":{"name":"box"}}'
check "B ($B_PREFIX) created foo as ${B_PREFIX}foo" test -e "/dev/shm/${B_PREFIX#/}foo"
start_daemon own --no-demo || { bad "start A"; finish; }
check "A ($PREFIX) does not take ${B_PREFIX}foo for its grid x-foo" \
    test -z "$(grep -E "re-attached grid 'x-foo'|refusing shared-memory segment /${PREFIX#/}x-foo" "$LOG")"
http GET /v1/grids
check "  A's listing does not show it" test "$CODE" = 200 -a "$("$CVRT" json "$WORK/body" grids.#)" = 0
http GET /v1/grids/x-foo
expect_error "  A: GET x-foo" 404 not_found
http DELETE /v1/grids/x-foo
expect_error "  A: DELETE x-foo" 404 not_found
check "  B's segment is still there" test -e "/dev/shm/${B_PREFIX#/}foo"
http POST /v1/grids -d '{"id":"x-foo","generator":{"name":"box"}}'
expect_error "  A: POST x-foo (the name is taken)" 409 already_exists id
code=$(curl -s -o /dev/null -w '%{http_code}' "$B_URL/v1/grids/foo")
check "  B still serves foo ($code)" test "$code" = 200
code=$(curl -s -o /dev/null -w '%{http_code}' -X POST "$B_URL/v1/grids/foo/render" -d '{"width":16,"height":16}')
check "  B still renders foo ($code)" test "$code" = 200
http POST /v1/grids -d '{"id":"bar","generator":{"name":"box"}}'
kill -TERM "$B_PID"; wait "$B_PID" 2>/dev/null
DPID_A=$DPID
start_daemon neighbour2 --shm-prefix "$B_PREFIX" --no-demo || { bad "restart B"; finish; }
check "B re-attaches its own foo after a restart" grep -q "re-attached grid 'foo'" "$LOG"
check "  and nothing of A's" test "$(grep -c "re-attached" "$LOG")" = 1
stop_daemon
DPID=$DPID_A; stop_daemon

# ---- 2. kill -9 during POST /v1/grids ---------------------------------------
# A 1M-vertex grid takes a few hundred ms to create: the kill lands before,
# during and after the segment is written.
N_POST=12
half=0
start_daemon post0 --no-demo || { bad "start"; finish; }
for i in $(seq 1 $N_POST); do
    curl -s -m 30 -o /dev/null -X POST "$URL/v1/grids" \
        -d "{\"id\":\"k$i\",\"generator\":{\"name\":\"warped_box\",\"dims\":[100,100,100]}}" &
    cpid=$!
    sleep "$(( (i * 97) % 900 / 1000 )).$(printf '%03d' $(( (i * 97) % 900 )))"
    kill -9 "$DPID"; wait "$DPID" 2>/dev/null; wait "$cpid" 2>/dev/null
    start_daemon "post$i" --no-demo || { bad "restart $i"; finish; }
    grep -q "never finished" "$LOG" && half=$((half + 1))
done
whole=0 absent=0 broken=0
for i in $(seq 1 $N_POST); do
    http GET "/v1/grids/k$i"
    if [ "$CODE" = 200 ]; then
        c=$(curl -s -o /dev/null -w '%{http_code}' -X POST "$URL/v1/grids/k$i/render" -d '{"width":16,"height":16}')
        if [ "$("$CVRT" json "$WORK/body" generation)" = 1 ] && [ "$c" = 200 ]; then whole=$((whole + 1)); else broken=$((broken + 1)); fi
    elif [ "$CODE" = 404 ]; then
        c=$(curl -s -o /dev/null -w '%{http_code}' -X POST "$URL/v1/grids" -d "{\"id\":\"k$i\",\"generator\":{\"name\":\"box\"}}")
        if [ "$c" = 201 ]; then absent=$((absent + 1)); else broken=$((broken + 1)); fi
    else
        broken=$((broken + 1))
    fi
done
echo "kill -9 during POST: $N_POST kills, $half caught mid-creation; $whole ids whole, $absent absent and creatable, $broken broken"
check "kill -9 mid-POST x$N_POST: every id whole or absent-and-creatable ($whole + $absent)" test "$broken" = 0 -a $((whole + absent)) = "$N_POST"
check "  no object of an unfinished creation left" test -z "$(ls /dev/shm | grep -F "${PREFIX#/}@new.")"
check "  nothing refused at start-up" test -z "$(grep -h "refusing" "$WORK"/post*.log)"

# ---- 3. kill -9 mid-publish (writer) and mid-PUT (daemon) ---------------------
http POST /v1/grids -d '{"id":"s","generator":{"name":"warped_box","dims":[60,60,60]}}'
check "a grid to stream into" test "$CODE" = 201
for round in 1 2 3; do
    "$CVR" --server "$URL" stream s --shm --frames 100000 --keep --size 16x16 -v >"$WORK/stream$round.out" 2>&1 &
    spid=$!
    ALL_PIDS+=("$spid")
    for _ in $(seq 1500); do [ "$(wc -l <"$WORK/stream$round.out")" -ge 3 ] && break; sleep 0.02; done
    sleep "0.0$round"
    kill -9 "$spid"; wait "$spid" 2>/dev/null
done
http GET /v1/grids/s
g=$("$CVRT" json "$WORK/body" generation)
check "after 3 writers killed mid-stream: the grid is at a published generation ($g)" test "$CODE" = 200 -a "${g:-0}" -gt 1
curl -s -o "$WORK/s.bin" -D "$WORK/s.hdrs" "$URL/v1/grids/s/vertices"
check "  its vertices are that generation's, whole" test "$(grep -i '^X-Cvr-Generation' "$WORK/s.hdrs" | tr -dc 0-9)" = "$g" \
    -a "$(stat -c %s "$WORK/s.bin")" = $((60 * 60 * 60 * 12))
http PUT /v1/grids/s/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/s.bin"
check "  the dead writer's lock is taken over: PUT -> generation $((g + 1))" test "$CODE" = 200 -a "$(jget generation)" = $((g + 1))
# the daemon killed in the middle of PUTs: the grid is at the last generation
# a PUT completed, and its vertices are those of that PUT
python3 - "$WORK" <<'EOF'
import struct, sys
n = 60 * 60 * 60
for k in (1, 2):
    with open(f"{sys.argv[1]}/v{k}.bin", "wb") as f:
        f.write(struct.pack(f"<{3*n}f", *([float(k)] * (3 * n))))
EOF
for round in 1 2 3 4 5; do
    ( for j in $(seq 1 200); do
        curl -s -o /dev/null -X PUT "$URL/v1/grids/s/vertices" -H 'Content-Type: application/octet-stream' \
             --data-binary @"$WORK/v$(( j % 2 + 1 )).bin" || break
      done ) &
    lpid=$!
    # at least one PUT of this round completed (bounded), then a little more
    g0=$(curl -s "$URL/v1/grids/s" | "$CVRT" json /dev/stdin generation 2>/dev/null)
    for _ in $(seq 300); do
        g1=$(curl -s "$URL/v1/grids/s" | "$CVRT" json /dev/stdin generation 2>/dev/null)
        [ "${g1:-0}" -gt "${g0:-0}" ] && break
        sleep 0.1
    done
    sleep "0.$((round * 7))"
    kill -9 "$DPID"; wait "$DPID" 2>/dev/null; wait "$lpid" 2>/dev/null
    start_daemon "put$round" --no-demo || { bad "restart"; finish; }
    curl -s -o "$WORK/s.bin" -D "$WORK/s.hdrs" "$URL/v1/grids/s/vertices"
    gh=$(grep -i '^X-Cvr-Generation' "$WORK/s.hdrs" | tr -dc 0-9)
    if cmp -s "$WORK/s.bin" "$WORK/v1.bin" || cmp -s "$WORK/s.bin" "$WORK/v2.bin"; then
        ok "kill -9 mid-PUT ($round): generation $gh, vertices exactly one PUT's"
    else
        bad "kill -9 mid-PUT ($round): generation $gh holds vertices of no single PUT"
    fi
done

# ---- 4. SIGTERM under load -------------------------------------------------------
http POST /v1/grids -d '{"id":"load","generator":{"name":"warped_box","dims":[40,40,40]}}'
render_for_ms load 1500 ',"sample_distance":0.004'   # ~1.5 s alone, on any build
slow=$RFM_JSON side=$RFM_SIDE
pids=()
for j in 1 2 3 4; do
    curl -s -m 60 -o "$WORK/term$j.png" -w '%{http_code}' -X POST "$URL/v1/render" -d "$slow" >"$WORK/term$j.code" &
    pids+=($!)
done
# a PUT whose body takes ~2 s to arrive: begun (its head is in) before the signal
curl -s -m 60 --limit-rate 1M -o "$WORK/termput.json" -w '%{http_code}' -X PUT "$URL/v1/grids/s/vertices" \
    -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/v1.bin" >"$WORK/termput.code" &
pids+=($!)
check "4 renders in flight" wait_metric '^cvrd_render_queue_depth 4'
# the PUT's connection is open too (4 renders + the PUT + this /metrics
# request): a loaded machine may start curl late; then its head a moment
check "  and the PUT's connection" wait_metric '^cvrd_connections \([6-9]\|[1-9][0-9]\)$'
sleep 0.3
kill -TERM "$DPID"
wait_daemon; rc=$?
for p in "${pids[@]}"; do wait "$p"; done
check "SIGTERM with 4 renders and a PUT in flight: exit 0" test "$rc" -eq 0
n200=0
for j in 1 2 3 4; do
    [ "$(cat "$WORK/term$j.code")" = 200 ] && [ "$("$CVRT" pnghash "$WORK/term$j.png" | cut -d' ' -f1)" = "${side}x${side}" ] && n200=$((n200 + 1))
done
check "  every render in flight got its whole 200 PNG ($n200 of 4)" test "$n200" = 4
check "  the PUT in flight got its 200 ($(cat "$WORK/termput.code"))" test "$(cat "$WORK/termput.code")" = 200
finish
