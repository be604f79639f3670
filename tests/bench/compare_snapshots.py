#!/usr/bin/env python3
"""Compares two behaviour snapshots (tests/bench/behaviour_snapshot.sh): every run's
trajectory.tum, folds.json, report.json and frames.jsonl must be identical, less the timings
(frames.jsonl's "timings") and the fields named with --ignore (e.g. fields a change added).

  compare_snapshots.py BEFORE AFTER [--ignore FIELD ...]

Prints one line per differing file and exits 1 when any differs or is missing."""
import argparse
import json
import pathlib
import sys


def strip(value, ignore):
    if isinstance(value, dict):
        return {k: strip(v, ignore) for k, v in value.items() if k not in ignore}
    if isinstance(value, list):
        return [strip(v, ignore) for v in value]
    return value


def load(path, ignore):
    if path.suffix == ".jsonl":
        return [strip(json.loads(line), ignore) for line in path.read_text().splitlines() if line.strip()]
    if path.suffix == ".json":
        return strip(json.loads(path.read_text()), ignore)
    return path.read_text()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--ignore", nargs="*", default=[])
    args = ap.parse_args()
    ignore = {"timings", *args.ignore}
    before, after = pathlib.Path(args.before), pathlib.Path(args.after)
    names = ("trajectory.tum", "folds.json", "report.json", "frames.jsonl")
    files = sorted(p.relative_to(before) for p in before.rglob("*") if p.name in names)
    if not files:
        print(f"no runs in {before}")
        return 1
    bad = 0
    for rel in files:
        other = after / rel
        if not other.exists():
            print(f"missing: {rel}")
            bad += 1
            continue
        a, b = load(before / rel, ignore), load(other, ignore)
        if a != b:
            detail = ""
            if isinstance(a, list) and isinstance(b, list):
                diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
                detail = f" (lines {len(a)} vs {len(b)}, first differing line {diff[0] if diff else min(len(a), len(b))})"
            print(f"differs: {rel}{detail}")
            bad += 1
    extra = sorted(p.relative_to(after) for p in after.rglob("*") if p.name in names and not (before / p.relative_to(after)).exists())
    for rel in extra:
        print(f"only in {after}: {rel}")
    print(f"{len(files) - bad} of {len(files)} files identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
