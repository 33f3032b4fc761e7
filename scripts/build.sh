#!/usr/bin/env bash
# Configures and builds one flavour of headloc.
#   scripts/build.sh release   -> build/       (Release, what users run; programs in build/bin/)
#   scripts/build.sh asan      -> build-asan/  (Debug with AddressSanitizer + UBSan; only the tests
#                                               the ASan pass runs and the programs they start)
#   scripts/build.sh tsan      -> build-tsan/  (Debug -O1 with ThreadSanitizer; only the tests
#                                               labelled "threaded" and what they run)
# Extra arguments go to cmake's configure step. CI sets CI=true, which turns warnings into errors.
# ccache is used when it is installed (CCACHE_DISABLE=1 turns it off, or set
# CMAKE_CXX_COMPILER_LAUNCHER to another launcher). HEADLOC_PCH=ON in the environment precompiles
# the heavy third-party headers (one PCH for the libraries, one for the tests); off by default:
# with it, GCC 12 reports a false -Warray-bounds in std::string inside lib/monitor/src/faults.cc
# (an error with -Werror), and it is not yet checked on every target. ccache caches PCH compiles
# only with the sloppiness set here.
set -euo pipefail
cd "$(dirname "$0")/.."
flavour=${1:-release}
shift || true
werror=OFF
if [ "${CI:-}" = "true" ] || [ "${HEADLOC_WERROR:-}" = "ON" ]; then werror=ON; fi
jobs=${HEADLOC_JOBS:-$(nproc)}
launcher=${CMAKE_CXX_COMPILER_LAUNCHER:-}
if [ -z "$launcher" ] && command -v ccache >/dev/null; then launcher=ccache; fi
pch=${HEADLOC_PCH:-OFF}
export CCACHE_SLOPPINESS=${CCACHE_SLOPPINESS:-pch_defines,time_macros,include_file_mtime,include_file_ctime}
# Paths under the repository's root become relative on ccache's view of the command line, and the
# Debug builds' working folder is left out of the hash: a fresh clone elsewhere (CI's) then finds
# the objects of this one. No compile command names a folder otherwise (headloc_build_paths).
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
export CCACHE_NOHASHDIR=${CCACHE_NOHASHDIR:-true}
targets=(all)
case "$flavour" in
  release) dir=build; args=(-DCMAKE_BUILD_TYPE=Release) ;;
  asan)
    # The tests labelled no_asan (too slow under ASan) are left out: the Release pass runs them.
    dir=build-asan
    args=(-DCMAKE_BUILD_TYPE=Debug -DHEADLOC_SANITIZE=ON -DHEADLOC_BUILD_BENCH=OFF)
    targets=(asan_tests)
    ;;
  tsan)
    # The target threaded_tests builds just the tests labelled "threaded" and what they need
    # (the monitor's program links the calibration library: the floor and marker commissioning).
    # HEADLOC_SKIP= empties what an older build-tsan/ may have cached.
    dir=build-tsan
    args=(-DCMAKE_BUILD_TYPE=Debug -DHEADLOC_TSAN=ON -DHEADLOC_BUILD_BENCH=OFF "-DHEADLOC_SKIP=")
    targets=(threaded_tests)
    ;;
  *) echo "build.sh: unknown flavour '$flavour' (release, asan or tsan)" >&2; exit 2 ;;
esac
cmake -S . -B "$dir" "${args[@]}" -DHEADLOC_WERROR=$werror -DHEADLOC_PCH="$pch" \
  -DCMAKE_CXX_COMPILER_LAUNCHER="$launcher" "$@" >/dev/null
cmake --build "$dir" -j"$jobs" --target "${targets[@]}"
