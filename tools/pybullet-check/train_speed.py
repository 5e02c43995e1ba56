#!/usr/bin/env python3
"""Training throughput side by side: our default command (`learner --env ENV`, the study preset,
2 actors, N·T = 2048) and Stable-Baselines3's PPO with the study's hyperparameters in PyBullet
(`sb3_transfer.py`'s settings: 2 environments of 1024 steps, one torch thread), the same number
of env steps each unless `--sb3-steps` says otherwise, one after the other on this machine.
`--hyperparameters zoo` runs both with rl-baselines3-zoo's tuned ones instead (`learner
--preset zoo`, `sb3_transfer.py --hyperparameters zoo`: 16 environments of 512 steps, 20 epochs
of minibatch 128 through ReLU 256-256, gSDE).

    VENV/bin/python tools/pybullet-check/train_speed.py [--envs hopper walker2d] [--steps 40960]
    VENV/bin/python tools/pybullet-check/train_speed.py --hyperparameters zoo --steps 81920
    VENV/bin/python tools/pybullet-check/train_speed.py --steps 1001472 --sb3-steps 102400

Ours is timed from the process's start to its exit (start-up, actor spawning and the final
checkpoint included); SB3 from building its environments and model to the end of `learn()`
(which `sb3_transfer.train` also prints alone). Our start-up is a second or two, so a short run
undercounts our rate; `--steps 1001472` (the paper's 1M, whole iterations) amortizes it, and
`--sb3-steps` keeps SB3's side to a length that does not take half an hour (its rate has no
start-up in it). Prints one JSON line per environment with both rates and their ratio. Read
them only from a machine doing nothing else: each engine is timed on its own.
"""
import argparse
import json
import os
import subprocess
import tempfile
import time

import sb3_transfer


def ours(learner, env_name, steps, which):
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        subprocess.run([learner, "--env", env_name, "--preset", which, "--total-steps", str(steps),
                        "--run-dir",
                        os.path.join(run_dir, "run"), "--progress", "never",
                        "--checkpoint-every", "0"],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return steps / (time.perf_counter() - start)


def sb3(env_name, steps, which):
    start = time.perf_counter()
    sb3_transfer.train(env_name, steps, seed=1, save=None, which=which)
    return steps / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["hopper", "walker2d", "half-cheetah"],
                        choices=sorted(sb3_transfer.DIMS))
    parser.add_argument("--steps", type=int, default=40960,
                        help="env steps of each run (a multiple of one iteration's: 2048 for "
                             "the study's, 8192 for the zoo's on the walkers)")
    parser.add_argument("--sb3-steps", type=int,
                        help="SB3's env steps (default: --steps; also a multiple of one iteration's)")
    parser.add_argument("--hyperparameters", choices=["study", "zoo"], default="study")
    parser.add_argument("--learner", default="target/release/learner")
    args = parser.parse_args()
    sb3_steps = args.sb3_steps or args.steps
    for env_name in args.envs:
        rate_ours = ours(args.learner, env_name, args.steps, args.hyperparameters)
        rate_sb3 = sb3(env_name, sb3_steps, args.hyperparameters)
        print(json.dumps({"env": env_name, "hyperparameters": args.hyperparameters,
                          "steps": args.steps, "sb3_steps": sb3_steps,
                          "ours_steps_per_s": round(rate_ours, 1),
                          "sb3_steps_per_s": round(rate_sb3, 1),
                          "ratio": round(rate_ours / rate_sb3, 2)}), flush=True)


if __name__ == "__main__":
    main()
