#!/usr/bin/env bash
# simd_same.sh SIMD_CVRD PORTABLE_CVRD [DATA_DIR] - the same request gives the same PNG bytes
# from a build with the AVX2/AVX-512 walks and from the portable one (-Dsimd=off: plain
# x86-64, scalar walk, libm's fmaf): built-in grids plain, shaded, with walls, in blocks,
# from inside the grid (near-plane clipping), parallel, with sample_distance; and the NASA
# sets when DATA_DIR has them.  Exits 1 naming the first request whose bytes differ.
set -euo pipefail
A=$1 B=$2 D=${3:-}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
n=0
req() {   # req NAME JSON
  echo "$2" >"$T/$1.json"
  "$A" render "$T/$1.json" -o "$T/$1.a.png" --threads 2 >/dev/null
  "$B" render "$T/$1.json" -o "$T/$1.b.png" --threads 2 >/dev/null
  if ! cmp -s "$T/$1.a.png" "$T/$1.b.png"; then echo "simd_same: $1 differs between $A and $B"; exit 1; fi
  n=$((n + 1))
}
S='"width":160,"height":120'
for g in warped_box concave_box annulus blunt_fin delta_wing; do
  G="{\"generator\":{\"name\":\"$g\"}}"
  req "$g" "{\"grid\":$G,$S,\"camera\":{\"azimuth\":35,\"elevation\":20}}"
  req "$g-shaded" "{\"grid\":$G,$S,\"shading\":true,\"camera\":{\"azimuth\":-50,\"elevation\":10}}"
  req "$g-walls" "{\"grid\":$G,$S,\"surfaces\":[{\"face\":\"kmin\",\"color\":[0.8,0.7,0.6]},{\"face\":\"imax\",\"color\":[0.3,0.6,0.9]}],\"camera\":{\"azimuth\":120,\"elevation\":30}}"
  req "$g-zoom" "{\"grid\":$G,$S,\"camera\":{\"azimuth\":20,\"elevation\":15,\"zoom\":6}}"
  req "$g-parallel" "{\"grid\":$G,$S,\"camera\":{\"azimuth\":70,\"parallel_projection\":true}}"
done
# the eye inside the grid: near-plane clipping, rays starting at caps
req inside "{\"grid\":{\"generator\":{\"name\":\"warped_box\"}},$S,\"camera\":{\"position\":[0.5,0.45,0.55],\"focal_point\":[1.2,0.7,0.3]}}"
req inside-shaded "{\"grid\":{\"generator\":{\"name\":\"warped_box\",\"dims\":[30,26,22]}},$S,\"shading\":true,\"camera\":{\"position\":[0.3,0.6,0.5],\"focal_point\":[0.9,0.1,0.6]}}"
req blocks "{\"grid\":{\"generator\":{\"name\":\"warped_box\",\"dims\":[24,20,18],\"blocks\":[2,2,2]}},$S,\"camera\":{\"azimuth\":25,\"elevation\":25}}"
req sampled "{\"grid\":{\"generator\":{\"name\":\"annulus\"}},$S,\"sample_distance\":0.01,\"camera\":{\"azimuth\":10}}"
if [ -n "$D" ] && [ -f "$D/bluntfin/bluntfinxyz.bin" ]; then
  for az in 0 100 230; do
    req "bluntfin-$az" "{\"grid\":{\"plot3d\":{\"xyz\":\"$D/bluntfin/bluntfinxyz.bin\",\"q\":\"$D/bluntfin/bluntfinq.bin\"}},\"field\":\"density\",\"width\":300,\"height\":300,\"camera\":{\"azimuth\":$az,\"elevation\":20}}"
    req "loxpost-$az" "{\"grid\":{\"plot3d\":{\"xyz\":\"$D/lox-post/postxyz.bin\",\"q\":\"$D/lox-post/postq.bin\"}},\"field\":\"velocity_magnitude\",\"width\":300,\"height\":300,\"shading\":true,\"camera\":{\"azimuth\":$az,\"elevation\":20}}"
  done
fi
echo "simd_same: $n requests, the same bytes from both builds"
