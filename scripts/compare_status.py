#!/usr/bin/env python3
"""Frame-by-frame comparison of two sequences.sh runs on the same replays (docs/monitor.md,
"Machine volumes", Measured): for each FAMILY-SEED folder in both, the frames where run B is less
strict than run A, and per run the frames in STOP or FAULT with nobody in the cell (truth.csv has
no person on that frame) after the first frame that could be CLEAR.

  scripts/compare_status.py A_DIR B_DIR [--after N] [FAMILY-SEED ...]

--after N: count from replay frame N (default 0; the start-up FAULT and the reset that ends it
come before). Prints one line per run and a total; exits 1 if B is ever less strict than A.
"""
import argparse
import csv
import json
import os
import sys

STRICTNESS = {"CLEAR": 0, "WARNING": 1, "SLOW": 2, "STOP": 3, "FAULT": 4}


def states(path):
    with open(path) as f:
        return [json.loads(line)["state"] for line in f if line.strip()]


def occupied(truth_csv):
    """Frame index -> True if any person is in the cell on it (a distance is given)."""
    seen = {}
    with open(truth_csv) as f:
        for row in csv.DictReader(f):
            i = int(row["frame"])
            seen.setdefault(i, False)
            if row.get("person", "") != "" and row.get("distance_m", "") not in ("", "nan"):
                seen[i] = True
    return seen


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--after", type=int, default=0)
    p.add_argument("runs", nargs="*")
    o = p.parse_args()
    runs = o.runs or sorted(
        d for d in os.listdir(o.b)
        if os.path.isfile(os.path.join(o.a, d, "status.jsonl"))
        and os.path.isfile(os.path.join(o.b, d, "status.jsonl")))
    print(f"{'run':22} {'frames':>6} {'B<A':>5} {'A stop, nobody':>15} {'B stop, nobody':>15}")
    total = [0, 0, 0, 0]
    for run in runs:
        a = states(os.path.join(o.a, run, "status.jsonl"))
        b = states(os.path.join(o.b, run, "status.jsonl"))
        if len(a) != len(b):
            sys.exit(f"{run}: {len(a)} status lines in A, {len(b)} in B")
        truth = occupied(os.path.join(o.b, run, "replay", "truth.csv"))
        lax = nobody_a = nobody_b = 0
        for i in range(o.after, len(a)):
            lax += STRICTNESS[b[i]] < STRICTNESS[a[i]]
            empty = not truth.get(i, False)
            nobody_a += empty and STRICTNESS[a[i]] >= 3
            nobody_b += empty and STRICTNESS[b[i]] >= 3
        n = len(a) - o.after
        print(f"{run:22} {n:6d} {lax:5d} {nobody_a:15d} {nobody_b:15d}")
        for k, v in enumerate((n, lax, nobody_a, nobody_b)):
            total[k] += v
    print(f"{'all':22} {total[0]:6d} {total[1]:5d} {total[2]:15d} {total[3]:15d}")
    return 1 if total[1] else 0


if __name__ == "__main__":
    sys.exit(main())
