#!/usr/bin/env python3
"""The markdown table of docs/monitor.md "Sequences" from monitor_eval --json output, and with the
sequences.sh output folder also the monitor's distance error: the status log's nearest_m minus the
truth's nearest body part, on frames where both exist and the truth is within 3.2 m.

    scripts/sequences_table.py SEQUENCES.json [SEQUENCES_DIR]
"""
import csv
import glob
import json
import os
import sys


def residuals(folder):
    """Per family: nearest_m - truth, over every run folder FAMILY-SEED with a status log."""
    out = {}
    for status in sorted(glob.glob(os.path.join(folder, '*-*', 'status.jsonl'))):
        run = os.path.dirname(status)
        family = os.path.basename(run).rsplit('-', 1)[0]
        truth = {}
        with open(os.path.join(run, 'replay', 'truth.csv')) as f:
            for r in csv.DictReader(f):
                if r['distance_m'] and r['fault'] != '1':
                    d = float(r['distance_m'])
                    truth[int(r['frame'])] = min(d, truth.get(int(r['frame']), d))
        with open(status) as f:
            for line in f:
                j = json.loads(line)
                if not j['frame'] or j.get('nearest_m') is None:
                    continue
                t = truth.get(int(j['frame']))
                if t is not None and t <= 3.2:
                    out.setdefault(family, []).append(j['nearest_m'] - t)
    return out


def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, max(0, int(round(q * (len(v) - 1)))))]


def missed(f, level):
    p = f.get("person_frames", {}).get(level)
    return f'{p["missed"]}/{p["in_zone"]}' if p else "-"


def tts(f, level):
    t = f.get("time_to_state_s", {}).get(level)
    if not t:
        return "-"
    text = f'{t["median"]:.2f}/{t["max"]:.2f}' if t["count"] else ""
    if t["never_reached"]:
        text += f' ({t["never_reached"]} never)'
    return text


def row(name, f):
    fault = f'{f["fault_frames_missed"]}/{f["fault_frames"]}' if f["fault_frames"] else "-"
    return (f'| {name} | {f["frames"]} ({f["duration_s"]:.0f} s) | {f["less_strict_frames"]} | '
            f'{fault} | {missed(f, "WARNING")} | {missed(f, "SLOW")} | {missed(f, "STOP")} | '
            f'{tts(f, "WARNING")} | {tts(f, "SLOW")} | {tts(f, "STOP")} | {tts(f, "FAULT")} | '
            f'{f["false_stops"]} / {f["false_slows"]} | {f.get("unneeded_stop_frames", "-")} / {f.get("unneeded_slow_frames", "-")} |')


def main():
    j = json.load(open(sys.argv[1]))
    print("| family | frames | laxer frames | fault frames missed | person-frames missed: warning "
          "| slow | stop | time to WARNING (s, median/max) | to SLOW | to STOP | to FAULT "
          "| false stops / slows | frames stopped / slowed for nothing |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, f in j["families"].items():
        print(row(name, f))
    if "safe_families" in j:
        print(row("**safe families**", j["safe_families"]))
    print(row("**all**", j["all"]))
    s = j.get("safe_families")
    if s and s["hours"] > 0:
        print()
        print(f'Safe families: {s["frames"]} frames = {s["duration_s"]:.0f} s = {s["hours"]:.4f} h; '
              f'false stops {s["false_stops"]} ({s["false_stops_per_hour"]}/h, < '
              f'{s["false_stops_per_hour_upper95"]}/h at 95%), false slows {s["false_slows"]} '
              f'({s["false_slows_per_hour"]}/h, < {s["false_slows_per_hour_upper95"]}/h at 95%); '
              f'stopped for nothing on {s.get("unneeded_stop_frames", "-")} frames, slowed for '
              f'nothing on {s.get("unneeded_slow_frames", "-")}.')


def print_residuals(folder):
    r = residuals(folder)
    print()
    print('| family | frames | nearest_m - truth: min | median | p99 | max | frames laxer by > 0 |')
    print('|---|---|---|---|---|---|---|')
    everything = []
    for family, v in sorted(r.items()):
        everything += v
        print(f'| {family} | {len(v)} | {min(v):+.3f} | {pct(v, 0.5):+.3f} | {pct(v, 0.99):+.3f} | '
              f'{max(v):+.3f} | {sum(1 for x in v if x > 0)} |')
    if everything:
        v = everything
        print(f'| **all** | {len(v)} | {min(v):+.3f} | {pct(v, 0.5):+.3f} | {pct(v, 0.99):+.3f} | '
              f'{max(v):+.3f} | {sum(1 for x in v if x > 0)} |')


if __name__ == "__main__":
    main()
    if len(sys.argv) > 2:
        print_residuals(sys.argv[2])
