#!/usr/bin/env python3
"""The markdown table of docs/monitor.md "Sequences" from monitor_eval --json output.

    scripts/sequences_table.py SEQUENCES.json
"""
import json
import sys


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
            f'{f["false_stops"]} / {f["false_slows"]} |')


def main():
    j = json.load(open(sys.argv[1]))
    print("| family | frames | laxer frames | fault frames missed | person-frames missed: warning "
          "| slow | stop | time to WARNING (s, median/max) | to SLOW | to STOP | to FAULT "
          "| false stops / slows |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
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
              f'({s["false_slows_per_hour"]}/h, < {s["false_slows_per_hour_upper95"]}/h at 95%).')


if __name__ == "__main__":
    main()
