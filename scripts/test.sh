#!/usr/bin/env bash
# Installs what is missing, then builds and runs the whole test suite twice: in a Release build
# and in a Debug build with AddressSanitizer + UndefinedBehaviorSanitizer.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
jobs=${HEADLOC_JOBS:-$(nproc)}

echo "== Release build and tests"
scripts/build.sh release
ctest --test-dir build --output-on-failure -j"$jobs" --timeout 600

echo "== Debug build with ASan + UBSan and tests"
scripts/build.sh asan
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ctest --test-dir build-asan --output-on-failure -j"$jobs" --timeout 900 -LE no_asan
