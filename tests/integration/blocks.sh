#!/bin/bash
# blocks.sh CVRD CVRT CVR WORK - grids of several blocks through curl, `cvr`
# and `cvrd render`: multi-block PLOT3D files written by `cvrt p3d` (a grid
# split into blocks with the split faces held by both neighbours, as
# multi-block files hold them; a concave, re-entrant grid; NASA's Blunt Fin
# split into 12) render equal to the single-block render of the unsplit
# grid within 1/255 per channel, for several cameras including an eye
# inside the grid.  GRID lists the blocks; PUT of every block's vertices
# (concatenated in block order) and of one block; `cvr stream --shm` through
# the per-block segments.  Bad input (a block index out of range, blocks
# whose fields differ, uploads of the wrong size for a block or for the
# concatenation): the documented 4xx JSON error, the previous generation
# intact.  Needs $CVR_DATA_DIR (lib.sh's need_data).
CVRD=$(realpath "$1") CVRT=$(realpath "$2") CVR=$(realpath "$3") WORK=$4
. "$(dirname "$0")/lib.sh"
need_data
D="$WORK/data"
mkdir -p "$D"
p3d() { "$CVRT" p3d "$@" || bad "cvrt p3d $*"; }
p3d warped_box 24 20 16 1 1 1 be noiblank "$D/wb1.xyz" "$D/wb1.q"
p3d warped_box 24 20 16 2 2 2 be noiblank "$D/wb8.xyz" "$D/wb8.q"
p3d concave_box 30 22 18 1 1 1 le noiblank "$D/cc1.xyz" "$D/cc1.q"
p3d concave_box 30 22 18 3 1 2 le noiblank "$D/cc6.xyz" "$D/cc6.q"
p3d concave_box 30 22 18 1 4 1 be noiblank "$D/cc4.xyz" "$D/cc4.q"
BF="$DATA/bluntfin"
p3d "file:$BF/bluntfinxyz.bin:$BF/bluntfinq.bin" 0 0 0 2 3 2 be noiblank "$D/bf12.xyz" "$D/bf12.q"
cp "$BF/bluntfinxyz.bin" "$BF/bluntfinq.bin" "$D/"
start_daemon blocks --data-dir "$D" || { bad "start"; finish; }

post() {   # post ID XYZ Q [EXTRA]: POST a PLOT3D grid (EXTRA: more plot3d members)
    http POST /v1/grids -H 'Content-Type: application/json' \
        -d "{\"id\":\"$1\",\"plot3d\":{\"xyz\":\"$2\",\"q\":\"$3\"${4:-}}}"
}
# ---- loading every block; GRID lists them --------------------------------------
post wb1 wb1.xyz wb1.q; expect_status "POST the single-block warped box" 201
post wb8 wb8.xyz wb8.q; expect_status "POST the 8-block warped box" 201
check "POST answers the GRID with 8 blocks" test "$(jget blocks.#)" = 8
http GET /v1/grids/wb8
check "GET: a grid of several blocks has no grid dims" eval '! jget dims >/dev/null'
check "GET: 8 blocks" test "$(jget blocks.#)" = 8
check "GET: vertices = the sum over the blocks (8925)" test "$(jget vertices)" = 8925
check "GET: block 0 is 13x11x9 with 1287 vertices" eval '[ "$(jget blocks.0.dims)" = "[13,11,9]" ] && [ "$(jget blocks.0.vertices)" = 1287 ]'
check "GET: block 7 is 12x10x8" test "$(jget blocks.7.dims)" = "[12,10,8]"
check "GET: block 7 has its bounds (6 numbers)" test "$(jget blocks.7.bounds.#)" = 6
check "GET: block 7's segment is {prefix}wb8@7" test "$(jget blocks.7.shm)" = "${PREFIX}wb8@7"
check "GET: block 0's segment is the grid's own name" eval '[ "$(jget blocks.0.shm)" = "${PREFIX}wb8" ] && [ "$(jget shm)" = "${PREFIX}wb8" ]'
# bounds_of_blocks: the grid's bounds are the min/max over its blocks'
bounds_of_blocks() {
    python3 -c 'import json, sys
g = json.load(open(sys.argv[1])); bs = [b["bounds"] for b in g["blocks"]]
sys.exit(not all(g["bounds"][a] == (min if a % 2 == 0 else max)(b[a] for b in bs) for a in range(6)))' "$WORK/body"
}
check "GET: the grid's bounds are the min/max of its blocks'" bounds_of_blocks
xmin0=$(jget bounds.0)
check "the segments exist in /dev/shm" eval 'ls /dev/shm/"${PREFIX#/}wb8" /dev/shm/"${PREFIX#/}wb8@7" >/dev/null'
gen_wb8=$(jget generation)
check "generation 1 after creation" test "$gen_wb8" = 1
http GET /v1/grids/wb1
check "GET: a single-block grid keeps dims [24,20,16] and lists its one block" eval '[ "$(jget dims)" = "[24,20,16]" ] && [ "$(jget blocks.#)" = 1 ] && [ "$(jget blocks.0.vertices)" = 7680 ]'
post wb8_3 wb8.xyz wb8.q ',"block":3'; expect_status "POST with \"block\": 3 loads that block alone" 201
check "  ... a single-block grid of block 3's dims [12,10,9]" eval '[ "$(jget dims)" = "[12,10,9]" ] && [ "$(jget blocks.#)" = 1 ]'
for p in cc1 cc6 cc4 bf12; do post $p $p.xyz $p.q; expect_status "POST $p" 201; done
post bf1 bluntfinxyz.bin bluntfinq.bin; expect_status "POST Blunt Fin (NASA, one block)" 201
http GET /v1/grids/bf12
check "Blunt Fin split: 12 blocks, 46002 vertices (split faces duplicated)" eval '[ "$(jget blocks.#)" = 12 ] && [ "$(jget vertices)" = 46002 ]'
check "Blunt Fin split: the density range of the file" eval '[ "$(jget field_ranges.density)" = "$(curl -s "$URL/v1/grids/bf1" | "$CVRT" json /dev/stdin field_ranges.density)" ]'

# ---- the split renders as the unsplit grid -------------------------------------
# maxdiff A B WHAT: the two PNGs differ by at most 1/255 in every channel
# but at ties (rays through an edge of a split face, where the blocks'
# triangles meet: at most 1 pixel in 1000, off by at most 8/255), and
# show something.
maxdiff() {
    local m n shown; m=$("$CVRT" pngmaxdiff "$1" "$2"); shown=$("$CVRT" pngalpha "$1")
    read -r mx n _ <<<"$m"
    if [ "$shown" -gt 500 ] && [ "$mx" -le 8 ] && [ "$((n * 1000))" -le "$shown" ] 2>/dev/null; then
        ok "$3 (max difference $mx, $n of $shown pixels above 1)"
    else bad "$3: max difference $m, $shown pixels shown"; fi
}
render() {   # render GRID OUT CAMERA [FIELD]
    http POST "/v1/grids/$1/render" -d "{\"width\":160,\"height\":140,\"field\":\"${4:-density}\",\"camera\":$3}"
    [ "$CODE" = 200 ] || bad "render $1 $3: $CODE $(head -c 300 "$WORK/body")"
    save "$2"
}
cams=('{"azimuth":0}' '{"azimuth":40,"elevation":25}' '{"azimuth":-110,"elevation":-35,"zoom":1.4}')
inside='{"position":[0.5,0.45,0.55],"focal_point":[0.9,0.8,0.7],"view_angle":70}'
i=0
for cam in "${cams[@]}" "$inside"; do
    i=$((i + 1))
    for pair in wb1:wb8 cc1:cc6 cc1:cc4; do
        a=${pair%%:*} b=${pair##*:}
        render "$a" "$a-$i.png" "$cam"; render "$b" "$b-$i.png" "$cam"
        maxdiff "$WORK/$a-$i.png" "$WORK/$b-$i.png" "$b renders as $a, camera $cam"
    done
done
for cam in '{"azimuth":30,"elevation":20}' '{"azimuth":-60,"elevation":10,"zoom":1.5}' \
           '{"position":[2,3,2.5],"focal_point":[6,4,2],"view_angle":80}'; do
    i=$((i + 1))
    render bf1 "bf1-$i.png" "$cam"; render bf12 "bf12-$i.png" "$cam"
    maxdiff "$WORK/bf1-$i.png" "$WORK/bf12-$i.png" "Blunt Fin in 12 blocks renders as the NASA file, camera $cam"
done
http POST /v1/grids/wb8/render -d '{"width":64,"height":64}'
check "render headers: the grid's generation" test "$(hdr X-Cvr-Generation)" = 1

# ---- cvrd render: inline multi-block sources -----------------------------------
inl() {   # inl SOURCE OUT: cvrd render of SOURCE (in $D) with a fixed camera
    echo "{\"grid\":$1,\"field\":\"density\",\"width\":150,\"height\":120,\"camera\":{\"azimuth\":35,\"elevation\":15}}" >"$WORK/inl.json"
    (cd "$D" && "$CVRD" render "$WORK/inl.json" -o "$WORK/$2" 2>"$WORK/inl.err") || bad "cvrd render $1: $(cat "$WORK/inl.err")"
}
inl '{"plot3d":{"xyz":"wb1.xyz","q":"wb1.q"}}' inl-wb1.png
inl '{"plot3d":{"xyz":"wb8.xyz","q":"wb8.q"}}' inl-wb8.png
maxdiff "$WORK/inl-wb1.png" "$WORK/inl-wb8.png" "cvrd render: the 8-block file renders as the single-block one"
inl '{"plot3d":{"xyz":"bf12.xyz","q":"bf12.q"}}' inl-bf12.png
inl '{"plot3d":{"xyz":"bluntfinxyz.bin","q":"bluntfinq.bin"}}' inl-bf1.png
maxdiff "$WORK/inl-bf1.png" "$WORK/inl-bf12.png" "cvrd render: Blunt Fin in 12 blocks renders as the NASA file"
http POST /v1/grids/wb8/render -d '{"width":150,"height":120,"field":"density","camera":{"azimuth":35,"elevation":15}}'
save srv-wb8.png
check "cvrd render and the daemon give the same pixels" test "$("$CVRT" pnghash "$WORK/srv-wb8.png")" = "$("$CVRT" pnghash "$WORK/inl-wb8.png")"
echo '{"grid":{"plot3d":{"xyz":"wb8.xyz","q":"wb8.q","block":8}}}' >"$WORK/inl.json"
(cd "$D" && "$CVRD" render "$WORK/inl.json" -o "$WORK/inl-bad.png" >"$WORK/out" 2>"$WORK/err"); rc=$?
check "cvrd render \"block\": 8 of 8 blocks: exit 1, one line naming the block" \
    eval '[ $rc -eq 1 ] && [ "$(grep -c . "$WORK/err")" -eq 1 ] && grep -q "block" "$WORK/err"'
echo '{"grid":{"blocks":[{"plot3d":{"xyz":"wb1.xyz","q":"wb1.q"}},{"plot3d":{"xyz":"wb1.xyz"}}]}}' >"$WORK/inl.json"
(cd "$D" && "$CVRD" render "$WORK/inl.json" -o "$WORK/inl-bad.png" >"$WORK/out" 2>"$WORK/err"); rc=$?
check "cvrd render of blocks whose fields differ: exit 1, one line" \
    eval '[ $rc -eq 1 ] && [ "$(grep -c . "$WORK/err")" -eq 1 ] && grep -q "blocks\[1\]" "$WORK/err"'

# ---- the vertices: every block's, concatenated; one block's --------------------
B3=$((1287 + 1188 + 1170))   # block 3's first vertex in the concatenation (blocks 0..2 before it)
http GET /v1/grids/wb8/vertices; save wb8.f32
check "GET vertices: every block's, 8925 x 12 bytes" test "$(stat -c %s "$WORK/wb8.f32")" = $((8925 * 12))
http GET /v1/grids/wb8/blocks/3/vertices; save wb8-3.f32
check "GET blocks/3/vertices: block 3's slice of the concatenation" \
    cmp -s "$WORK/wb8-3.f32" <(tail -c +$((B3 * 12 + 1)) "$WORK/wb8.f32" | head -c $((1080 * 12)))
http GET /v1/grids/wb8/blocks/3/fields/density; save wb8-3-rho.f32
http GET /v1/grids/wb8/fields/density; save wb8-rho.f32
check "GET blocks/3/fields/density: block 3's slice" \
    cmp -s "$WORK/wb8-3-rho.f32" <(tail -c +$((B3 * 4 + 1)) "$WORK/wb8-rho.f32" | head -c $((1080 * 4)))
"$CVRT" shift "$WORK/wb8.f32" "$WORK/wb8-moved.f32" 0.25 0 0
http PUT /v1/grids/wb8/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb8-moved.f32"
expect_status "PUT every block's vertices" 200
check "  ... the generation grows by one per block written (1 -> 9)" test "$(jget generation)" = 9
http GET /v1/grids/wb8
check "  ... every block is at its generation 2" eval '[ "$(jget blocks.0.generation)" = 2 ] && [ "$(jget blocks.7.generation)" = 2 ]'
check "  ... the bounds moved by 0.25 ($xmin0 -> $(jget bounds.0))" eval 'bounds_of_blocks && awk -v a="$(jget bounds.0)" -v b="$xmin0" "BEGIN { d = a - b - 0.25; exit !(d < 1e-6 && d > -1e-6) }"'
http GET /v1/grids/wb1/vertices; save wb1.f32
"$CVRT" shift "$WORK/wb1.f32" "$WORK/wb1-moved.f32" 0.25 0 0
http PUT /v1/grids/wb1/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb1-moved.f32"
fixed='{"position":[0.75,0.5,3.5],"focal_point":[0.75,0.5,0.5],"view_angle":35}'
render wb1 wb1-moved.png "$fixed"; render wb8 wb8-moved.png "$fixed"
maxdiff "$WORK/wb1-moved.png" "$WORK/wb8-moved.png" "moved the same way, the blocks render as the one-block grid"
# One block: block 3 back to where it was.
http PUT /v1/grids/wb8/blocks/3/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb8-3.f32"
expect_status "PUT blocks/3/vertices" 200
check "  ... the grid's generation + 1 (10)" test "$(jget generation)" = 10
http GET /v1/grids/wb8
check "  ... block 3 at its generation 3, the others at 2" eval '[ "$(jget blocks.3.generation)" = 3 ] && [ "$(jget blocks.2.generation)" = 2 ]'
http GET /v1/grids/wb8/vertices; save wb8-now.f32
check "  ... only block 3's part of the concatenation changed" eval '
    cmp -s <(head -c $((B3 * 12)) "$WORK/wb8-now.f32") <(head -c $((B3 * 12)) "$WORK/wb8-moved.f32") &&
    cmp -s <(tail -c +$((B3 * 12 + 1)) "$WORK/wb8-now.f32" | head -c $((1080 * 12))) "$WORK/wb8-3.f32" &&
    cmp -s <(tail -c +$((B3 * 12 + 1080 * 12 + 1)) "$WORK/wb8-now.f32") <(tail -c +$((B3 * 12 + 1080 * 12 + 1)) "$WORK/wb8-moved.f32")'
http PUT /v1/grids/wb8/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb8.f32"
expect_status "PUT the original vertices back" 200
http PUT /v1/grids/wb8/fields/extra -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb8-rho.f32"
expect_status "PUT a new field for every block (concatenated values)" 200
http GET /v1/grids/wb8
check "  ... every block has it" eval 'jget fields | grep -q extra'
g=$(jget generation)
http PUT /v1/grids/wb8/blocks/3/fields/extra -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/wb8-3-rho.f32"
expect_status "PUT blocks/3/fields/extra (an existing field, one block)" 200
check "  ... the grid's generation + 1" test "$(jget generation)" = $((g + 1))

# ---- walls on a patched interface: the shared cells found once per vertices ---
# cvrt p3dpatch: block 1's imax meets blocks 2..6 with gaps between them
# (more than 4 rectangles of shared cells).  The daemon finds where faces
# are shared once per version of the vertices and set of walls
# (cvrd_shared_faces_found_total), never reusing another version's: after a
# PUT that moves a block, and for a grid made anew under the same id, the
# walls are those of a grid that never rendered before.
p3dpatch() { "$CVRT" p3dpatch "$@" || bad "cvrt p3dpatch $*"; }
p3dpatch warped_box 25 19 10 9 0,2,4,6,8 "$D/comb.xyz" "$D/comb.q"
p3dpatch warped_box 25 19 10 9 0,2,4,6,7 "$D/comb7.xyz" "$D/comb7.q"
post comb comb.xyz comb.q; expect_status "POST a patched interface (a face meeting 5 blocks)" 201
post comb2 comb.xyz comb.q; expect_status "POST the same again as comb2" 201
post comb7 comb7.xyz comb7.q; expect_status "POST another patched interface (the last two blocks side by side)" 201
IK='{"face":"imax","color":[0.3,0.9,0.4]},{"face":"kmin","color":[0.9,0.8,0.2]}'
wrender() {   # wrender GRID OUT [SURFACES]: with walls (default: on imax and kmin)
    http POST "/v1/grids/$1/render" -d "{\"width\":160,\"height\":140,\"field\":\"density\",
      \"camera\":{\"azimuth\":-50,\"elevation\":25},\"surfaces\":[${3:-$IK}]}"
    [ "$CODE" = 200 ] || bad "render $1 with walls: $CODE $(head -c 300 "$WORK/body")"
    save "$2"
}
found() { curl -s "$URL/metrics" | sed -n 's/^cvrd_shared_faces_found_total //p'; }
f0=$(found)
wrender comb comb-1.png; wrender comb comb-2.png
check "two renders with the same walls: the shared cells found once ($f0 -> $(found))" test "$(found)" = $((f0 + 1))
check "  ... the same PNG" cmp -s "$WORK/comb-1.png" "$WORK/comb-2.png"
http GET /v1/grids/comb/fields/density; save comb-rho.f32
http PUT /v1/grids/comb/fields/density -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/comb-rho.f32"
expect_status "PUT comb's density (a new generation, the same vertices)" 200
wrender comb comb-3.png
check "  ... the shared cells are kept ($(found) found)" test "$(found)" = $((f0 + 1))
http GET /v1/grids/comb/blocks/4/vertices; save comb-4.f32
"$CVRT" shift "$WORK/comb-4.f32" "$WORK/comb-4-moved.f32" 0.02 0 0
for g in comb comb2; do
    http PUT /v1/grids/$g/blocks/4/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/comb-4-moved.f32"
    expect_status "PUT $g's block 4 moved off block 1's imax by 0.02 in x" 200
done
wrender comb comb-moved.png; wrender comb2 comb2-moved.png
check "  ... the shared cells of the moved vertices are found anew ($(found) found)" test "$(found)" = $((f0 + 3))
check "  ... comb's walls are comb2's, which never rendered before" cmp -s "$WORK/comb-moved.png" "$WORK/comb2-moved.png"
check "  ... and not the image before (a wall where block 4 was)" eval '! cmp -s "$WORK/comb-1.png" "$WORK/comb-moved.png"'
wrender comb7 comb7.png
http DELETE /v1/grids/comb; expect_status "DELETE comb" 204
post comb comb7.xyz comb7.q; expect_status "POST comb anew from the other file (generation 1 again)" 201
wrender comb comb-anew.png
check "  ... its walls are its own (comb7's), not the deleted grid's" cmp -s "$WORK/comb-anew.png" "$WORK/comb7.png"
check "  ... which differ from the first comb's" eval '! cmp -s "$WORK/comb-1.png" "$WORK/comb7.png"'
# other walls are looked for apart: kmin alone first, then imax too (block
# 1's imax shared in part: found for these walls, not taken from kmin's)
post combw comb.xyz comb.q; expect_status "POST the first comb again as combw" 201
f1=$(found)
wrender combw combw-k.png '{"face":"kmin","color":[0.9,0.8,0.2]}'; wrender combw combw-ik.png
check "other walls on the same vertices: found for each set ($f1 -> $(found))" test "$(found)" = $((f1 + 2))
check "  ... with imax too, the first comb's image" cmp -s "$WORK/combw-ik.png" "$WORK/comb-1.png"
wrender combw combw-k2.png '{"face":"kmin","color":[0.9,0.8,0.2]}'
check "  ... kmin alone again: kept ($(found) found), the same image" \
    eval '[ "$(found)" = $((f1 + 2)) ] && cmp -s "$WORK/combw-k.png" "$WORK/combw-k2.png"'
for g in comb comb2 comb7 combw; do http DELETE /v1/grids/$g; done

# ---- bad input: each a 4xx JSON error, nothing changed -------------------------
probe() {   # PROBE = generation, block generations, vertex bytes hash, render hash of wb8
    http GET /v1/grids/wb8; local g="$(jget generation) $(jget blocks.0.generation) $(jget blocks.7.generation)"
    http GET /v1/grids/wb8/vertices; local v; v=$(md5sum <"$WORK/body")
    http POST /v1/grids/wb8/render -d "{\"width\":64,\"height\":64,$fixed_camera}"
    PROBE="$g ${v%% *} $("$CVRT" pnghash "$WORK/body")"
}
probe; before=$PROBE
"$CVRT" floats $((8925 * 3 - 1)) 0.5 "$WORK/short.f32"
"$CVRT" floats $((1287 * 3)) 0.5 "$WORK/block0.f32"
"$CVRT" floats $((1080 * 3)) 0.5 "$WORK/block3.f32"
"$CVRT" floats $((8925 * 3)) nan "$WORK/nan.f32"
O='Content-Type: application/octet-stream'
http GET /v1/grids/wb8/blocks/8/vertices;          expect_error "GET blocks/8 of 8 blocks" 404 not_found block
http PUT /v1/grids/wb8/blocks/8/vertices -H "$O" --data-binary @"$WORK/block0.f32"
expect_error "PUT blocks/8 of 8 blocks" 404 not_found block
http PUT /v1/grids/wb1/blocks/1/vertices -H "$O" --data-binary @"$WORK/block0.f32"
expect_error "PUT blocks/1 of a single-block grid" 404 not_found block
http GET /v1/grids/wb8/blocks/x/vertices;          expect_error "GET blocks/x (not a number)" 400 invalid_argument block
http GET /v1/grids/wb8/blocks/99999/vertices;      expect_error "GET blocks/99999 (above the block limit)" 400 invalid_argument block
http GET /v1/grids/wb8/blocks/-1/vertices;         expect_error "GET blocks/-1" 400 invalid_argument block
http GET /v1/grids/nosuch/blocks/0/vertices;       expect_error "GET blocks/0 of no grid" 404 not_found id
http PUT /v1/grids/wb8/vertices -H "$O" --data-binary @"$WORK/short.f32"
expect_error "PUT vertices one float short of the concatenation" 400 size_mismatch vertices
check "  ... the message says the blocks are concatenated" eval 'jget error.message | grep -q "block order"'
http PUT /v1/grids/wb8/vertices -H "$O" --data-binary @"$WORK/block0.f32"
expect_error "PUT vertices: one block's worth for the whole grid" 400 size_mismatch vertices
http PUT /v1/grids/wb8/blocks/3/vertices -H "$O" --data-binary @"$WORK/block0.f32"
expect_error "PUT blocks/3/vertices with block 0's size" 400 size_mismatch vertices
http PUT /v1/grids/wb8/blocks/0/vertices -H "$O" --data-binary @"$WORK/wb8.f32"
expect_error "PUT blocks/0/vertices with every block's" 400 size_mismatch vertices
http PUT /v1/grids/wb8/vertices -H "$O" --data-binary @"$WORK/nan.f32"
expect_error "PUT vertices with NaN" 422 non_finite vertices
http PUT /v1/grids/wb8/blocks/3/fields/density -H "$O" --data-binary @"$WORK/wb8-rho.f32"
expect_error "PUT blocks/3/fields/density with every block's values" 400 size_mismatch values
http PUT /v1/grids/wb8/blocks/3/fields/brand_new -H "$O" --data-binary @"$WORK/wb8-3-rho.f32"
expect_error "PUT a new field for one block only" 404 not_found name
http POST /v1/grids/wb8/render -d '{"vertices":[0,0,0]}'
expect_error "inline vertices of the wrong size for the blocks" 400 size_mismatch vertices
post bad wb8.xyz wb8.q ',"block":8'
expect_error "POST \"block\": 8 of an 8-block file" 400 invalid_argument plot3d.block
http POST /v1/grids -d '{"id":"mix","blocks":[{"plot3d":{"xyz":"wb1.xyz","q":"wb1.q"}},{"plot3d":{"xyz":"wb1.xyz"}}]}'
expect_error "POST blocks whose field sets differ (Q file, none)" 400 invalid_argument "blocks[1]"
http POST /v1/grids -d '{"id":"mix","blocks":[{"generator":{"name":"box"}},{"plot3d":{"xyz":"wb1.xyz","q":"wb1.q"}}]}'
expect_error "POST blocks whose field sets differ (generator, PLOT3D)" 400 invalid_argument "blocks[1]"
http GET /v1/grids/mix; expect_status "  ... no grid was made" 404
check "  ... and no segment" eval '! ls /dev/shm/"${PREFIX#/}mix"* 2>/dev/null'
http POST /v1/grids -d '{"id":"wb8","generator":{"name":"box","blocks":[2,1,1]}}'
expect_error "POST an id that exists" 409 already_exists id
probe
check "after the bad input: same generations, vertices and pixels ($before)" test "$PROBE" = "$before"

# ---- cvr: load, grids, render, stream through the per-block segments ----------
export CVR_SERVER=$URL
"$CVR" load cw8 --plot3d wb8.xyz --q wb8.q >"$WORK/out" 2>&1
check "cvr load of the 8-block file: '8 blocks'" grep -q "^cw8 .*8 blocks" "$WORK/out"
"$CVR" load cw8b --plot3d wb8.xyz --q wb8.q --block 5 >"$WORK/out" 2>&1
check "cvr load --block 5: block 5 alone (12x11x8)" grep -q "^cw8b .*12x11x8" "$WORK/out"
"$CVR" load cw8c --plot3d wb8.xyz --q wb8.q --block 8 >"$WORK/out" 2>"$WORK/err"; rc=$?
check "cvr load --block 8: exit 1, one line, HTTP 400" eval '[ $rc -eq 1 ] && [ "$(grep -c . "$WORK/err")" -eq 1 ] && grep -q "HTTP 400" "$WORK/err"'
"$CVR" grids cw8 >"$WORK/out" 2>&1
check "cvr grids cw8 lists its 8 blocks" eval '[ "$(grep -c "^  block " "$WORK/out")" -eq 8 ] && grep -q "block 7 .*12x10x8, 960 vertices" "$WORK/out"'
"$CVR" render cw8 -o "$WORK/cvr-cw8.png" --size 150x120 --field density --azimuth 35 --elevation 15 >/dev/null 2>&1
check "cvr render of the blocks: the daemon's pixels" test "$("$CVRT" pnghash "$WORK/cvr-cw8.png")" = "$("$CVRT" pnghash "$WORK/srv-wb8.png")"
"$CVR" render cw8 -o "$WORK/before-stream.png" --size 100x100 >/dev/null 2>&1
for mode in shm http; do
    flag=""; [ $mode = shm ] && flag="--shm"
    g0=$(curl -s "$URL/v1/grids/cw8" | "$CVRT" json /dev/stdin generation)
    "$CVR" stream cw8 --frames 4 --size 100x100 --out "$WORK/frames-$mode" -v $flag >"$WORK/out" 2>"$WORK/err"; rc=$?
    check "cvr stream ($mode) of 8 blocks exits 0" test $rc -eq 0 || cat "$WORK/err"
    gens=$(grep -o "generation [0-9]*" "$WORK/out" | awk '{print $2}' | tr '\n' ' ')
    check "stream ($mode): 4 frames, each 8 generations on (one per block) from $g0: $gens" \
        awk -v g="$g0" '{ for (i = 1; i <= NF; i++) if ($i != g + 8 * i) exit 1; exit NF != 4 }' <<<"$gens"
    check "stream ($mode): consecutive frames differ" eval 'set -- "$WORK/frames-$mode"/frame-*.png; [ $# -eq 4 ] && ! cmp -s "$1" "$2" && ! cmp -s "$3" "$4"'
    "$CVR" render cw8 -o "$WORK/after-$mode.png" --size 100x100 >/dev/null 2>&1
    check "after stream ($mode) the blocks render as before" cmp -s "$WORK/before-stream.png" "$WORK/after-$mode.png"
done
"$CVR" delete cw8 >/dev/null 2>&1
check "cvr delete removes every block's segment" eval '! ls /dev/shm/"${PREFIX#/}cw8" /dev/shm/"${PREFIX#/}cw8@"* 2>/dev/null'

# ---- a restart re-attaches every block; what it cannot attach it refuses ---------
http POST /v1/grids -d '{"id":"old","generator":{"name":"box","dims":[4,4,4]}}'
http POST /v1/grids -d '{"id":"torn","generator":{"name":"box","dims":[9,4,4],"blocks":[3,1,1]}}'
http POST /v1/grids -d '{"id":"orph","generator":{"name":"box","dims":[9,4,4],"blocks":[2,1,1]}}'
http POST /v1/grids -d '{"id":"odd","generator":{"name":"box","dims":[9,4,4],"blocks":[2,1,1]}}'
stop_daemon; check "cvrd stops" test $? -eq 0
S="${PREFIX}"
"$CVRT" shmset "${S}old" 8 2                         # layout version 2 (before blocks)
rm -f /dev/shm/"${S#/}torn@1"                         # a block gone
rm -f /dev/shm/"${S#/}orph"                           # block 0 gone: block 1 belongs to no grid
"$CVRT" shmset "${S}odd" 1880 5                        # a group publish whose writer died midway
"$CVRT" shmset "${S}odd" 1876 999999999
start_daemon blocks2 --data-dir "$D" || { bad "restart"; finish; }
probe
check "after a restart: the same generations, vertices and pixels" test "$PROBE" = "$before"
check "  ... logged as a grid of 8 blocks" grep -q "re-attached grid 'wb8' (8 blocks" "$WORK/blocks2.log"
check "a version-2 segment is refused with a log line naming the version" \
    grep -q "refusing shared-memory segment ${S}old.*version" "$WORK/blocks2.log"
check "a grid with a block missing is refused" grep -q "refusing shared-memory segment .*torn" "$WORK/blocks2.log"
check "a block of no grid is removed" eval 'grep -q "removed ${S}orph@1" "$WORK/blocks2.log" && ! ls /dev/shm/"${S#/}orph@1" 2>/dev/null'
http GET /v1/grids/old;  expect_error "GET the refused version-2 grid" 404 not_found id
http POST /v1/grids -d '{"id":"old","generator":{"name":"box"}}'
expect_error "POST over the refused version-2 segment" 409 already_exists id
check "  ... the message says DELETE removes it" eval 'jget error.message | grep -q "DELETE /v1/grids/old"'
http DELETE /v1/grids/old; expect_status "DELETE the refused version-2 grid" 204
check "  ... its segment is gone" eval '! ls /dev/shm/"${S#/}old" 2>/dev/null'
http POST /v1/grids -d '{"id":"old","generator":{"name":"box","dims":[4,4,4]}}'
expect_status "  ... and the id can be created again" 201
http DELETE /v1/grids/torn; expect_status "DELETE the grid with a block missing" 204
check "  ... every block of it is gone" eval '! ls /dev/shm/"${S#/}torn" /dev/shm/"${S#/}torn@"* 2>/dev/null'
http GET /v1/grids/odd
check "a group word left odd by a dead writer: the grid is served" test "$CODE" = 200
http POST /v1/grids/odd/render -d '{"width":32,"height":32}'
check "  ... and renders at once" test "$CODE" = 200
finish
