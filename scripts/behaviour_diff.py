#!/usr/bin/env python3
"""Compares two behaviour snapshots written by scripts/behaviour.sh.

Every JSON file of the first folder must exist in the second and hold the same values, except the
keys that measure time (their names are listed in TIMING_KEYS) and the kitti_track result folder
(a fresh temporary path per run). Numbers must be equal to the last bit: a refactoring that claims
to change nothing changes no digit. Prints every difference with its JSON path; exits 1 if there is
one, 2 if a file is missing or unreadable.
"""
import json
import pathlib
import sys

TIMING_KEYS = {
    "frames_per_second",
    "mean_ms_per_call",
    "ms_per_call",
    "ms_per_frame",
    "time_s",
    "total_time_s",
    "results_dir",
}


def differences(a, b, path, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key in TIMING_KEYS:
                continue
            if key not in a or key not in b:
                out.append(f"{path}/{key}: only in {'the second' if key not in a else 'the first'}")
                continue
            differences(a[key], b[key], f"{path}/{key}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} entries against {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            differences(x, y, f"{path}[{i}]", out)
    elif a != b or type(a) is not type(b):
        out.append(f"{path}: {a!r} against {b!r}")


def main():
    if len(sys.argv) != 3:
        print(f"usage: {sys.argv[0]} SNAPSHOT_A SNAPSHOT_B", file=sys.stderr)
        return 2
    first, second = (pathlib.Path(p) for p in sys.argv[1:])
    files = sorted(p.name for p in first.glob("*.json"))
    if not files:
        print(f"{first}: no JSON files", file=sys.stderr)
        return 2
    status = 0
    for name in files:
        try:
            a = json.loads((first / name).read_text())
            b = json.loads((second / name).read_text())
        except (OSError, json.JSONDecodeError) as error:
            print(f"{name}: {error}", file=sys.stderr)
            return 2
        found = []
        differences(a, b, "", found)
        print(f"{name}: {'identical' if not found else f'{len(found)} differences'}")
        for line in found[:20]:
            print(f"  {line}")
        if found:
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
