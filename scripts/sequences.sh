#!/usr/bin/env bash
# The monitor measured as sequences (docs/monitor.md, "Sequences"): renders every scenario family
# (or those named) for each seed, learns each cell's background from its empty render, runs
# headloc-monitor on the replay as a user would (--replay-rate max: the replay clock, so the
# states do not depend on this machine's load), and scores the status logs with monitor_eval.
#
#   scripts/sequences.sh [--seconds S] [--safe-seconds S] [--seeds "1 2"] [--jobs N] [--out DIR]
#                        [--phase all|render|monitor] [--from DIR] [--cell-extra FILE]
#                        [--reset-at "N ..."] [--default-config] [family ...]
#
# --seconds: length of each family's sequences (default 10), --safe-seconds: of the safe families
# (nobody in a zone; default the same), --jobs: family/seed runs at once (default 2), each under
# nice -n 10. --phase render only renders (DIR/rendered), monitor only runs the monitor and scores
# what is rendered (DIR/done; rerun it after rebuilding the monitor: it redoes every run), all
# does both. Runs are ordered seed by seed, so a render stopped early has whole seeds first.
# --from DIR takes the rendered replays (and empty cells) of an earlier run in DIR, read-only (the
# frames are linked, rig.yml and truth.csv copied; implies --phase monitor). --cell-extra FILE
# appends FILE's YAML to every cell.yml (a top-level key it sets replaces the default's, e.g.
# restart_interlock: true with machine_volumes: docs/monitor.md, "Machine volumes"); --reset-at
# gives headloc-monitor --replay-reset-at N for each N (rehearsal: the operator's reset at replay
# frame N). Without these three the runs are as before.
# Each family runs with the config a user of its cell runs: a family with moving machine parts
# (machine_parts) gets its commissioned cell, `monitor-make-sequence --family F --commissioning`
# (restart_interlock: true and machine_volumes drawn from the family's geometry: each part's swept
# space plus 0.15 m) appended after --cell-extra, and the operator's resets of the documented
# start-up procedure (`--reset-frames`: frames 0 and 10 at hold 0.3 s) unless --reset-at is given.
# --default-config runs every family without that (the default config: the figures before).
# Needs a Release build (scripts/build.sh release; HEADLOC_BIN=DIR takes the programs from DIR). People wear mesh heads (data/heads); the cell
# is ray cast once per sequence (SyntheticBackdrop) and each frame only where people and moving
# parts are; the empty cell (the background to learn) is rendered once per cell, not per run.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HEADLOC_BIN:-build/bin}  # the programs' folder (another build's to compare)
seconds=10
safe_seconds=
seeds="1"
jobs=2
phase=all
out=out/sequences
from=
cell_extra=
reset_at=
default_config=0
hold_s=0.3  # the cells' hold_time_s (cell.yml below)
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --safe-seconds) safe_seconds=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --phase) phase=$2; shift 2 ;;
    --from) from=$2; phase=monitor; shift 2 ;;
    --cell-extra) cell_extra=$(realpath "$2"); shift 2 ;;
    --reset-at) reset_at=$2; shift 2 ;;
    --default-config) default_config=1; shift ;;
    -h|--help) sed -n '2,30p' "$0"; exit 0 ;;
    -*) echo "sequences.sh: unknown option $1" >&2; exit 2 ;;
    *) break ;;
  esac
done
safe_seconds=${safe_seconds:-$seconds}
families=("$@")
if [ ${#families[@]} -eq 0 ]; then
  mapfile -t families < <($bin/monitor-make-sequence --list | awk '{print $1}')
fi
mapfile -t safe < <($bin/monitor-make-sequence --list | awk '$2 == "safe" {print $1}')
mkdir -p "$out"

# --from: a replay folder of the earlier run as this run's, without writing there.
link_replay() {
  local src=$1 dst=$2
  [ -f "$src/rendered" ] || return 0
  [ -f "$dst/rendered" ] && return 0
  mkdir -p "$dst/replay"
  ln -sfn "$(realpath "$src/replay/frames")" "$dst/replay/frames"
  for f in rig.yml timestamps.csv truth.csv; do
    [ -f "$src/replay/$f" ] && cp "$src/replay/$f" "$dst/replay/$f"
  done
  cp "$src/make.log" "$dst/make.log" 2> /dev/null || true
  touch "$dst/rendered"
}
if [ -n "$from" ]; then
  for d in "$from"/*/; do
    link_replay "${d%/}" "$out/$(basename "$d")"
  done
fi

# The empty cell of a family (reach_table has a table; the others share the plain cell).
cell_of() { [ "$1" = reach_table ] && echo table || echo plain; }

# One family and seed: render (DIR/rendered), then learn the background and run the monitor
# (DIR/done).
run_one() {
  local family=$1 seed=$2 secs=$3 dir=$out/$1-$2
  local empty=$out/empty-$(cell_of "$1")
  if [ "$phase" != monitor ] && [ ! -f "$dir/rendered" ]; then
    rm -rf "$dir"
    mkdir -p "$dir"
    local t0=$SECONDS
    nice -n 10 $bin/monitor-make-sequence --family "$family" --seed "$seed" \
      --seconds "$secs" --out "$dir/replay" > "$dir/make.log" 2> "$dir/make.err"
    echo "render_s=$((SECONDS - t0))" > "$dir/timing"
    touch "$dir/rendered"
  fi
  [ "$phase" = render ] && return 0
  [ -f "$dir/rendered" ] || return 0
  [ "$phase" = all ] && [ -f "$dir/done" ] && return 0
  while [ ! -f "$empty/rendered" ]; do sleep 1; done
  local t1=$SECONDS
  local commissioning=
  [ "$default_config" = 1 ] || commissioning=$($bin/monitor-make-sequence --family "$family" --commissioning)
  local resets=() frames=$reset_at
  if [ -z "$frames" ] && [ -n "$commissioning" ]; then
    frames=$($bin/monitor-make-sequence --family "$family" --reset-frames --hold-time-s "$hold_s")
  fi
  for n in $frames; do resets+=(--replay-reset-at "$n"); done
  cat > "$dir/cell.yml" <<YAML
# Generated by scripts/sequences.sh: the demo's cell and zones (docs/monitor.md).
rig: replay/rig.yml
skin_model: $PWD/models/skin_default.yml
background: background.yml
hazard: $(sed -n 's/^hazard: //p' "$dir/make.log")
zones:
  - {name: approach, kind: warning, distance_m: 3.0}
  - {name: near, kind: slow, distance_m: 2.2}
  - {name: danger, kind: stop, distance_m: 1.6}
hold_time_s: $hold_s
restart_interlock: false
presence: {learn_frames: 10}
coverage: {warn_only: true}   # the rendered walk-in's stop zone is 22% out of view towards the camera: warned, not refused (docs/commissioning.md)
YAML
  # An extra file's top-level keys replace the config's; its text is appended.
  add_extra() {
    local keys
    keys=$(sed -n 's/^\([a-z_0-9]*\):.*/\1/p' "$2" | paste -sd'|')
    grep -Ev "^($keys):" "$1/cell.yml" > "$1/cell.yml.new"
    echo "# From $3:" >> "$1/cell.yml.new"
    cat "$2" >> "$1/cell.yml.new"
    mv "$1/cell.yml.new" "$1/cell.yml"
  }
  [ -n "$cell_extra" ] && add_extra "$dir" "$cell_extra" "--cell-extra $cell_extra"
  if [ -n "$commissioning" ]; then
    printf '%s\n' "$commissioning" > "$dir/commissioning.yml"
    add_extra "$dir" "$dir/commissioning.yml" "monitor-make-sequence --family $family --commissioning"
  fi
  echo "${frames}" > "$dir/reset_at"
  rm -f "$dir/background.yml" "$dir/status.jsonl" "$dir/events.jsonl" "$dir/done"
  nice -n 10 $bin/headloc-monitor --config "$dir/cell.yml" --replay "$empty/replay" \
    --learn-background > "$dir/learn.log" 2>&1
  nice -n 10 $bin/headloc-monitor --config "$dir/cell.yml" --replay "$dir/replay" \
    --status-log "$dir/status.jsonl" --events "$dir/events.jsonl" "${resets[@]}" \
    > "$dir/run.log" 2>&1 || true
  echo "monitor_s=$((SECONDS - t1))" >> "$dir/timing"
  touch "$dir/done"
  echo "== $family seed $seed: $(wc -l < "$dir/status.jsonl") status lines ($(tr '\n' ' ' < "$dir/timing"))" >&2
}
export -f run_one cell_of
export out phase bin cell_extra reset_at default_config hold_s

# The empty cells first (1 s each, seed 1: the background is learned from 10 frames).
for family in "${families[@]}"; do
  empty=$out/empty-$(cell_of "$family")
  if [ "$phase" != monitor ] && [ ! -f "$empty/rendered" ]; then
    rm -rf "$empty"
    mkdir -p "$empty"
    nice -n 10 $bin/monitor-make-sequence --family "$family" --seed 1 --seconds 1 --empty \
      --out "$empty/replay" > /dev/null 2>&1
    touch "$empty/rendered"
  fi
done

tasks=()
for seed in $seeds; do
  for family in "${families[@]}"; do
    secs=$seconds
    for s in "${safe[@]}"; do [ "$s" = "$family" ] && secs=$safe_seconds; done
    tasks+=("$family $seed $secs")
  done
done
printf '%s\n' "${tasks[@]}" | xargs -P "$jobs" -L 1 bash -c 'run_one "$@"' _
[ "$phase" = render ] && exit 0

runs=()
first=
for family in "${families[@]}"; do
  for seed in $seeds; do
    dir=$out/$family-$seed
    [ -f "$dir/done" ] || continue  # not rendered (a render stopped early)
    runs+=(--run "$family:$dir/replay:$dir/status.jsonl")
    first=${first:-$dir}
  done
done
# The figures are for these families' own seeds; nothing was tuned on them (the monitor's
# thresholds come from the head and presence issues' own families).
status=0
$bin/monitor_eval --config "$first/cell.yml" "${runs[@]}" \
  --json "$out/sequences.json" > "$out/sequences.txt" || status=$?
cat "$out/sequences.txt"
exit $status
