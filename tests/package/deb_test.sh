#!/usr/bin/env bash
# The Debian package test: builds headloc_<version>_amd64.deb with CPack from a built Release tree,
# installs it with apt (which installs its declared dependencies), runs the installed programs from
# /usr/bin (`headloc --version`, or --help while the programs have no --version) and a short
# monitor replay with the installed skin model, then removes the package again. It changes the
# system (a package, the user `headloc`), so it runs only as root (CI) and skips otherwise:
#   tests/package/deb_test.sh [BUILD_DIR]          (scripts/test.sh runs it in the Release pass)
set -euo pipefail
cd "$(dirname "$0")/../.."
build=$(cd "${1:-build}" && pwd)
if [ "$(id -u)" -ne 0 ]; then
  echo "deb_test: SKIPPED: needs root (it installs and removes the package headloc with apt-get)"
  exit 0
fi
if ! command -v dpkg-shlibdeps >/dev/null; then
  echo "deb_test: FAIL: dpkg-shlibdeps (dpkg-dev) is missing: scripts/install-deps.sh" >&2
  exit 1
fi
fail() { echo "deb_test: FAIL: $*" >&2; exit 1; }
version=$(sed -n 's/^CMAKE_PROJECT_VERSION:STATIC=//p' "$build/CMakeCache.txt")
[ -n "$version" ] || fail "no project version in $build/CMakeCache.txt"
work=$(mktemp -d "${TMPDIR:-/tmp}/headloc-deb.XXXXXX")
cleanup() {
  if dpkg-query -W -f='${Status}' headloc 2>/dev/null | grep -q "install ok installed"; then
    DEBIAN_FRONTEND=noninteractive apt-get purge -y -q headloc >/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

# 1. The package (the tree is built: CPack's own build step finds nothing to do).
(cd "$build" && cpack -G DEB -B "$work/pkg") >"$work/cpack.log" 2>&1 || {
  cat "$work/cpack.log" >&2; fail "cpack -G DEB"; }
deb=$work/pkg/headloc_${version}_amd64.deb
[ -f "$deb" ] || { ls "$work/pkg" >&2; fail "no $(basename "$deb")"; }
depends=$(dpkg-deb -f "$deb" Depends)
# (Ceres comes in statically: Debian's CeresConfig names libceres.a; its own libraries show.)
for lib in libopencv-core libyaml-cpp libmosquitto libboost-program-options libgoogle-glog libjpeg; do
  grep -q "$lib" <<<"$depends" || fail "Depends lacks $lib: $depends"
done
echo "deb_test: built $(basename "$deb") ($(du -k "$deb" | cut -f1) KiB), Depends: $depends"

# 2. apt installs it with its dependencies.
DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$deb" >"$work/apt.log" 2>&1 || {
  cat "$work/apt.log" >&2; fail "apt-get install $deb"; }
for f in /usr/bin/headloc /usr/bin/headloc-monitor /usr/bin/headloc-calibrate \
         /usr/bin/headloc-train-skin /usr/share/headloc/models/skin_workcell.yml \
         /usr/share/headloc/examples/cell.example.yml /usr/share/doc/headloc/deployment.md \
         /usr/share/headloc/setup/index.html /usr/include/headloc/core/rig.h; do
  [ -e "$f" ] || fail "not installed: $f"
done
unit=$(dpkg -L headloc | grep 'headloc-monitor@.service$') || fail "no unit in the package"
grep -q '^ExecStart=/usr/bin/headloc-monitor ' "$unit" || fail "$unit does not start /usr/bin/headloc-monitor"
id headloc >/dev/null 2>&1 || fail "postinst made no user headloc"
[ "$(stat -c %U /var/lib/headloc)" = headloc ] || fail "/var/lib/headloc is not owned by headloc"

# 3. The installed programs.
cd "$work"
for p in headloc headloc-monitor headloc-calibrate headloc-train-skin; do
  if /usr/bin/$p --version >"$work/version.txt" 2>&1; then
    grep -q "$version" "$work/version.txt" || fail "$p --version: $(cat "$work/version.txt")"
  else
    /usr/bin/$p --help >/dev/null || fail "$p --help (installed)"
    echo "deb_test: note: $p has no --version yet; ran --help"
  fi
done

# 4. A short monitor replay (bundled face photos, rendered by the build tree's generator) with the
# installed program and model, run as the service user.
gen=$build/bin/monitor-make-walkin
"$gen" --out "$work/walk" --size 320x240 --frames 16 --jpeg-quality 90 >"$work/walk.log"
"$gen" --out "$work/empty" --size 320x240 --frames 6 --empty 1 --jpeg-quality 90 >/dev/null
cat >"$work/cell.yml" <<YAML
rig: walk/rig.yml
skin_model: /usr/share/headloc/models/skin_workcell.yml
background: /var/lib/headloc/deb-test-background.yml
hazard: $(sed -n 's/^hazard: //p' "$work/walk.log")
zones:
  - {name: approach, kind: warning, distance_m: 3.0}
  - {name: danger, kind: stop, distance_m: 1.6}
hold_time_s: 0.3
restart_interlock: false
presence: {learn_frames: 6}
YAML
chmod -R a+rX "$work"
as_headloc=(runuser -u headloc --)
"${as_headloc[@]}" /usr/bin/headloc-monitor --config "$work/cell.yml" --replay "$work/empty" \
  --learn-background >"$work/learn.log" 2>&1 || { cat "$work/learn.log" >&2; fail "--learn-background"; }
"${as_headloc[@]}" /usr/bin/headloc-monitor --config "$work/cell.yml" --replay "$work/walk" \
  --status-log /var/lib/headloc/deb-test-status.jsonl --events /var/lib/headloc/deb-test-events.jsonl \
  >"$work/run.log" 2>&1 || { cat "$work/run.log" >&2; fail "headloc-monitor on the replay"; }
lines=$(wc -l </var/lib/headloc/deb-test-status.jsonl)
[ "$lines" -eq 16 ] || fail "status log has $lines lines, expected 16"
grep -q '"state"' /var/lib/headloc/deb-test-status.jsonl || fail "status log without states"
rm -f /var/lib/headloc/deb-test-*
echo "deb_test: installed headloc-monitor learned the background and ran a 16-frame replay as user headloc"
echo "deb_test: OK"
