#!/usr/bin/env python3
"""When did a run first reach a return? Reads RUN_DIR/metrics.jsonl and prints, as one JSON line:
the wall time (system/wall_s, from the run's start) and env steps at which the mean episodic
return over the last WINDOW iterations first reached THRESHOLD, the steps per second over the
whole run, and the mean return of the last 20 iterations. Standard library only.

    tools/solve_time.py RUN_DIR [--threshold 800] [--window 10]
"""
import argparse
import json
from pathlib import Path


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--threshold", type=float, default=800.0)
    parser.add_argument("--window", type=int, default=10)
    args = parser.parse_args()
    lines = [json.loads(l) for l in (args.run_dir / "metrics.jsonl").read_text().splitlines()]
    returns = []
    solved = None
    for line in lines:
        r = line.get("charts/episodic_return")
        if r is not None:
            returns.append(r)
        recent = returns[-args.window :]
        if solved is None and len(recent) == args.window and sum(recent) / args.window >= args.threshold:
            solved = {"wall_s": line.get("system/wall_s"), "global_step": line["global_step"]}
    last = lines[-1]
    tail = [l["charts/episodic_return"] for l in lines[-20:] if l.get("charts/episodic_return") is not None]
    print(json.dumps({
        "run_dir": str(args.run_dir),
        "solved_at": solved,
        "steps_per_s": last["global_step"] / last["system/wall_s"] if last.get("system/wall_s") else None,
        "last20_mean_return": sum(tail) / len(tail) if tail else None,
        "global_step": last["global_step"],
    }))


if __name__ == "__main__":
    main()
