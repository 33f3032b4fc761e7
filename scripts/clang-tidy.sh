#!/usr/bin/env bash
# clang-tidy with the repository's .clang-tidy on the C++ files that changed, every finding an
# error. scripts/test.sh runs it in the Release pass (CI).
#   scripts/clang-tidy.sh [BUILD_DIR] [FILE ...]
# Which files: the ones named; else those changed (added, copied, modified, renamed) against the
# merge-base with main (or origin/main), plus uncommitted changes; in a git checkout without a
# main branch, those of the last commit; without git, every .cc of lib/, apps/, tools/, tests/ and
# bench/. A changed header is checked through one source file that includes it (clang-tidy needs
# a compile command; HeaderFilterRegex reports the findings in our headers). Files the build did
# not compile (e.g. bench/ with HEADLOC_BUILD_BENCH=OFF) are listed and skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
shift || true
db=$build/compile_commands.json
tidy=${CLANG_TIDY:-clang-tidy}
if ! command -v "$tidy" >/dev/null; then
  echo "clang-tidy.sh: $tidy not found (scripts/install-deps.sh installs clang-tidy)" >&2
  exit 1
fi
[ -f "$db" ] || { echo "clang-tidy.sh: no $db (configure the build first)" >&2; exit 1; }

files=("$@")
if [ ${#files[@]} -eq 0 ]; then
  if git rev-parse --git-dir >/dev/null 2>&1; then
    base=""
    for ref in main origin/main; do
      if git rev-parse -q --verify "$ref" >/dev/null; then base=$(git merge-base HEAD "$ref"); break; fi
    done
    if [ -z "$base" ]; then
      base=$(git rev-parse -q --verify HEAD~1 || git hash-object -t tree /dev/null)
      echo "clang-tidy.sh: no main branch: checking the files of the last commit"
    fi
    mapfile -t files < <({ git diff --name-only --diff-filter=ACMR "$base" -- '*.cc' '*.h'
                           git ls-files --others --exclude-standard -- '*.cc' '*.h'; } | sort -u)
  else
    echo "clang-tidy.sh: no git: checking every source file"
    mapfile -t files < <(find lib apps tools tests bench -name '*.cc' | sort)
  fi
fi

# Source files to run on: the .cc files themselves, one includer per header.
sources=()
for f in "${files[@]}"; do
  [ -f "$f" ] || continue
  case "$f" in
    *.cc) sources+=("$f") ;;
    *.h)
      inc=$(grep -rlF --include='*.cc' "/$(basename "$f")\"" lib apps tools tests bench 2>/dev/null |
            head -n 1 || true)
      if [ -n "$inc" ]; then sources+=("$inc"); else echo "clang-tidy.sh: $f: no source includes it, skipped"; fi
      ;;
  esac
done
mapfile -t sources < <(printf '%s\n' "${sources[@]}" | sort -u | sed '/^$/d')
checked=()
for s in "${sources[@]}"; do
  if grep -qF "\"file\": \"$PWD/$s\"" "$db"; then checked+=("$s"); else echo "clang-tidy.sh: $s: not in $db, skipped"; fi
done
if [ ${#checked[@]} -eq 0 ]; then
  echo "clang-tidy.sh: no changed C++ file to check"
  exit 0
fi
echo "clang-tidy.sh: checking ${#checked[@]} file(s): ${checked[*]}"
jobs=${HEADLOC_JOBS:-$(nproc)}
log=$(mktemp)
trap 'rm -f "$log"' EXIT
status=0
printf '%s\n' "${checked[@]}" |
  xargs -P "$jobs" -n 1 "$tidy" -p "$build" --quiet --warnings-as-errors='*' >"$log" 2>&1 || status=$?
grep -v -E '^[0-9]+ warnings? (and [0-9]+ errors? )?generated\.$' "$log" || true
if [ "$status" -ne 0 ]; then
  echo "clang-tidy.sh: findings above (.clang-tidy); fix them or, for a false one, NOLINT(check) with a why" >&2
  exit 1
fi
echo "clang-tidy.sh: clean"
