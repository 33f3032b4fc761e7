#!/usr/bin/env bash
# Installs what is missing, builds headloc (Release) and runs the main job on bundled sample data:
# the disparity of a bundled Middlebury pair, scored against its ground truth.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh release
mkdir -p out
scene=data/middlebury/cones
echo "== headloc disparity on Middlebury 2003 'Cones' (quarter size, 64 disparities)"
build/bin/headloc disparity --left $scene/im2.png --right $scene/im6.png \
  --max-disparity 64 --block 9 --out out/cones_disparity.pfm --color out/cones_disparity.png \
  --gt $scene/disp2.png --gt-scale 4 --repeat 5
echo "wrote out/cones_disparity.pfm and out/cones_disparity.png"
