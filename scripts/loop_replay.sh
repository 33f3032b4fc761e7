#!/usr/bin/env bash
# A long replay folder made of rendered ones, without rendering more: frames/NNNNN_{left,right}.png
# are symbolic links that cycle through the frames of the given replay folders (in order, then
# again from the first), timestamps.csv numbers them at 30 fps, truth.csv is the sources' truth
# renumbered (so monitor_eval scores the long run), rig.yml is the first source's. The sources
# must share one cell (one rig and one background). What was looped is written to LOOPED.txt.
#
#   scripts/loop_replay.sh --frames 18000 --out DIR SRC_REPLAY [SRC_REPLAY ...]
set -euo pipefail
frames=
out=
while [ $# -gt 0 ]; do
  case "$1" in
    --frames) frames=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    -*) echo "loop_replay.sh: unknown option $1" >&2; exit 2 ;;
    *) break ;;
  esac
done
[ -n "$frames" ] && [ -n "$out" ] && [ $# -gt 0 ] || { sed -n '2,9p' "$0" >&2; exit 2; }
[ -e "$out" ] && { echo "loop_replay.sh: $out exists" >&2; exit 2; }
mkdir -p "$out/frames"
sources=()
for s in "$@"; do sources+=("$(cd "$s" && pwd)"); done
cp "${sources[0]}/rig.yml" "$out/rig.yml"
python3 - "$frames" "$out" "${sources[@]}" <<'PY'
import csv, os, sys
n, out, sources = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
src = []  # (dir, name) of every source frame, in order
truth = {}
for d in sources:
    names = sorted({f.split('_')[0] for f in os.listdir(os.path.join(d, 'frames'))}, key=int)
    src += [(d, x) for x in names]
    with open(os.path.join(d, 'truth.csv')) as f:
        r = csv.reader(f)
        header = next(r)
        for row in r:
            truth.setdefault((d, row[0]), []).append(row)
width = max(4, len(str(n - 1)))
with open(os.path.join(out, 'timestamps.csv'), 'w') as ts, \
        open(os.path.join(out, 'truth.csv'), 'w', newline='') as tr:
    ts.write('frame,t_left_ns,t_right_ns\n')
    w = csv.writer(tr, lineterminator='\n')
    w.writerow(header)
    for i in range(n):
        d, x = src[i % len(src)]
        name = str(i).zfill(width)
        ext = '.png' if os.path.exists(os.path.join(d, 'frames', x + '_left.png')) else '.jpg'
        for side in ('left', 'right'):
            os.symlink(os.path.join(d, 'frames', f'{x}_{side}{ext}'),
                       os.path.join(out, 'frames', f'{name}_{side}{ext}'))
        t = 1000000000 + i * 33333333
        ts.write(f'{name},{t},{t}\n')
        for row in truth.get((d, x), []):
            w.writerow([name] + row[1:])
with open(os.path.join(out, 'LOOPED.txt'), 'w') as f:
    f.write(f'{n} frames cycling through {len(src)} rendered frames '
            f'({n / len(src):.2f} passes) of: {" ".join(sources)}\n')
PY
cat "$out/LOOPED.txt"
