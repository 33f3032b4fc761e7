#!/usr/bin/env bash
# Installs what is missing, then builds and runs the tests in three passes: the whole suite in a
# Release build ("release") and in a Debug build with AddressSanitizer + UndefinedBehaviorSanitizer
# ("asan"), then the tests labelled "threaded" in a Debug build with ThreadSanitizer ("tsan").
# The Release pass also runs clang-tidy on the changed files, the package tests (ctest label
# "package": install + consumer project, the docs' runnable blocks) and, as root, the .deb test.
#   scripts/test.sh             all three passes (what CI runs)
#   scripts/test.sh tsan        only the passes named
set -euo pipefail
cd "$(dirname "$0")/.."
passes=("$@")
if [ ${#passes[@]} -eq 0 ]; then passes=(release asan tsan); fi
for pass in "${passes[@]}"; do
  case "$pass" in
    release | asan | tsan) ;;
    *) echo "test.sh: unknown pass '$pass' (release, asan or tsan)" >&2; exit 2 ;;
  esac
done
scripts/install-deps.sh
jobs=${HEADLOC_JOBS:-$(nproc)}

release() {
  echo "== Release build and tests"
  scripts/build.sh release
  # clang-tidy (.clang-tidy) on the C++ files changed against main.
  scripts/clang-tidy.sh build
  ctest --test-dir build --output-on-failure -j"$jobs" --timeout 600
  # The Debian package: built, installed with apt, run from /usr/bin, removed (root only: it says
  # SKIPPED otherwise).
  tests/package/deb_test.sh build
}

asan() {
  echo "== Debug build with ASan + UBSan and tests"
  # build.sh builds only the tests without the label no_asan; CTest lists the others as
  # <program>_NOT_BUILT placeholders (no labels), which -E leaves out.
  scripts/build.sh asan
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j"$jobs" --timeout 900 --no-tests=error \
    -LE no_asan -E '_NOT_BUILT$'
}

tsan() {
  echo "== Debug build with ThreadSanitizer and the threaded tests"
  scripts/build.sh tsan
  # Every report fails the pass: the first one stops its process (halt_on_error), and each one is
  # also written to a file (log_path: programs the tests start, like headloc-monitor, write there
  # too), so a report in a child whose exit status a test does not look at still counts.
  # tests/tsan.supp names the only known reports, all inside libraries we do not build.
  local reports=$PWD/build-tsan/tsan-reports
  rm -rf "$reports"
  mkdir -p "$reports"
  local status=0
  # AttackFrames.* and AttackConfig.* run the program with the real head pipeline: its OpenCV
  # parallel_for_ loops run on a TBB pool (libtbb, not built with TSan) whose hand-over TSan cannot
  # see, so every loop's result looks like a race, and each test takes minutes under TSan. They
  # test single-threaded start-up and frame checks and run in the Release and ASan passes.
  TSAN_OPTIONS="suppressions=$PWD/tests/tsan.supp:halt_on_error=1:second_deadlock_stack=1:log_path=$reports/report" \
    ctest --test-dir build-tsan --output-on-failure -j"$jobs" --timeout 900 --no-tests=error \
    -L threaded -LE no_tsan -E '^(AttackFrames|AttackConfig)[.]' || status=$?
  if compgen -G "$reports/report.*" >/dev/null; then
    echo "test.sh: ThreadSanitizer reports (kept in $reports/):" >&2
    cat "$reports"/report.* >&2
    status=1
  fi
  return "$status"
}

for pass in "${passes[@]}"; do "$pass"; done
