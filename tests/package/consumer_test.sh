#!/usr/bin/env bash
# The install test (ctest label "package"): installs a built tree into a temporary prefix, checks
# that programs, libraries, headers, models, the unit, the example configs and the docs are in
# place, then builds tests/package/consumer against it twice, with find_package(headloc) and with
# `pkg-config --cflags --libs headloc`, and runs both.
#   tests/package/consumer_test.sh BUILD_DIR [VERSION]
set -euo pipefail
build=$(cd "$1" && pwd)
version=${2:-}
src=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/headloc-package.XXXXXX")
trap 'rm -rf "$work"' EXIT
prefix=$work/prefix
fail() { echo "consumer_test: FAIL: $*" >&2; exit 1; }

cmake --install "$build" --prefix "$prefix" >"$work/install.log" || {
  cat "$work/install.log" >&2; fail "cmake --install into $prefix"; }

libdir=$(cd "$prefix" && dirname "$(find . -name headloc.pc -path '*/pkgconfig/*' | head -n 1)")
libdir=${libdir%/pkgconfig}
libdir=${libdir#./}
[ -n "$libdir" ] || fail "no headloc.pc installed"
for f in bin/headloc bin/headloc-monitor bin/headloc-calibrate bin/headloc-train-skin \
         "$libdir/libheadloc_core.a" "$libdir/libheadloc_monitor.a" \
         "$libdir/cmake/headloc/headlocConfig.cmake" "$libdir/cmake/headloc/headlocConfigVersion.cmake" \
         include/headloc/core/rig.h include/headloc/monitor/config.h \
         share/headloc/models/skin_default.yml share/headloc/models/skin_workcell.yml \
         share/headloc/examples/cell.example.yml share/headloc/examples/cell1.env.example \
         share/headloc/setup/index.html share/headloc/setup/setup.js share/headloc/setup/setup.css \
         share/doc/headloc/images/setup-page.png \
         lib/systemd/system/headloc-monitor@.service \
         share/doc/headloc/README.md share/doc/headloc/deployment.md share/doc/headloc/monitor.md; do
  [ -e "$prefix/$f" ] || fail "not installed: $f"
done
grep -q "^ExecStart=$prefix/bin/headloc-monitor " "$prefix/lib/systemd/system/headloc-monitor@.service" ||
  fail "the installed unit does not start $prefix/bin/headloc-monitor"
"$prefix/bin/headloc-monitor" --help >/dev/null || fail "installed headloc-monitor --help"
echo "consumer_test: installed tree complete in $prefix"

# find_package(headloc) from another project.
cmake -S "$src/consumer" -B "$work/consumer-build" -DCMAKE_PREFIX_PATH="$prefix" \
  -DCMAKE_BUILD_TYPE=Release >"$work/configure.log" 2>&1 || {
  cat "$work/configure.log" >&2; fail "configuring the consumer with find_package(headloc)"; }
cmake --build "$work/consumer-build" >"$work/build.log" 2>&1 || {
  cat "$work/build.log" >&2; fail "building the consumer against headloc::monitor"; }
out=$("$work/consumer-build/consumer") || fail "the consumer (CMake) exited with $?"
grep -q "^median 2$" <<<"$out" || fail "the consumer (CMake) printed: $out"
echo "consumer_test: find_package(headloc) consumer built and ran"

# pkg-config.
export PKG_CONFIG_PATH=$prefix/$libdir/pkgconfig
if [ -n "$version" ]; then
  got=$(pkg-config --modversion headloc)
  [ "$got" = "$version" ] || fail "pkg-config --modversion headloc: $got, expected $version"
fi
flags=$(pkg-config --cflags --libs headloc) || fail "pkg-config --cflags --libs headloc"
# shellcheck disable=SC2086  # the flags are words
"${CXX:-c++}" -std=c++20 -o "$work/consumer-pc" "$src/consumer/main.cc" $flags \
  >"$work/pc.log" 2>&1 || { cat "$work/pc.log" >&2; fail "building the consumer with: $flags"; }
out=$("$work/consumer-pc") || fail "the consumer (pkg-config) exited with $?"
grep -q "^median 2$" <<<"$out" || fail "the consumer (pkg-config) printed: $out"
echo "consumer_test: pkg-config consumer built and ran (pkg-config --cflags --libs headloc: $flags)"
