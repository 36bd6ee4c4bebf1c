#!/bin/bash
# smoke.sh CVRD CVRT WORK - every endpoint of PROTOCOL §6 through curl, with
# each documented error; deform-and-render; the GET form; auth on and off;
# limits (body, queue, connections, timeout); static files; metrics;
# graceful shutdown; restart and kill -9 restart finding the grids again;
# refused foreign segments.  Needs $CVR_DATA_DIR (Blunt Fin via plot3d;
# lib.sh's need_data skips or fails without it).
CVRD=$1 CVRT=$2 WORK=$3
. "$(dirname "$0")/lib.sh"
need_data

# ---- command line ----------------------------------------------------------
"$CVRD" serve --help >"$WORK/help" 2>&1
check "serve --help exits 0" test $? -eq 0
for opt in --listen --data-dir --web-dir --threads --shm-prefix --token-file --max-queue \
           --max-body --max-vertices --max-connections --max-connections-per-ip --timeout \
           --header-timeout --body-timeout --insecure --log-level; do
    grep -q -- "$opt" "$WORK/help" || bad "--help lists $opt"
done
ok "--help lists every option"
# Every --help reads like a man page: synopsis, description, options, exit status, example.
for sub in "" serve render info bench; do
    "$CVRD" $sub --help >"$WORK/help" 2>&1
    rc=$?
    for sec in "^usage: cvrd" "^Exit status:" "^Example:"; do
        grep -q -- "$sec" "$WORK/help" || bad "cvrd $sub --help has '$sec'"
    done
    [ $rc -eq 0 ] || bad "cvrd $sub --help exits 0"
done
ok "cvrd, serve, render, info and bench --help: usage, exit status, example"
"$CVRD" serve --bogus >"$WORK/err" 2>&1
check "unknown option exits 2 with one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
"$CVRD" serve --listen 0.0.0.0:0 --shm-prefix "${PREFIX}x-" >"$WORK/err" 2>&1
rc=$?
check "non-loopback without token refused (exit 2, names --insecure)" \
    test $rc -eq 2 -a -n "$(grep -- '--insecure' "$WORK/err")"
"$CVRD" serve --threads 0 >"$WORK/err" 2>&1
check "--threads 0 refused (exit 2, one line)" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
# Strict option values: trailing junk is refused with one line, never cut off.
"$CVRD" bench --size 500x500junk >"$WORK/err" 2>&1
check "bench --size 500x500junk: exit 2, one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
"$CVRD" bench --views 2x >"$WORK/err" 2>&1
check "bench --views 2x: exit 2, one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
echo '{"grid":{"generator":{"name":"box","dims":[4,4,4]}},"width":8,"height":8}' >"$WORK/tiny.json"
"$CVRD" render "$WORK/tiny.json" -o "$WORK/tiny.png" --trace 1,2x >"$WORK/err" 2>&1
check "render --trace 1,2x: exit 2, one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
"$CVRD" render "$WORK/tiny.json" -o "$WORK/tiny.png" --tile 300 >"$WORK/err" 2>&1
check "render --tile 300: exit 2, one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1
"$CVRD" render "$WORK/tiny.json" -o "$WORK/tiny.png" --trace 1,2 >"$WORK/out" 2>"$WORK/err"
check "render --trace 1,2: exit 0, a PNG and a trace" test $? -eq 0 -a -s "$WORK/tiny.png" -a -s "$WORK/err"

# ---- proto/: the schemas are JSON, and name every error code of the table --------
SRC=${CVR_SOURCE_ROOT:-$(dirname "$0")/../..}
for f in "$SRC"/proto/schema/*.schema.json; do
    "$CVRT" json "$f" title >/dev/null || bad "$(basename "$f") is JSON with a title"
done
codes=$("$CVRT" json "$SRC/proto/schema/error.schema.json" properties.error.properties.code.enum)
for c in bad_json wrong_type missing_field unknown_key invalid_argument bad_camera bad_transfer_function \
         size_mismatch limit_exceeded unauthorized forbidden not_found method_not_allowed already_exists \
         payload_too_large unsupported_media_type non_finite bad_format overloaded; do
    case "$codes" in *"\"$c\""*) ;; *) bad "error.schema.json lists $c";; esac
    grep -q "\`$c\`" "$SRC/proto/API.md" || bad "API.md documents $c"
done
ok "schemas parse; error codes in error.schema.json and API.md"

# ---- a fresh daemon: demo grids ------------------------------------------------
mkdir -p "$WORK/web/sub"
echo '<!doctype html><title>t</title>' >"$WORK/web/index.html"
echo 'console.log(1)' >"$WORK/web/app.js"
echo 'body{}' >"$WORK/web/sub/s.css"
echo secret >"$WORK/web/.hidden"
echo outside >"$WORK/outside.txt"
ln -s "$WORK/outside.txt" "$WORK/web/link.txt"
start_daemon main --data-dir "$DATA" --web-dir "$WORK/web" --threads 2 || { bad "start"; finish; }

http GET /healthz
check "GET /healthz -> 200 {status: ok}" test "$CODE" = 200 -a "$(jget status)" = ok
conns=$(curl -s -o /dev/null -o /dev/null -w '%{num_connects} ' "$URL/healthz" "$URL/v1/grids")
check "keep-alive: two requests, one connection ($conns)" test "$conns" = "1 0 "
http GET /v1/grids
expect_status "GET /v1/grids" 200
ids=$(for i in $(seq 0 $(($(jget grids.#) - 1))); do jget grids.$i.id; done | tr '\n' ' ')
for g in box warped_box concave_box annulus blunt_fin delta_wing demo; do
    case " $ids " in *" $g "*) ;; *) bad "demo grid $g loaded (have: $ids)";; esac
done
ok "every generator and 'demo' are loaded: $ids"

http GET "/v1/render?grid=demo"
expect_status "GET /v1/render?grid=demo (fresh start)" 200
check "  is a 512x512 PNG" test "$("$CVRT" pnghash "$WORK/body" | cut -d' ' -f1)" = 512x512
check "  Content-Type image/png" test "$(hdr Content-Type)" = image/png
check "  shows something (alpha > 0 somewhere)" test "$("$CVRT" pngalpha "$WORK/body")" -gt 100
check "  X-Cvr-Generation: 1" test "$(hdr X-Cvr-Generation)" = 1
for h in Entry Traversal Composite Render Encode; do
    v=$(hdr X-Cvr-Time-$h)
    [[ "$v" =~ ^[0-9]+\.[0-9]+$ ]] || bad "X-Cvr-Time-$h is a number of ms (got '$v')"
done
ok "X-Cvr-Time-{Entry,Traversal,Composite,Render,Encode} present"
save demo.png

# The colour presets: the page's only source of them; each one renders.
http GET /v1/presets
expect_status "GET /v1/presets" 200
np=$(jget presets.#)
check "  at least the six of PROTOCOL §3 ($np)" test "${np:-0}" -ge 6
check "  Cool to Warm first: Diverging, 3 points of s r g b" \
    test "$(jget presets.0.name)" = "Cool to Warm" -a "$(jget presets.0.color_space)" = Diverging \
    -a "$(jget presets.0.rgb_points.#)" = 12
cp "$WORK/body" "$WORK/presets.json"
for i in $(seq 0 $((np - 1))); do
    name=$("$CVRT" json "$WORK/presets.json" "presets.$i.name")
    n=$("$CVRT" json "$WORK/presets.json" "presets.$i.rgb_points.#")
    [ $((n % 4)) -eq 0 ] && [ "$n" -ge 8 ] || bad "preset '$name' has s r g b points ($n numbers)"
    code=$(curl -s -m 60 -o /dev/null -w '%{http_code}' -G --data-urlencode "preset=$name" \
           "$URL/v1/render?grid=box&width=16&height=16")
    [ "$code" = 200 ] || bad "listed preset '$name' renders (got $code)"
done
ok "every listed preset renders by its name"
http POST /v1/presets -d '{}'
expect_error "POST /v1/presets" 405 method_not_allowed

http GET /v1/grids/demo
expect_status "GET /v1/grids/demo" 200
for k in id dims fields field_ranges bounds generation bytes; do jget "$k" >/dev/null || bad "GRID has $k"; done
check "GRID: dims [40,32,32], generation 1, bytes > 0" \
    test "$(jget dims)" = "[40,32,32]" -a "$(jget generation)" = 1 -a "$(jget bytes)" -gt 0
check "GRID: field_ranges has the first field" test -n "$(jget "field_ranges.$(jget fields.0)")"

# ---- the GET form ------------------------------------------------------------
http GET "/v1/render?grid=demo&width=200&height=120&field=linear&azimuth=40&elevation=20&zoom=1.3&preset=Viridis%20(matplotlib)"
expect_status "GET form with every parameter" 200
check "  200x120" test "$("$CVRT" pnghash "$WORK/body" | cut -d' ' -f1)" = 200x120
http GET "/v1/render?grid=demo&width=160&height=160"; save g0.png
http GET "/v1/render?grid=demo&width=160&height=160&azimuth=90"; save g90.png
http GET "/v1/render?grid=demo&width=160&height=160&preset=Grayscale"; save ggray.png
check "azimuth changes the image" test "$("$CVRT" pngdiff "$WORK/g0.png" "$WORK/g90.png")" -gt 100
check "preset changes the image" test "$("$CVRT" pngdiff "$WORK/g0.png" "$WORK/ggray.png")" -gt 100
http GET "/v1/render?grid=demo&width=160&height=160&shading=1"; save gshade.png
check "shading=1 changes the image" test "$("$CVRT" pngdiff "$WORK/g0.png" "$WORK/gshade.png")" -gt 100
http GET "/v1/render?grid=demo&width=160&height=160&shading=0"
check "shading=0 is the default image" test "$("$CVRT" pngdiff "$WORK/g0.png" "$WORK/body")" = 0
http GET "/v1/render?grid=demo&width=16&height=16&shading=yes"
expect_status "shading=yes is refused" 400
http GET "/v1/render?grid=demo&width=160&height=160"
check "same request, same pixels" test "$("$CVRT" pngdiff "$WORK/g0.png" "$WORK/body")" = 0
http HEAD "/v1/render?grid=demo&width=16&height=16"
expect_status "HEAD /v1/render" 200
http GET "/v1/render?grid=demo&colour=red"
expect_error "GET form: unknown parameter" 400 unknown_key colour
http GET "/v1/render?grid=demo&zoom=abc"
expect_error "GET form: zoom not a number" 400 wrong_type zoom
http GET "/v1/render?grid=demo&zoom=0"
expect_error "GET form: zoom 0" 400 bad_camera zoom
http GET "/v1/render?width=10"
expect_error "GET form: no grid" 400 missing_field grid
http GET "/v1/render?grid=nosuch"
expect_error "GET form: unknown grid" 404 not_found

# ---- POST /v1/grids ------------------------------------------------------------
http POST /v1/grids -H 'Content-Type: application/json' -d '{"id":"b2","generator":{"name":"box","dims":[8,8,8]}}'
expect_status "POST /v1/grids generator" 201
check "  Location: /v1/grids/b2" test "$(hdr Location)" = /v1/grids/b2
check "  GRID dims [8,8,8] generation 1" test "$(jget dims)" = "[8,8,8]" -a "$(jget generation)" = 1
check "  segment ${PREFIX}b2 exists" test -e "/dev/shm/${PREFIX#/}b2"
http POST /v1/grids -d '{"id":"b2","generator":{"name":"box"}}'
expect_error "POST existing id" 409 already_exists id
http POST /v1/grids -d '{"id":"bluntfin","plot3d":{"xyz":"bluntfin/bluntfinxyz.bin","q":"bluntfin/bluntfinq.bin"}}'
expect_status "POST /v1/grids plot3d Blunt Fin (--data-dir)" 201
check "  40x32x32 with density..velocity_magnitude" \
    test "$(jget dims)" = "[40,32,32]" -a -n "$(jget field_ranges.density)" -a -n "$(jget field_ranges.velocity_magnitude)"
check "  density range [0.1926, 4.9775]" test "$(jget field_ranges.density)" = "[0.1926,4.9775]"
if [ -f "$DATA/lox-post/postxyz.bin" ]; then
    http POST /v1/grids -d '{"id":"lox","plot3d":{"xyz":"lox-post/postxyz.bin","q":"lox-post/postq.bin"}}'
    check "POST plot3d LOX Post (IBLANK): 38x76x38, blanked" test "$CODE" = 201 -a "$(jget dims)" = "[38,76,38]" -a "$(jget blanked)" = true
    http GET "/v1/render?grid=lox&field=velocity_magnitude&width=128&height=128"
    check "  renders velocity_magnitude with its holes" test "$CODE" = 200 -a "$("$CVRT" pngalpha "$WORK/body")" -gt 100
    http DELETE /v1/grids/lox
else
    bad "CVR_DATA_DIR has lox-post/postxyz.bin"
fi
http POST /v1/grids -d '{"id":"holey","generator":{"name":"box","dims":[10,10,10],"hole":true}}'
check "generator with hole: blanked" test "$CODE" = 201 -a "$(jget blanked)" = true
http POST /v1/grids/holey/render -d '{"width":48,"height":48}'; save holey.png
http POST /v1/grids -d '{"id":"solid","generator":{"name":"box","dims":[10,10,10]}}'
http POST /v1/grids/solid/render -d '{"width":48,"height":48}'
check "  the hole shows in the image (vs the solid box)" test "$("$CVRT" pngdiff "$WORK/holey.png" "$WORK/body")" -gt 10
http POST /v1/grids -d '{"id":"bf_noq","plot3d":{"xyz":"./bluntfin/../bluntfin/bluntfinxyz.bin","iblank":"ignore"}}'
expect_status "POST plot3d without q (dot segments inside the data dir)" 201
http GET "/v1/render?grid=bf_noq"
expect_error "render a grid without fields" 404 not_found field
http POST /v1/grids -d '{"id":"empty","dims":[4,4,4],"fields":["a","b"]}'
expect_status "POST /v1/grids empty (dims + fields)" 201
check "  fields [a,b]" test "$(jget fields)" = '["a","b"]'
http POST /v1/grids -d '{"id":"x","plot3d":{"xyz":"../../etc/passwd"}}'
expect_error "plot3d path traversal" 403 forbidden plot3d.xyz
ln -s /etc/hostname "$WORK/evil-link" 2>/dev/null
http POST /v1/grids -d "{\"id\":\"x\",\"plot3d\":{\"xyz\":\"$WORK/evil-link\"}}"
expect_error "plot3d absolute path outside" 403 forbidden plot3d.xyz
http POST /v1/grids -d '{"id":"x","plot3d":{"xyz":"bluntfin/nope.bin"}}'
expect_error "plot3d missing file" 404 not_found plot3d.xyz
http POST /v1/grids -d '{"id":"x","plot3d":{"xyz":"README.md"}}'
expect_error "plot3d file that is not PLOT3D" 422 bad_format

# ---- vertices and fields ---------------------------------------------------------
http GET /v1/grids/box/vertices
expect_status "GET vertices" 200
check "  3 x 4096 float32, X-Cvr-Generation 1" test "$(stat -c %s "$WORK/body")" = 49152 -a "$(hdr X-Cvr-Generation)" = 1
save box.bin
"$CVRT" shift "$WORK/box.bin" "$WORK/box_dx.bin" 0.3 0 0
"$CVRT" shift "$WORK/box.bin" "$WORK/box_dy.bin" 0 -0.25 0
"$CVRT" tojson "$WORK/box_dy.bin" vertices "$WORK/box_dy.json"

req="{\"width\":96,\"height\":96,$fixed_camera}"
http POST /v1/grids/box/render -d "$req"; save r_g1.png
expect_status "POST /v1/grids/box/render" 200
http PUT /v1/grids/box/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/box_dx.bin"
check "PUT vertices (binary) -> 200 generation 2" test "$CODE" = 200 -a "$(jget generation)" = 2
http GET /v1/grids/box
check "  GRID generation 2, bounds moved by 0.3" test "$(jget generation)" = 2 -a "$(jget bounds.0)" = 0.3 -a "$(jget bounds.1)" = 1.3
http GET /v1/grids/box/vertices
check "  GET vertices returns what was PUT" cmp -s "$WORK/body" "$WORK/box_dx.bin"
http POST /v1/grids/box/render -d "$req"; save r_g2.png
check "deform and render: generation 2 in the header" test "$(hdr X-Cvr-Generation)" = 2
check "deform and render: the image changed" test "$("$CVRT" pngdiff "$WORK/r_g1.png" "$WORK/r_g2.png")" -gt 50
http PUT /v1/grids/box/vertices -H 'Content-Type: application/json' --data-binary @"$WORK/box_dy.json"
check "PUT vertices (JSON) -> generation 3" test "$CODE" = 200 -a "$(jget generation)" = 3
http POST /v1/render -d "{\"grid\":\"box\",\"width\":96,\"height\":96,$fixed_camera}"; save r_g3.png
check "POST /v1/render by id: generation 3, differs from 1 and 2" \
    test "$(hdr X-Cvr-Generation)" = 3 -a "$("$CVRT" pngdiff "$WORK/r_g3.png" "$WORK/r_g2.png")" -gt 50
http PUT /v1/grids/box/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/box.bin"
http POST /v1/grids/box/render -d "$req"
check "original vertices back: generation 4, same pixels as generation 1" \
    test "$(hdr X-Cvr-Generation)" = 4 -a "$("$CVRT" pngdiff "$WORK/r_g1.png" "$WORK/body")" = 0
# inline vertices: deformation and render in one round trip
# (built in a file: 12288 numbers are too long for one argument)
{ printf '{"width":96,"height":96,%s,' "$fixed_camera"; tail -c +2 "$WORK/box_dy.json"; } >"$WORK/inline.json"
{ printf '{"width":96,"height":96,"field":"nope",%s,' "$fixed_camera"; tail -c +2 "$WORK/box_dy.json"; } >"$WORK/inline_bad.json"
http POST /v1/grids/box/render --data-binary @"$WORK/inline.json"
check "inline vertices: generation 5 rendered, pixels of the dy shape" \
    test "$CODE" = 200 -a "$(hdr X-Cvr-Generation)" = 5 -a "$("$CVRT" pngdiff "$WORK/r_g3.png" "$WORK/body")" = 0
http GET /v1/grids/box
check "  the grid keeps generation 5" test "$(jget generation)" = 5
http POST /v1/grids/box/render --data-binary @"$WORK/inline_bad.json"
expect_error "inline vertices with a bad field" 404 not_found field
http GET /v1/grids/box
check "  ... applied nothing (still generation 5)" test "$(jget generation)" = 5

# multipart: the JSON request + the vertices as a binary part (no decimals)
printf '{"width":96,"height":96,%s}' "$fixed_camera" >"$WORK/mp_req.json"
http POST /v1/grids/box/render -F "request=@$WORK/mp_req.json;type=application/json" \
    -F "vertices=@$WORK/box_dx.bin;type=application/octet-stream"
check "multipart deform-and-render: generation 6, pixels of the dx shape" \
    test "$CODE" = 200 -a "$(hdr X-Cvr-Generation)" = 6 -a "$("$CVRT" pngdiff "$WORK/r_g2.png" "$WORK/body")" = 0
"$CVRT" floats 12288 nan "$WORK/nan.bin"
http POST /v1/grids/box/render -F "request=@$WORK/mp_req.json" -F "vertices=@$WORK/nan.bin"
expect_error "multipart with NaN vertices" 422 non_finite vertices[0]
http POST /v1/grids/box/render -F "request=@$WORK/mp_req.json" -F "colour=red"
expect_error "multipart with an unknown part" 400 unknown_key colour
http GET /v1/grids/box
check "  ... changed nothing (generation 6)" test "$(jget generation)" = 6

# Inline vertices resolve once, before anything is published: the default
# camera frames the new positions (same image as PUT, then render), and a
# request that fails with them applies nothing.
http POST /v1/grids -d '{"id":"once","generator":{"name":"warped_box","dims":[10,9,8]}}'
expect_status "POST /v1/grids once" 201
curl -s "$URL/v1/grids/once/vertices" -o "$WORK/once.bin"
"$CVRT" shift "$WORK/once.bin" "$WORK/once_far.bin" 3 1 0
"$CVRT" tojson "$WORK/once_far.bin" vertices "$WORK/once_far.json"
http PUT /v1/grids/once/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/once_far.bin"
http POST /v1/grids/once/render -d '{"width":64,"height":64,"camera":{"azimuth":30}}'; save once_put.png
http PUT /v1/grids/once/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/once.bin"
{ printf '{"width":64,"height":64,"camera":{"azimuth":30},'; tail -c +2 "$WORK/once_far.json"; } >"$WORK/once_inline.json"
http POST /v1/grids/once/render --data-binary @"$WORK/once_inline.json"
check "inline vertices, default camera: generation 4, the image of PUT then render" \
    test "$CODE" = 200 -a "$(hdr X-Cvr-Generation)" = 4 -a "$("$CVRT" pngdiff "$WORK/once_put.png" "$WORK/body")" = 0
{ printf '{"width":64,"height":64,"camera":{"elevation":90},'; tail -c +2 "$WORK/once_far.json"; } >"$WORK/once_badcam.json"
http POST /v1/grids/once/render --data-binary @"$WORK/once_badcam.json"
expect_error "inline vertices with a degenerate camera" 400 bad_camera camera.view_up
{ printf '{"width":64,"height":64,"transfer_function":{"range":[2,1]},'; tail -c +2 "$WORK/once_far.json"; } >"$WORK/once_badtf.json"
http POST /v1/grids/once/render --data-binary @"$WORK/once_badtf.json"
expect_error "inline vertices with a bad transfer function" 400 bad_transfer_function transfer_function.range
http GET /v1/grids/once
check "  ... applied nothing (still generation 4)" test "$(jget generation)" = 4
http DELETE /v1/grids/once

"$CVRT" floats 4096 2.5 "$WORK/f.bin"
http PUT /v1/grids/box/fields/scalar -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/f.bin"
check "PUT fields/scalar (replace) -> generation 7" test "$CODE" = 200 -a "$(jget generation)" = 7
http GET /v1/grids/box
check "  range [2.5, 2.5]" test "$(jget field_ranges.scalar)" = "[2.5,2.5]"
http PUT /v1/grids/box/fields/extra -H 'Content-Type: application/json' -d "{\"values\":[$(seq -s, 1 4096)]}"
check "PUT fields/extra (add, JSON) -> generation 8" test "$CODE" = 200 -a "$(jget generation)" = 8
http GET /v1/grids/box
check "  fields now scalar, linear, extra; range [1, 4096]" \
    test "$(jget fields)" = '["scalar","linear","extra"]' -a "$(jget field_ranges.extra)" = "[1.0,4096.0]"
http GET /v1/grids/box/fields/scalar
check "GET fields/scalar returns what was PUT" cmp -s "$WORK/body" "$WORK/f.bin"
http GET "/v1/grids/box/fields/extra/histogram?bins=8"
check "histogram: 8 bins of 512" test "$CODE" = 200 -a "$(jget counts)" = "[512,512,512,512,512,512,512,512]"
http GET "/v1/grids/box/fields/extra/histogram?bins=0"
expect_error "histogram bins=0" 400 invalid_argument bins
http GET "/v1/render?grid=box&field=extra&width=32&height=32"
expect_status "render the added field" 200
http GET /v1/grids/box/fields/nope
expect_error "GET unknown field" 404 not_found
http PUT /v1/grids/box/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/f.bin"
expect_error "PUT vertices: wrong length" 400 size_mismatch vertices
http PUT /v1/grids/box/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/nan.bin"
expect_error "PUT vertices: NaN" 422 non_finite vertices
http PUT /v1/grids/box/vertices -H 'Content-Type: text/csv' --data-binary @"$WORK/box.bin"
expect_error "PUT vertices: text/csv" 415 unsupported_media_type
http GET /v1/grids/box
check "failed uploads changed nothing (generation 8)" test "$(jget generation)" = 8

# ---- delete --------------------------------------------------------------------
http DELETE /v1/grids/b2
check "DELETE /v1/grids/b2 -> 204, no body" test "$CODE" = 204 -a ! -s "$WORK/body"
check "  segment unlinked" test ! -e "/dev/shm/${PREFIX#/}b2"
http GET /v1/grids/b2
expect_error "GET deleted grid" 404 not_found id
http DELETE /v1/grids/b2
expect_error "DELETE again" 404 not_found id
http PATCH /v1/grids/box
expect_error "PATCH /v1/grids/box" 405 method_not_allowed
check "  Allow header" test "$(hdr Allow)" = "GET, HEAD, DELETE"
http GET /v1/grids/bad%20id
expect_error "bad id in the path" 400 invalid_argument id
http GET /v1/nowhere
expect_error "unknown API path" 404 not_found

# ---- static files -----------------------------------------------------------
http GET /
check "GET / -> index.html as text/html" test "$CODE" = 200 -a "$(hdr Content-Type)" = "text/html; charset=utf-8"
http GET /app.js
check "GET /app.js -> text/javascript" test "$CODE" = 200 -a "$(hdr Content-Type)" = "text/javascript; charset=utf-8"
http GET /sub/s.css
check "GET /sub/s.css -> text/css" test "$CODE" = 200 -a "$(hdr Content-Type)" = "text/css; charset=utf-8"
http GET /../outside.txt --path-as-is
check "GET /../outside.txt (traversal) -> 404" test "$CODE" = 404
http GET /%2e%2e/outside.txt --path-as-is
check "GET /%2e%2e/outside.txt -> 404" test "$CODE" = 404
http GET /link.txt
check "GET symlink leaving the web dir -> 404" test "$CODE" = 404
http GET /.hidden
check "GET hidden file -> 404" test "$CODE" = 404

# ---- metrics -------------------------------------------------------------------
http GET /metrics
expect_status "GET /metrics" 200
check "  text/plain Prometheus" test "$(hdr Content-Type)" = "text/plain; version=0.0.4; charset=utf-8"
m() { grep -E "^$1 " "$WORK/body" | awk '{print $2}'; }
check "  requests by endpoint and status" test "$(m 'cvrd_requests_total\{endpoint="render_get",status="200"\}')" -ge 5
check "  errors are counted too" test -n "$(m 'cvrd_requests_total\{endpoint="grids_create",status="409"\}')"
check "  latency histogram" test "$(m 'cvrd_render_duration_seconds_count')" -ge 10
check "  per-phase totals" test -n "$(m 'cvrd_render_phase_seconds_total\{phase="traversal"\}')"
check "  tiles rendered" test "$(m cvrd_tiles_rendered_total)" -ge 10
check "  queue depth 0 now" test "$(m cvrd_render_queue_depth)" = 0
ngr=$(curl -s "$URL/v1/grids" >"$WORK/body2" && "$CVRT" json "$WORK/body2" grids.#)
check "  grids gauge = $ngr" test "$(m cvrd_grids)" = "$ngr"
check "  shm bytes > 1 MB" test "$(m cvrd_shm_bytes)" -gt 1000000

# ---- limits: queue, hang-up cancel, connections, timeout, body ------------------
# A render of ~6 s on this daemon (one render thread): compositing sub-steps
# dominate, so it stays slow however fast the traversal becomes.
stop_daemon; check "SIGTERM: exit 0" test $? -eq 0
check "  log says the grids stay" grep -q "grids stay in shared memory" "$LOG"
start_daemon limits --threads 1 --max-queue 1 --max-connections 3 --timeout 4 --max-body 4096 || { bad "start"; finish; }
render_for_ms delta_wing 6000 ',"sample_distance":0.01'
slow=$RFM_JSON slow_side=$RFM_SIDE
curl -s -m 60 -o "$WORK/slow.png" -w '%{http_code}' -X POST "$URL/v1/render" -d "$slow" >"$WORK/slow.code" &
cpid=$!
wait_metric '^cvrd_render_queue_depth 1'
http POST /v1/render -d '{"grid":"box","width":8,"height":8}'
kill "$cpid" 2>/dev/null; wait "$cpid" 2>/dev/null   # then the client hangs up mid-render
expect_error "second render while the queue (max 1) is full" 503 overloaded
check "  Retry-After" test -n "$(hdr Retry-After)"
check "  names the limit max_queue" test "$(jget error.limit)" = max_queue
wait_metric '^cvrd_renders_total{result="canceled"} 1'
check "client hang-up cancels the render" curl -s "$URL/metrics" -o "$WORK/m2"
check "  counted as canceled" grep -q '^cvrd_renders_total{result="canceled"} 1' "$WORK/m2"
check "  logged as 499" grep -q 'POST /v1/render 499' "$LOG"
http POST /v1/render -d '{"grid":"box","width":8,"height":8}'
expect_status "queue free again after the cancel" 200
head -c 5000 /dev/zero >"$WORK/big"
http POST /v1/render --data-binary @"$WORK/big"
expect_error "body over --max-body 4096" 413 payload_too_large
check "  names the limit max_body" test "$(jget error.limit)" = max_body
# Three connections with a request head in and its body still to come
# (busy: never displaced by a newcomer), then a 4th and a 5th over the
# limit.  (Writes go through subshells: a write to a socket the daemon
# already closed must not SIGPIPE this script.)
body='{"grid":"box","width":8,"height":8}'
head="POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: ${#body}\r\n\r\n"
exec 3<>/dev/tcp/127.0.0.1/"$PORT"; exec 4<>/dev/tcp/127.0.0.1/"$PORT"; exec 5<>/dev/tcp/127.0.0.1/"$PORT"
for fd in 3 4 5; do ( printf "$head" >&$fd ) 2>/dev/null; done
sleep 0.2
exec 6<>/dev/tcp/127.0.0.1/"$PORT"
( printf 'GET /healthz HTTP/1.1\r\nHost: x\r\n' >&6 ) 2>/dev/null   # its head, but not all of it
http GET /v1/grids
expect_error "4th connection over --max-connections 3" 503 overloaded
check "  names the limit max_connections" test "$(jget error.limit)" = max_connections
# on a connection opened within the limit: the body of its request, and a
# second request after it, while the 5th connection is still open
( printf '%s' "$body" >&4; printf 'GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n' >&4 ) 2>/dev/null
timeout 10 cat <&4 | grep -ao 'HTTP/1\.1 [0-9]*' >"$WORK/open.status"
check "  requests on a connection opened within the limit -> 200, 200 ($(tr '\n' ' ' <"$WORK/open.status"))" \
    test "$(grep -c ' 200' "$WORK/open.status")" = 2
( printf '\r\n' >&6 ) 2>/dev/null
st=$(timeout 5 head -1 <&6 | tr -d '\r')
check "  the 5th connection, opened over it, is not served (${st:-closed})" test -z "$(grep ' 200' <<<"$st")"
exec 6<&-
exec 3<&- 4<&- 5<&-
sleep 1
# a client that never finishes its request head is dropped by --timeout
t0=$(date +%s%N)
exec 3<>/dev/tcp/127.0.0.1/"$PORT"
( printf 'GET /healthz HTTP/1.1\r\nHost: x\r\n' >&3 ) 2>/dev/null
timeout 15 cat <&3 >/dev/null
t1=$(date +%s%N)
check "a stalled client is dropped by --timeout 4 (took $(((t1 - t0) / 1000000)) ms)" test $(((t1 - t0) / 1000000)) -lt 8000
exec 3<&-
http GET /healthz
expect_status "connections free again" 200
# graceful shutdown: a render in flight completes
curl -s -m 60 -o "$WORK/slow.png" -w '%{http_code}' -X POST "$URL/v1/render" -d "$slow" >"$WORK/slow.code" &
cpid=$!
wait_metric '^cvrd_render_queue_depth 1'
kill -TERM "$DPID"
# the listening socket closes once the signal is taken: wait for that (bounded)
for _ in $(seq 100); do
    code=$(curl -s -m 5 -o /dev/null -w '%{http_code}' "$URL/healthz")
    [ "$code" = 000 ] && break
    sleep 0.1
done
check "during shutdown new connections are refused (got '$code')" test "$code" = 000
wait_daemon; rc=$?
wait "$cpid"
check "SIGTERM during a render: exit 0" test $rc -eq 0
check "  the render in flight still got its 200 PNG" test "$(cat "$WORK/slow.code")" = 200 -a "$("$CVRT" pnghash "$WORK/slow.png" | cut -d' ' -f1)" = "${slow_side}x${slow_side}"

# ---- restart: the grids are found again -------------------------------------
start_daemon again --data-dir "$DATA" || { bad "restart"; finish; }
check "restart: log re-attaches box" grep -q "re-attached grid 'box'" "$LOG"
check "  demo grids not re-created" test -z "$(grep 'created demo grid' "$LOG")"
http GET /v1/grids/box
check "  box still at generation 8 with 3 fields" test "$(jget generation)" = 8 -a "$(jget fields.2)" = extra
http GET /v1/grids/bluntfin
check "  bluntfin (plot3d) still there" test "$CODE" = 200 -a "$(jget dims)" = "[40,32,32]"
http POST /v1/grids/box/render -d "{\"width\":96,\"height\":96,\"field\":\"linear\",$fixed_camera}"
expect_status "  renders after restart" 200
# a second daemon on the same prefix is refused
"$CVRD" serve --listen 127.0.0.1:0 --shm-prefix "$PREFIX" --no-demo >"$WORK/second.log" 2>&1
check "second daemon on the same prefix refused" test $? -ne 0 -a -n "$(grep 'another cvrd' "$WORK/second.log")"

# crash: kill -9 in the middle of a render, then restart
http POST /v1/grids -d '{"id":"victim","generator":{"name":"box"}}'
expect_status "a grid to damage while the daemon is down" 201
curl -s -m 60 -o /dev/null -X POST "$URL/v1/render" -d "$slow" &
cpid=$!
wait_metric '^cvrd_render_queue_depth 1'
kill -9 "$DPID"; wait "$DPID" 2>/dev/null; wait "$cpid" 2>/dev/null
printf 'not a cvr segment, just some bytes' >"/dev/shm/${PREFIX#/}foreign"
# one of our own segments damaged while no daemon ran: header intact, size wrong
truncate -s 8192 "/dev/shm/${PREFIX#/}victim"
start_daemon crash || { bad "restart after kill -9"; finish; }
check "after kill -9: grids re-attached" grep -q "re-attached grid 'delta_wing'" "$LOG"
check "  the foreign object is left alone with one log line" test "$(grep -c "ignoring shared-memory object /${PREFIX#/}foreign" "$LOG")" = 1
check "  our damaged segment is refused with one log line" test "$(grep -c "refusing shared-memory segment /${PREFIX#/}victim" "$LOG")" = 1
http GET /v1/grids/foreign
expect_error "  GET the foreign id" 404 not_found
http GET /v1/grids/victim
expect_error "  GET the refused id" 404 not_found
http POST /v1/grids -d '{"id":"foreign","generator":{"name":"box"}}'
expect_error "  POST over the foreign object" 409 already_exists id
http POST /v1/grids -d '{"id":"victim","generator":{"name":"box"}}'
expect_error "  POST over the refused segment" 409 already_exists id
# The render killed above held a reader reference on delta_wing's front
# slot; the second update writes exactly that slot, so it would wait for
# the dead render if the start-up had not reset the reader counts.
curl -s "$URL/v1/grids/delta_wing/vertices" -o "$WORK/dw.bin"
http PUT /v1/grids/delta_wing/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/dw.bin"
check "  PUT delta_wing after the crash: generation 2" test "$CODE" = 200 -a "$(jget generation)" = 2
t0=$(date +%s%N)
http PUT /v1/grids/delta_wing/vertices -H 'Content-Type: application/octet-stream' --data-binary @"$WORK/dw.bin"
t1=$(date +%s%N)
check "  second PUT (the slot of the killed render): generation 3 in $(((t1 - t0) / 1000000)) ms" \
    test "$CODE" = 200 -a "$(jget generation)" = 3 -a $(((t1 - t0) / 1000000)) -lt 2000
http GET /v1/grids/box
check "  box still generation 8" test "$(jget generation)" = 8
http DELETE /v1/grids/victim
check "  DELETE removes the refused segment" test "$CODE" = 204 -a ! -e "/dev/shm/${PREFIX#/}victim"
http DELETE /v1/grids/foreign
check "  DELETE leaves the foreign object alone (404)" test "$CODE" = 404 -a -e "/dev/shm/${PREFIX#/}foreign"
stop_daemon

# ---- auth ------------------------------------------------------------------------
printf 'sekrit-token-123\n' >"$WORK/token"
start_daemon auth --token-file "$WORK/token" --web-dir "$WORK/web" || { bad "start with token"; finish; }
http GET /healthz
expect_status "auth: /healthz needs no token" 200
http GET /
expect_status "auth: the static page needs no token" 200
http GET /v1/grids
expect_error "auth: no token" 401 unauthorized
check "  WWW-Authenticate: Bearer" test -n "$(hdr WWW-Authenticate | grep Bearer)"
http GET /v1/grids -H 'Authorization: Bearer wrong-token-000'
expect_error "auth: wrong token" 401 unauthorized
http GET /v1/grids -H 'Authorization: Basic c2Vrcml0'
expect_error "auth: wrong scheme" 401 unauthorized
http GET /metrics
expect_error "auth: /metrics needs the token" 401 unauthorized
http GET /v1/presets
expect_error "auth: /v1/presets needs the token" 401 unauthorized
http GET /v1/grids -H 'Authorization: Bearer sekrit-token-123'
expect_status "auth: right token" 200
http GET "/v1/render?grid=box&width=32&height=32" -H 'Authorization: bearer sekrit-token-123'
expect_status "auth: render with the token (scheme case-insensitive)" 200
http POST /v1/render -d '{}' -H 'Content-Length: 99999999999'
check "auth: unauthenticated big body refused before reading it (401)" test "$CODE" = 401
stop_daemon
"$CVRD" serve --listen 127.0.0.1:0 --shm-prefix "${PREFIX}t-" --token-file "$WORK/nope" >"$WORK/err" 2>&1
check "missing token file: exit 2, one line" test $? -eq 2 -a "$(wc -l <"$WORK/err")" -eq 1

finish
