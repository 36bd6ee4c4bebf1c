#!/bin/bash
# install.sh BUILD_ROOT WORK CC EXAMPLE_C PREFIX BINDIR LIBDIR INCLUDEDIR DATADIR SYSCONFDIR
#
# `meson install --destdir WORK/root`, then what a user does with the result:
# every installed piece is where it belongs (cvrd, cvr, libcvrclient static and
# shared with its soname, headers, pkg-config file, the web page, the systemd
# unit, its environment file and user); client/example_sim.c builds against
# the INSTALLED library through pkg-config (PKG_CONFIG_PATH and
# PKG_CONFIG_SYSROOT_DIR into the destdir), shared and static, and runs: its
# usage line, and a one-line error against a loopback port nobody serves.
# The installed cvrd's default page directory is the installed page.
BUILD=$1 WORK=$2 CC=$3 EXAMPLE=$4 PREFIX=$5 BINDIR=$6 LIBDIR=$7 INCLUDEDIR=$8 DATADIR=$9 SYSCONFDIR=${10}
set -u
rm -rf "$WORK"
mkdir -p "$WORK"
D="$WORK/root"
pass=0 fail=0
ok()  { pass=$((pass + 1)); echo "ok   $*"; }
bad() { fail=$((fail + 1)); echo "FAIL $*"; }
check() { local what=$1; shift; if "$@"; then ok "$what"; else bad "$what"; fi; }
finish() { echo "$pass passed, $fail failed"; [ "$fail" -eq 0 ] && [ "$pass" -gt 0 ]; exit $?; }

meson install -C "$BUILD" --no-rebuild --quiet --destdir "$D" >"$WORK/install.log" 2>&1
RC=$?
check "meson install --destdir exits 0" test $RC -eq 0
[ $RC -eq 0 ] || { cat "$WORK/install.log"; finish; }
( cd "$D" && find . -type f -o -type l | sort ) >"$WORK/tree"
echo "installed:"; sed 's/^/  /' "$WORK/tree"

check "cvrd in bindir"   test -x "$D$BINDIR/cvrd"
check "cvr in bindir"    test -x "$D$BINDIR/cvr"
check "static library"   test -f "$D$LIBDIR/libcvrclient.a"
check "shared library with its soname" test -f "$D$LIBDIR/libcvrclient.so.0" -a -L "$D$LIBDIR/libcvrclient.so"
check "soname is libcvrclient.so.0" eval 'readelf -d "$D$LIBDIR/libcvrclient.so" | grep -q "SONAME.*\[libcvrclient\.so\.0\]"'
check "header cvr_client.h" test -f "$D$INCLUDEDIR/cvr/cvr_client.h"
check "pkg-config file"  test -f "$D$LIBDIR/pkgconfig/cvrclient.pc"
check "web page"         test -f "$D$DATADIR/cvr/web/index.html" -a -f "$D$DATADIR/cvr/web/app.js"
UNIT="$D$PREFIX/lib/systemd/system/cvrd.service"
check "systemd unit"     test -f "$UNIT"
check "unit runs the installed cvrd" grep -qx "ExecStart=$BINDIR/cvrd serve .*" "$UNIT"
check "unit reads the environment file" grep -qx "EnvironmentFile=-$SYSCONFDIR/default/cvrd" "$UNIT"
check "environment file" grep -q '^CVRD_LISTEN=' "$D$SYSCONFDIR/default/cvrd"
check "sysusers.d entry" grep -q '^u cvrd ' "$D$PREFIX/lib/sysusers.d/cvrd.conf"
# Every header the public one includes with quotes is installed beside it.
for h in $(sed -n 's/^#include "\([^"]*\)".*/\1/p' "$D$INCLUDEDIR/cvr/"*.h | sort -u); do
    check "header $h (included by the public headers)" test -f "$D$INCLUDEDIR/cvr/$h"
done

# The shared library exports exactly the functions its public headers declare
# (client/libcvrclient.map): not the shm protocol code it links internally.
printf '#include "cvr_client.h"\n' | "$CC" -E -P -I"$D$INCLUDEDIR/cvr" - 2>/dev/null |
    grep -o '\bcvr_[a-z0-9_]*[[:space:]]*(' | tr -d ' (' | sort -u >"$WORK/declared"
nm -D --defined-only "$D$LIBDIR/libcvrclient.so" | awk '$2 == "T" { sub(/@.*/, "", $3); print $3 }' | sort -u >"$WORK/exported"
check "the public headers declare functions" test -s "$WORK/declared"
check "libcvrclient.so exports exactly the declared functions" cmp -s "$WORK/declared" "$WORK/exported"
cmp -s "$WORK/declared" "$WORK/exported" || diff "$WORK/declared" "$WORK/exported" | head -20

"$D$BINDIR/cvrd" serve --help >"$WORK/help" 2>&1
RC=$?
check "installed cvrd runs (serve --help)" test $RC -eq 0
check "its default page is the installed one" grep -q -- "--web-dir DIR .*(default: $DATADIR/cvr/web)" "$WORK/help"
"$D$BINDIR/cvr" --help >/dev/null 2>&1
RC=$?
check "installed cvr runs (--help)" test $RC -eq 0

# ---- a simulator built against the installed library ------------------------
export PKG_CONFIG_PATH="$D$LIBDIR/pkgconfig" PKG_CONFIG_SYSROOT_DIR="$D"
CFLAGS=$(pkg-config --cflags cvrclient) && LIBS=$(pkg-config --libs cvrclient)
RC=$?
check "pkg-config --cflags --libs cvrclient" test $RC -eq 0
check "pkg-config points into the destdir" eval '[[ "$CFLAGS" == *"-I$D$INCLUDEDIR/cvr"* && "$LIBS" == *"-L$D$LIBDIR"* ]]'
# (-lm: the example itself calls sin and cos)
# shellcheck disable=SC2086
"$CC" -o "$WORK/sim_shared" "$EXAMPLE" $CFLAGS $LIBS -lm >"$WORK/cc.log" 2>&1
RC=$?
check "example_sim.c builds against the installed shared library" test $RC -eq 0
[ $RC -eq 0 ] || cat "$WORK/cc.log"
check "  and needs libcvrclient.so.0" eval 'readelf -d "$WORK/sim_shared" | grep -q "NEEDED.*\[libcvrclient\.so\.0\]"'
# The static library with shared libcurl and jansson (pkg-config --static
# would ask for static builds of all of libcurl's dependencies).
# shellcheck disable=SC2086
"$CC" -o "$WORK/sim_static" "$EXAMPLE" $CFLAGS "$D$LIBDIR/libcvrclient.a" \
    $(PKG_CONFIG_SYSROOT_DIR= pkg-config --libs libcurl jansson) -lrt -pthread -lm >"$WORK/cc-static.log" 2>&1
RC=$?
check "example_sim.c builds against the installed static library" test $RC -eq 0
[ $RC -eq 0 ] || cat "$WORK/cc-static.log"
check "  and does not need libcvrclient.so" eval '[ -x "$WORK/sim_static" ] && ! readelf -d "$WORK/sim_static" | grep -q libcvrclient'

for kind in shared static; do
    LD_LIBRARY_PATH="$D$LIBDIR" "$WORK/sim_$kind" >"$WORK/out" 2>"$WORK/err"
    RC=$?
    check "$kind: no arguments: exit 2 and a usage line" eval '[ $RC -eq 2 ] && grep -q "^usage: example_sim" "$WORK/err"'
    LD_LIBRARY_PATH="$D$LIBDIR" "$WORK/sim_$kind" http://127.0.0.1:1 "$WORK/frames" 1 >"$WORK/out" 2>"$WORK/err"
    RC=$?
    check "$kind: no server: exit 1 and one line from the library" \
        eval '[ $RC -eq 1 ] && [ "$(wc -l <"$WORK/err")" -eq 1 ] && grep -q "^example_sim: " "$WORK/err"'
    echo "  stderr: $(head -c 300 "$WORK/err")"
done
# The shared build really loads the installed library.
LD_LIBRARY_PATH="$D$LIBDIR" ldd "$WORK/sim_shared" >"$WORK/ldd" 2>&1
check "the shared build resolves libcvrclient.so.0 in the destdir" grep -q "libcvrclient\.so\.0 => $D$LIBDIR/" "$WORK/ldd"
finish
