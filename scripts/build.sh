#!/usr/bin/env bash
# Configures and builds one flavour of headloc.
#   scripts/build.sh release   -> build/       (Release, what users run; programs in build/bin/)
#   scripts/build.sh asan      -> build-asan/  (Debug with AddressSanitizer + UBSan)
# Extra arguments go to cmake's configure step. CI sets CI=true, which turns warnings into errors.
set -euo pipefail
cd "$(dirname "$0")/.."
flavour=${1:-release}
shift || true
werror=OFF
if [ "${CI:-}" = "true" ] || [ "${HEADLOC_WERROR:-}" = "ON" ]; then werror=ON; fi
jobs=${HEADLOC_JOBS:-$(nproc)}
case "$flavour" in
  release) dir=build; args=(-DCMAKE_BUILD_TYPE=Release) ;;
  asan) dir=build-asan; args=(-DCMAKE_BUILD_TYPE=Debug -DHEADLOC_SANITIZE=ON -DHEADLOC_BUILD_BENCH=OFF) ;;
  *) echo "build.sh: unknown flavour '$flavour' (release or asan)" >&2; exit 2 ;;
esac
cmake -S . -B "$dir" "${args[@]}" -DHEADLOC_WERROR=$werror "$@" >/dev/null
cmake --build "$dir" -j"$jobs"
