#!/bin/bash
# badinput.sh CVRD CVRT WORK - a table of malformed requests, each checked
# for its documented status and JSON error code (and field where one input
# is at fault); afterwards the daemon must be healthy and its grids
# unchanged: same generation, same rendered pixels as before the table.
# Uses a private data dir (a copy of Blunt Fin from $CVR_DATA_DIR plus
# symlinks that try to leave it; lib.sh's need_data skips or fails without
# it).
CVRD=$1 CVRT=$2 WORK=$3
. "$(dirname "$0")/lib.sh"
need_data
D="$WORK/data"
mkdir -p "$D/bluntfin"
cp "$DATA/bluntfin/bluntfinxyz.bin" "$DATA/bluntfin/bluntfinq.bin" "$D/bluntfin/"
ln -s /etc/passwd "$D/evil"
ln -s /etc "$D/etcdir"
ln -s "$D/bluntfin/bluntfinxyz.bin" "$D/good-link"
start_daemon bad --data-dir "$D" --max-body 65536 --max-vertices 100000 || { bad "start"; finish; }

# ---- the state that must survive ---------------------------------------------
probe() {   # PROBE = generation of box + the pixel hash of a fixed render
    http GET /v1/grids/box; local g; g=$(jget generation)
    http POST /v1/grids/box/render -d "{\"width\":64,\"height\":64,$fixed_camera}"
    PROBE="$g $("$CVRT" pnghash "$WORK/body")"
}
probe; before=$PROBE
check "probe render works ($before)" test "$CODE" = 200

# ---- input files ---------------------------------------------------------------
"$CVRT" floats 12288 nan "$WORK/nan.bin"
"$CVRT" floats 12288 inf "$WORK/inf.bin"
"$CVRT" floats 12287 0 "$WORK/short.bin"
"$CVRT" floats 4097 0 "$WORK/field_long.bin"
head -c 70000 /dev/zero | tr '\0' ' ' >"$WORK/big.json"
{ printf '%.0s[' $(seq 30000); } >"$WORK/deep.json"
printf '{"grid":"\xff\xfe"}' >"$WORK/badutf8.json"
printf '{"grid":"box","vertices":[%s]}' "$(seq -s, 1 12287)" >"$WORK/inline_short.json"
fields17=$(for i in $(seq 17); do printf '"f%d",' "$i"; done); fields17="[${fields17%,}]"
long_id=$(printf 'a%.0s' $(seq 65))
printf -- '--XyZ\r\nContent-Disposition: form-data; name="vertices"\r\n\r\nabcd\r\n--XyZ--\r\n' >"$WORK/mp_noreq.txt"
printf -- '--XyZ\r\nContent-D@isposition: form-data; name="x"\r\n\r\nx\r\n--XyZ--\r\n' >"$WORK/mp_noname.txt"

# ---- the table -------------------------------------------------------------------
# STATUS|CODE|FIELD|METHOD|PATH|CONTENT-TYPE|BODY   (BODY "@file" = that file; CT "-" = none)
T='application/json'
B='application/octet-stream'
table=$(cat <<EOF
400|bad_json||POST|/v1/render|$T|{
400|bad_json||POST|/v1/render|$T|{"grid":"box",}
400|bad_json||POST|/v1/render|$T|
400|bad_json||POST|/v1/render|$T|{"grid":"box","grid":"demo"}
400|wrong_type||POST|/v1/render|$T|[1,2,3]
400|wrong_type|grid|POST|/v1/render|$T|{"grid":5}
400|missing_field|grid|POST|/v1/render|$T|{"width":10}
400|unknown_key|widht|POST|/v1/render|$T|{"grid":"box","widht":10}
400|unknown_key|camera.fov|POST|/v1/render|$T|{"grid":"box","camera":{"fov":30}}
400|unknown_key|transfer_function.colormap|POST|/v1/render|$T|{"grid":"box","transfer_function":{"colormap":"jet"}}
400|wrong_type|width|POST|/v1/render|$T|{"grid":"box","width":"64"}
400|wrong_type|width|POST|/v1/render|$T|{"grid":"box","width":10.5}
400|invalid_argument|width|POST|/v1/render|$T|{"grid":"box","width":0}
400|invalid_argument|height|POST|/v1/render|$T|{"grid":"box","height":-5}
400|limit_exceeded|width|POST|/v1/render|$T|{"grid":"box","width":100000}
400|limit_exceeded||POST|/v1/render|$T|{"grid":"box","width":8192,"height":8192}
400|wrong_type|camera|POST|/v1/render|$T|{"grid":"box","camera":[0,0,1]}
400|invalid_argument|camera.position|POST|/v1/render|$T|{"grid":"box","camera":{"position":[0,0],"focal_point":[0,0,0]}}
400|missing_field|camera.focal_point|POST|/v1/render|$T|{"grid":"box","camera":{"position":[0,0,3]}}
400|bad_camera|camera.position|POST|/v1/render|$T|{"grid":"box","camera":{"position":[1,2,3],"focal_point":[1,2,3]}}
400|bad_camera|camera.view_up|POST|/v1/render|$T|{"grid":"box","camera":{"position":[0,0,3],"focal_point":[0,0,0],"view_up":[0,0,2]}}
400|bad_camera|camera.view_angle|POST|/v1/render|$T|{"grid":"box","camera":{"view_angle":0}}
400|bad_camera|camera.view_angle|POST|/v1/render|$T|{"grid":"box","camera":{"view_angle":200}}
400|bad_camera|camera.parallel_scale|POST|/v1/render|$T|{"grid":"box","camera":{"parallel_projection":true,"parallel_scale":-1}}
400|bad_camera|camera.zoom|POST|/v1/render|$T|{"grid":"box","camera":{"zoom":0}}
400|wrong_type|camera.position[1]|POST|/v1/render|$T|{"grid":"box","camera":{"position":[0,null,3],"focal_point":[0,0,0]}}
400|bad_transfer_function|transfer_function.rgb_points[4]|POST|/v1/render|$T|{"grid":"box","transfer_function":{"rgb_points":[1,0,0,0, 0,1,1,1]}}
400|bad_transfer_function|transfer_function.opacity_points[4]|POST|/v1/render|$T|{"grid":"box","transfer_function":{"opacity_points":[0,0, 1,0.5, 0.5,1]}}
400|bad_transfer_function|transfer_function.rgb_points|POST|/v1/render|$T|{"grid":"box","transfer_function":{"rgb_points":[0,0,0]}}
400|bad_transfer_function|transfer_function.rgb_points[3]|POST|/v1/render|$T|{"grid":"box","transfer_function":{"rgb_points":[0,0,0,1.5]}}
400|bad_transfer_function|transfer_function.preset|POST|/v1/render|$T|{"grid":"box","transfer_function":{"preset":"Jet"}}
400|bad_transfer_function|transfer_function.range|POST|/v1/render|$T|{"grid":"box","transfer_function":{"range":[5,1]}}
400|bad_transfer_function|transfer_function.unit_distance|POST|/v1/render|$T|{"grid":"box","transfer_function":{"unit_distance":0}}
400|missing_field|transfer_function.preset.RGBPoints|POST|/v1/render|$T|{"grid":"box","transfer_function":{"preset":{"Name":"x"}}}
400|bad_json||POST|/v1/render|$T|{"grid":"box","vertices":[NaN,0,0]}
400|bad_json||POST|/v1/render|$T|{"grid":"box","vertices":[Infinity,0,0]}
400|bad_json||POST|/v1/render|$T|{"grid":"box","width":1e400}
422|non_finite|vertices[0]|POST|/v1/render|$T|{"grid":"box","vertices":[1e39,0,0]}
400|size_mismatch|vertices|POST|/v1/render|$T|{"grid":"box","vertices":[0,0,0]}
400|size_mismatch|vertices|POST|/v1/render|$T|{"grid":"box","vertices":[0,0,0,1]}
400|size_mismatch|vertices|POST|/v1/render|$T|@$WORK/inline_short.json
400|wrong_type|vertices|POST|/v1/render|$T|{"grid":"box","vertices":{"x":1}}
404|not_found|id|POST|/v1/render|$T|{"grid":"nosuchgrid"}
404|not_found|field|POST|/v1/render|$T|{"grid":"box","field":"nosuchfield"}
400|invalid_argument|background|POST|/v1/render|$T|{"grid":"box","background":[0,0,0,2]}
400|invalid_argument|early_termination|POST|/v1/render|$T|{"grid":"box","early_termination":2}
400|invalid_argument|sample_distance|POST|/v1/render|$T|{"grid":"box","sample_distance":0}
400|invalid_argument|png_compression|POST|/v1/render|$T|{"grid":"box","png_compression":11}
400|invalid_argument|tile_size|POST|/v1/render|$T|{"grid":"box","tile_size":1}
400|invalid_argument|tile_size|POST|/v1/render|$T|{"grid":"box","tile_size":300}
400|unknown_key|grid|POST|/v1/grids/box/render|$T|{"grid":"box"}
400|bad_json||POST|/v1/render|$T|@$WORK/deep.json
400|bad_json||POST|/v1/render|$T|@$WORK/badutf8.json
413|payload_too_large||POST|/v1/render|$T|@$WORK/big.json
415|unsupported_media_type||POST|/v1/render|application/xml|{"grid":"box"}
400|size_mismatch|vertices|PUT|/v1/grids/box/vertices|$B|@$WORK/short.bin
422|non_finite|vertices|PUT|/v1/grids/box/vertices|$B|@$WORK/nan.bin
422|non_finite|vertices|PUT|/v1/grids/box/vertices|$B|@$WORK/inf.bin
400|size_mismatch|vertices|PUT|/v1/grids/box/vertices|$B|abc
400|unknown_key|verts|PUT|/v1/grids/box/vertices|$T|{"verts":[1,2,3]}
400|missing_field|vertices|PUT|/v1/grids/box/vertices|$T|{}
400|wrong_type|vertices|PUT|/v1/grids/box/vertices|$T|{"vertices":true}
400|size_mismatch|vertices|PUT|/v1/grids/box/vertices|$T|{"vertices":"abc"}
400|invalid_argument|vertices|PUT|/v1/grids/box/vertices|$T|{"vertices":"ab*c"}
400|invalid_argument|vertices|POST|/v1/render|$T|{"grid":"box","vertices":"AAAA AAAA"}
422|non_finite|vertices[1]|POST|/v1/render|$T|{"grid":"box","vertices":"AACAPwAAwH8AAIA/"}
400|missing_field|request|POST|/v1/grids/box/render|multipart/form-data; boundary=XyZ|@$WORK/mp_noreq.txt
400|invalid_argument||POST|/v1/grids/box/render|multipart/form-data; boundary=XyZ|@$WORK/mp_noname.txt

400|invalid_argument||POST|/v1/grids/box/render|multipart/form-data|--nothing
400|size_mismatch|vertices|PUT|/v1/grids/box/vertices|$T|{"vertices":[1,2,3]}
400|bad_json||PUT|/v1/grids/box/vertices|$T|{"vertices":[1,2,
415|unsupported_media_type||PUT|/v1/grids/box/vertices|text/plain|1 2 3
415|unsupported_media_type||PUT|/v1/grids/box/vertices|-|@$WORK/short.bin
404|not_found|id|PUT|/v1/grids/nosuchgrid/vertices|$B|@$WORK/short.bin
400|invalid_argument|name|PUT|/v1/grids/box/fields/bad%20name|$B|@$WORK/short.bin
400|size_mismatch|values|PUT|/v1/grids/box/fields/scalar|$B|@$WORK/field_long.bin
400|bad_json||PUT|/v1/grids/box/fields/scalar|$T|{"values":[NaN]}
422|non_finite|values[0]|PUT|/v1/grids/box/fields/scalar|$T|{"values":[-1e39]}
403|forbidden|plot3d.xyz|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"../../../../etc/passwd"}}
403|forbidden|plot3d.xyz|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"/etc/passwd"}}
403|forbidden|plot3d.xyz|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"evil"}}
403|forbidden|plot3d.xyz|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"etcdir/passwd"}}
403|forbidden|plot3d.q|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"bluntfin/bluntfinxyz.bin","q":"../x/../../nope"}}
404|not_found|plot3d.xyz|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"bluntfin/missing.bin"}}
422|bad_format||POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"bluntfin/bluntfinq.bin","q":"bluntfin/bluntfinxyz.bin"}}
400|invalid_argument|plot3d.iblank|POST|/v1/grids|$T|{"id":"x","plot3d":{"xyz":"good-link","iblank":"sometimes"}}
400|invalid_argument|id|POST|/v1/grids|$T|{"id":"a/b","generator":{"name":"box"}}
400|invalid_argument|id|POST|/v1/grids|$T|{"id":"$long_id","generator":{"name":"box"}}
400|missing_field|id|POST|/v1/grids|$T|{"generator":{"name":"box"}}
400|invalid_argument|dims[0]|POST|/v1/grids|$T|{"id":"x","dims":[1,2,2]}
400|limit_exceeded|dims|POST|/v1/grids|$T|{"id":"x","dims":[1000,1000,1000]}
400|limit_exceeded|generator.dims|POST|/v1/grids|$T|{"id":"x","generator":{"name":"box","dims":[100,100,100]}}
400|limit_exceeded|fields|POST|/v1/grids|$T|{"id":"x","dims":[2,2,2],"fields":$fields17}
404|not_found|generator.name|POST|/v1/grids|$T|{"id":"x","generator":{"name":"teapot"}}
409|already_exists|id|POST|/v1/grids|$T|{"id":"box","generator":{"name":"box"}}
400|unknown_key|colour|POST|/v1/grids|$T|{"id":"x","generator":{"name":"box"},"colour":1}
400|wrong_type|plot3d|POST|/v1/grids|$T|{"id":"x","plot3d":"bluntfin/bluntfinxyz.bin"}
405|method_not_allowed||PUT|/v1/render|$T|{}
405|method_not_allowed||POST|/v1/grids/box|$T|{}
404|not_found||GET|/v1/grids/box/nothing|-|
400|invalid_argument|id|GET|/v1/grids/$long_id|-|
400|wrong_type|width|GET|/v1/render?grid=box&width=abc|-|
400|unknown_key|color|GET|/v1/render?grid=box&color=red|-|
400|invalid_argument|width|GET|/v1/render?grid=box&width=1&width=2|-|
400|unknown_key|size|GET|/v1/grids/box/fields/scalar/histogram?size=3|-|
400|invalid_argument||GET|/v1/grids/box%00b|-|
400|invalid_argument||DELETE|/v1/grids/box%00|-|
400|invalid_argument||PUT|/v1/grids/box%00x/vertices|$B|@$WORK/short.bin
400|invalid_argument||GET|/v1/render?grid=box%00x|-|
400|invalid_argument||GET|/index.html%00.png|-|
EOF
)
n=0
while IFS='|' read -r st code field method path ct body; do
    [ -z "$st" ] && continue
    n=$((n + 1))
    args=()
    [ "$ct" != "-" ] && args+=(-H "Content-Type: $ct")
    if [ "${body:0:1}" = "@" ]; then args+=(--data-binary "$body")
    elif [ -n "$body" ] || [ "$method" = POST ] || [ "$method" = PUT ]; then args+=(--data-binary "$body"); fi
    http "$method" "$path" "${args[@]}"
    expect_error "#$n $method ${path:0:50} ${body:0:60}" "$st" "$code" "$field"
    if [ "$st" = 413 ] || [ "$code" = limit_exceeded ]; then
        [ -n "$(jget error.limit)" ] || bad "#$n: the error names the limit (error.limit)"
    fi
done <<<"$table"
check "at least 40 malformed requests ($n)" test "$n" -ge 40

# ---- what libmicrohttpd answers itself (its own short HTML bodies) ---------------
raw() {   # raw REQUEST-TEXT: the status line of the reply (bounded: 5 s)
    exec 7<>/dev/tcp/127.0.0.1/"$PORT"
    ( printf '%b' "$1" >&7 ) 2>/dev/null
    RAW=$(timeout 5 head -1 <&7 | tr -d '\r')
    exec 7<&-
}
raw 'POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Length: 12abc\r\n\r\n'
check "malformed Content-Length -> 400 from libmicrohttpd ($RAW)" grep -q ' 400' <<<"$RAW"
raw "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: $(head -c 40000 /dev/zero | tr '\0' a)\r\n\r\n"
check "a 40 KB header -> 431 from libmicrohttpd ($RAW)" grep -q ' 431' <<<"$RAW"
raw 'GET /healthz HTTP/2.0\r\nHost: x\r\n\r\n'
check "HTTP/2.0 request line -> 505 from libmicrohttpd ($RAW)" grep -q ' 505' <<<"$RAW"

# ---- a FIFO or a directory in --web-dir is no file to serve ----------------------
mkdir -p "$WORK/web/sub"
echo '<p>hi</p>' >"$WORK/web/index.html"
mkfifo "$WORK/web/pipe.html"
keep_dpid=$DPID keep_url=$URL keep_port=$PORT
start_daemon web --no-demo --shm-prefix "${PREFIX}web-" --web-dir "$WORK/web" || { bad "start"; finish; }
http GET /pipe.html
expect_error "GET a FIFO in --web-dir (answered, not hung in open())" 404 not_found
http GET /sub
expect_error "GET a directory in --web-dir" 404 not_found
http GET /
expect_status "  the page itself" 200
stop_daemon
DPID=$keep_dpid URL=$keep_url PORT=$keep_port

# ---- the daemon is fine and nothing changed ------------------------------------
http GET /healthz
expect_status "still healthy" 200
probe; after=$PROBE
check "box unchanged: generation and pixels ($after)" test "$before" = "$after"
http GET /v1/grids
check "no grid 'x' was created" test -z "$(grep -o '"id":"x"' "$WORK/body")"
check "no segment leaked for 'x'" test ! -e "/dev/shm/${PREFIX#/}x"
http POST /v1/grids -d '{"id":"viaslink","plot3d":{"xyz":"good-link"}}'
expect_status "a symlink that stays inside the data dir is fine" 201
check "daemon process alive" kill -0 "$DPID"
stop_daemon
check "clean exit" test $? -eq 0
finish
