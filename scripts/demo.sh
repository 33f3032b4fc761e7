#!/usr/bin/env bash
# Installs what is missing, builds headloc (Release) and runs the main job on sample data:
#  1. the workcell monitor on a walk-in replay: a person walks up to the hazard and back, with three
#     frames where the right camera is black (the replay is rendered by the bundled generator from
#     the face photos in data/faces, deterministically, the first time: 2 x 90 640x480 frames are
#     20 MB of JPEG, too much to keep in the repository);
#  2. the disparity of a bundled Middlebury pair, scored against its ground truth.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh release
demo=out/demo
mkdir -p $demo

echo "== rendering the walk-in replay (once) into $demo/walkin and the empty cell into $demo/empty"
if [ ! -f $demo/walkin/timestamps.csv ] || [ ! -f $demo/walkin/hazard.txt ]; then
  rm -rf $demo/walkin $demo/empty
  build/bin/monitor-make-walkin --out $demo/walkin --frames 90 --black 40:42 --jpeg-quality 90 \
    > $demo/walkin.log
  sed -n 's/^hazard: //p' $demo/walkin.log > $demo/walkin/hazard.txt
  build/bin/monitor-make-walkin --out $demo/empty --frames 10 --empty 1 --jpeg-quality 90 > /dev/null
fi
cat > $demo/cell.yml <<YAML
# The demo cell (docs/monitor.md lists every key). Paths are relative to this file.
rig: walkin/rig.yml
skin_model: ../../models/skin_workcell.yml
background: background.yml
hazard: $(cat $demo/walkin/hazard.txt)
zones:
  - {name: approach, kind: warning, distance_m: 3.0}
  - {name: near, kind: slow, distance_m: 2.2}
  - {name: danger, kind: stop, distance_m: 1.6}   # at least ISO 13855's S (1.52 m, --print-iso13855)
hold_time_s: 0.3
restart_interlock: false
presence: {learn_frames: 10}
coverage: {warn_only: true}   # the rendered walk-in's stop zone is 22% out of view towards the camera: warned, not refused (docs/commissioning.md)
YAML

echo "== headloc-monitor --learn-background on the empty cell"
build/bin/headloc-monitor --config $demo/cell.yml --replay $demo/empty --learn-background
echo "== headloc-monitor on the walk-in replay"
# --replay-rate max (the default) judges the time-based faults on the replay's clock with a
# declared budget of one frame period (--replay-budget-ms), so everything below but the timings
# at the end is the same on any machine, however fast or loaded (docs/monitor.md, "Replays").
rm -f $demo/events.jsonl
build/bin/headloc-monitor --config $demo/cell.yml --replay $demo/walkin \
  --status-log $demo/status.jsonl --events $demo/events.jsonl > $demo/monitor.out
grep -v '^processing ms' $demo/monitor.out
echo "== every 5th frame: the person's true floor distance from the hazard, and what the monitor said"
echo "frame  true_m  state    nearest_m  faults"
paste -d'|' <(tail -n +2 $demo/walkin/truth.csv | cut -d, -f1,2) $demo/status.jsonl |
  sed -E 's/^([0-9]+),([0-9.]+)\|.*"state": "([A-Z]+)", "nearest_m": ([0-9.null]+), "faults": \[(.*)\]\}$/\1 \2 \3 \4 \5/' |
  awk 'NR % 5 == 1 { printf "%s   %5.2f   %-8s %-9s  %s\n", $1, $2, $3, $4, $5 }'
echo "state changes (from $demo/events.jsonl):"
grep '"event": "state"' $demo/events.jsonl |
  sed -E 's/.*"frame": "([0-9]*)", "from": "([A-Z]+)", "to": "([A-Z]+)", "reason": "([^"]*)".*/  \1 \2 -> \3: \4/' 
echo "wrote $demo/status.jsonl and $demo/events.jsonl"
echo "monitor timings on this machine (they differ from machine to machine; the states do not):"
grep '^processing ms' $demo/monitor.out | sed 's/^/  /'

scene=data/middlebury/cones
echo "== headloc disparity on Middlebury 2003 'Cones' (quarter size, 64 disparities)"
build/bin/headloc disparity --left $scene/im2.png --right $scene/im6.png \
  --max-disparity 64 --block 9 --out out/cones_disparity.pfm --color out/cones_disparity.png \
  --gt $scene/disp2.png --gt-scale 4 --repeat 5
echo "wrote out/cones_disparity.pfm and out/cones_disparity.png"
