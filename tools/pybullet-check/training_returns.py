"""Mean training return of runs at given env steps, ours and Stable-Baselines3's side by side.

    python3 tools/pybullet-check/training_returns.py RUN_DIR… [--at 500000 2000000]

A directory with `metrics.jsonl` is one of ours: the mean of the last 20 iterations' episodic
return up to the step. One with SB3 Monitor CSVs (`monitor-*.monitor.csv`, as `sb3_transfer.py
--save` keeps them) is SB3's: the mean of its last 40 episodes up to the step (as many episodes
as 20 iterations of 2 × 1024 Ant steps hold), an episode's step being its env's cumulative steps
times the number of envs (they step in lockstep). "Up to S" allows one iteration (2048 steps)
past S, so that a run of S steps counts at S though its last iteration ends a little after.
"""

import argparse
import csv
import glob
import json
import os

SLACK = 2048
OURS_ITERATIONS = 20
SB3_EPISODES = 40


def sb3_episodes(monitors):
    episodes = []
    for path in monitors:
        steps = 0
        with open(path) as f:
            rows = list(csv.reader(f))[2:]  # a JSON comment line, then the header
        for ret, length, _ in rows:
            steps += int(length)
            episodes.append((len(monitors) * steps, float(ret)))
    return sorted(episodes)


def our_iterations(directory):
    with open(os.path.join(directory, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    return [(r["global_step"], r["charts/episodic_return"]) for r in rows
            if r.get("charts/episodic_return") is not None]


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR")
    parser.add_argument("--at", nargs="+", type=int, default=[500_000, 2_000_000])
    args = parser.parse_args()
    print("run", *(f"at {s}" for s in args.at), sep="\t")
    for run in args.runs:
        monitors = sorted(glob.glob(os.path.join(run, "monitor-*.monitor.csv")))
        if monitors:
            entries, last = sb3_episodes(monitors), SB3_EPISODES
        elif os.path.exists(os.path.join(run, "metrics.jsonl")):
            entries, last = our_iterations(run), OURS_ITERATIONS
        else:
            raise SystemExit(f"{run}: neither metrics.jsonl nor SB3 Monitor CSVs")
        cells = []
        for step in args.at:
            chosen = [r for s, r in entries if s <= step + SLACK][-last:]
            reached = entries and entries[-1][0] >= step - SLACK
            cells.append(f"{sum(chosen) / len(chosen):.0f}" if chosen and reached else "-")
        print(run, *cells, sep="\t")


if __name__ == "__main__":
    main()
