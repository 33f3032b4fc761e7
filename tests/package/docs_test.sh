#!/usr/bin/env bash
# The docs test (ctest label "package"): runs every fenced block of README.md and docs/*.md that is
# marked runnable, on bundled data, in a temporary folder, and fails when one fails.
#
# The marker is an HTML comment (invisible on a rendered page) on the line before the fence:
#   <!-- runnable -->           the block runs as written, from a folder that looks like the
#                               repository root (data/, models/, deploy/, build/ link to the real
#                               ones; everything the block writes stays in the temporary folder)
#   <!-- runnable: deploy -->   a deployment block: it also runs "into a temporary prefix": the
#                               absolute paths /etc/, /var/, /usr/, /opt/ become $ROOT/etc/, ...,
#                               `sudo` and `sudo -u USER` run the command as the caller, and
#                               useradd, chown, systemctl and journalctl only print what they would
#                               do (the system is never touched); $ROOT/usr/local/bin is on PATH
# The blocks of one file run in order in one bash (set -euo pipefail), sharing the folder, so a
# later block may use what an earlier one wrote. Blocks without a marker are not run (commands
# that need cameras, a display, a network or root for real).
#   tests/package/docs_test.sh BUILD_DIR [FILE.md ...]     (DOCS_TEST_VERBOSE=1 prints every log)
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "$1" && pwd)
shift
files=("$@")
if [ ${#files[@]} -eq 0 ]; then files=("$repo/README.md" "$repo"/docs/*.md); fi
work=$(mktemp -d "${TMPDIR:-/tmp}/headloc-docs.XXXXXX")
trap 'rm -rf "$work"' EXIT

# extract FILE.md OUT_DIR: writes OUT_DIR/NN.sh (block NN) and OUT_DIR/NN.kind (plain|deploy) and
# OUT_DIR/NN.line (the fence's line number).
extract() {
  awk -v out="$2" '
    /^<!-- runnable(: deploy)? -->[[:space:]]*$/ { kind = ($0 ~ /deploy/) ? "deploy" : "plain"; marked = NR; next }
    /^```/ && !inblock && marked == NR - 1 { inblock = 1; n++; f = sprintf("%s/%02d", out, n)
                                           print kind > (f ".kind"); print NR > (f ".line")
                                           printf "" > (f ".sh"); next }
    /^```/ && inblock { inblock = 0; close(f ".sh"); next }
    inblock { print > (f ".sh") }
    { if (marked != NR) marked = 0 }
    END { if (inblock) { print "unterminated block at the end of the file" > "/dev/stderr"; exit 1 } }
  ' "$1"
}

# The stubs and path rewrites of a deploy block (see the header).
deploy_prelude() {
  cat <<'EOF'
sudo() {
  while [ $# -gt 0 ]; do
    case "$1" in -u | -g) shift 2 ;; -*) shift ;; *) break ;; esac
  done
  "$@"
}
useradd() { echo "(docs test) useradd $*"; }
chown() { echo "(docs test) chown $*"; }
systemctl() { echo "(docs test) systemctl $*"; }
journalctl() { echo "(docs test) journalctl $*"; }
export PATH="$ROOT/usr/local/bin:$ROOT/usr/bin:$PATH"
EOF
}
# rewrite_paths BLOCK ROOT: the root is written out (not $ROOT), so that it also applies inside
# single quotes, e.g. in a sed expression that writes a path into a config.
rewrite_paths() {
  sed -E "s#(^|[[:space:]=:\"'(|])/(etc|var|usr|opt)/#\\1$2/\\2/#g" "$1"
}

total=0
failed=0
for md in "${files[@]}"; do
  name=$(basename "$md" .md)
  blocks=$work/blocks/$name
  mkdir -p "$blocks"
  extract "$md" "$blocks"
  compgen -G "$blocks/*.sh" >/dev/null || continue
  # The folder the blocks run in: the repository's inputs linked, the outputs local.
  tree=$work/run/$name
  mkdir -p "$tree" "$work/root/$name"
  for d in data models deploy docs scripts tools calib; do
    [ -e "$repo/$d" ] && ln -s "$repo/$d" "$tree/$d"
  done
  ln -s "$build" "$tree/build"
  script=$work/$name.sh
  {
    echo "set -euo pipefail"
    echo "export ROOT='$work/root/$name'"
    echo "cd '$tree'"
  } >"$script"
  count=0
  for b in "$blocks"/*.sh; do
    n=${b%.sh}
    line=$(cat "$n.line")
    echo "echo '== docs_test: $(basename "$md"):$line'" >>"$script"
    if [ "$(cat "$n.kind")" = deploy ]; then
      deploy_prelude >>"$script"
      rewrite_paths "$b" "$work/root/$name" >>"$script"
    else
      cat "$b" >>"$script"
    fi
    count=$((count + 1))
  done
  total=$((total + count))
  echo "docs_test: $(basename "$md"): $count runnable block(s)"
  if ! bash "$script" >"$work/$name.log" 2>&1; then
    echo "docs_test: FAIL in $(basename "$md") (the last '== docs_test' line names the block):" >&2
    tail -n 40 "$work/$name.log" >&2
    failed=$((failed + 1))
  elif [ -n "${DOCS_TEST_VERBOSE:-}" ]; then
    cat "$work/$name.log"
  fi
done
if [ "$total" -eq 0 ]; then
  echo "docs_test: FAIL: no runnable block found" >&2
  exit 1
fi
[ "$failed" -eq 0 ] || exit 1
echo "docs_test: OK, $total block(s) ran"
