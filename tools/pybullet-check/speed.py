#!/usr/bin/env python3
"""PyBullet's env steps per second under uniform random actions, one process, the figure
`learner bench` quotes beside our simulators. Run it on the machine whose bench you read: the
quote in the bench is from the machine it was first measured on.

    VENV/bin/python tools/pybullet-check/speed.py [--steps 20000] [--seed 0] [--envs ENV ...]

Episodes that end are reset (the reset is counted in the time, as an env's user pays it).
Prints one JSON line per environment, the best of three timed passes.
"""
import argparse
import json
import time

import numpy as np

import pybullet_shim


ENVS = ["pendulum-swingup", "inverted-pendulum", "inverted-double-pendulum", "reacher", "ant", "half-cheetah",
        "hopper", "walker2d"]


def steps_per_second(env_name, steps, seed):
    env = pybullet_shim.make(env_name)
    env.seed(seed)
    env.reset()
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.shape[0])).astype(np.float32)
    best = 0.0
    for _ in range(3):
        start = time.perf_counter()
        for action in actions:
            _, _, done, _ = env.step(action)
            if done:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", nargs="+", metavar="ENV", choices=ENVS, default=ENVS,
                        help="only these (default: all)")
    args = parser.parse_args()
    for env_name in args.envs:
        rate = steps_per_second(env_name, args.steps, args.seed)
        print(json.dumps({"env": env_name, "steps_per_s": round(rate, 1), "steps": args.steps}))


if __name__ == "__main__":
    main()
