"""`check.py pendulum-statistics`: episode statistics of the balance pendulum
(`InvertedPendulumBulletEnv-v0`, ours `inverted-pendulum`) in both engines under open-loop
policies, as `walker-statistics` does for the walkers.

Episode i of a policy, in both engines: PyBullet's own reset, `env.seed(i); env.reset()` (the
hinge at U(-0.1, 0.1), everything else at rest); ours from the same angle through
`learner trajectory --env inverted-pendulum --state 0,0,theta0,0`; the same action sequence; the
episode ends after the step that leaves |theta| > 0.2, or after 1000 steps. Per episode: the
return (1 per step), the length, whether it ended early, and the final |theta| (`final abs(θ)`).
"""

import json
import os
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import pybullet_shim
from ant_statistics import MAX_STEPS, print_agreement_table

ENV = "inverted-pendulum"
POLICIES = {
    "zero": "a = 0",
    "uniform-random": "a ~ U(-1, 1) each step, numpy default_rng(episode)",
    "constant": "a = +0.5",
}
QUANTITIES = ["return", "length", "fell", "final abs(θ)"]

_ENV = None


def actions(policy, episode):
    if policy == "zero":
        a = np.zeros((MAX_STEPS, 1))
    elif policy == "uniform-random":
        a = np.random.default_rng(episode).uniform(-1.0, 1.0, size=(MAX_STEPS, 1))
    elif policy == "constant":
        a = np.full((MAX_STEPS, 1), 0.5)
    else:
        raise ValueError(policy)
    return a.astype(np.float32)


def _pybullet_env():
    global _ENV
    if _ENV is None:
        _ENV = pybullet_shim.make_connected(ENV)
    return _ENV


def initial_angles(episodes):
    env = _pybullet_env()
    angles = []
    for i in range(episodes):
        env.seed(i)
        env.reset()
        angles.append(float(env.robot.j1.current_position()[0]))
    return angles


def _record(rewards, final_theta, terminated):
    return {"return": float(np.sum(rewards)), "length": len(rewards),
            "fell": float(bool(terminated)), "final abs(θ)": abs(float(final_theta))}


def pybullet_episodes(policy, episodes):
    env = _pybullet_env()
    out = []
    for i in episodes:
        env.seed(i)
        env.reset()
        rewards, done = [], False
        for a in actions(policy, i):
            _, r, done, _ = env.step(a)
            rewards.append(float(r))
            if done:
                break
        out.append((i, _record(rewards, env.robot.theta, done)))
    return out


def our_episodes(learner, policy, episodes, angles):
    out = []
    fd, path = tempfile.mkstemp(suffix=".txt")
    os.close(fd)
    try:
        for i in episodes:
            with open(path, "w") as f:
                for a in actions(policy, i):
                    f.write(repr(float(a[0])) + "\n")
            state = f"0,0,{float(np.float32(angles[i]))!r},0"
            text = subprocess.run(
                [learner, "trajectory", "--env", ENV, "--state", state, "--actions", path],
                check=True, capture_output=True, text=True,
            ).stdout
            steps = [json.loads(line) for line in text.splitlines()[1:]]
            out.append((i, _record([s["reward"] for s in steps], steps[-1]["state"]["theta"],
                                   steps[-1]["terminated"])))
    finally:
        os.unlink(path)
    return out


def statistics(args):
    n = args.episodes
    policies = args.policies or list(POLICIES)
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise SystemExit(f"unknown policies {unknown}: expected some of {list(POLICIES)}")
    chunks = [list(range(n))[k::2] for k in range(2)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        angles = pool.submit(initial_angles, n).result()
        jobs = []
        for policy in policies:
            for c in chunks:
                jobs.append(("PyBullet", policy, pool.submit(pybullet_episodes, policy, c)))
                jobs.append(("ours", policy,
                             pool.submit(our_episodes, args.learner, policy, c, angles)))
        results = {}
        for engine, policy, job in jobs:
            results.setdefault((engine, policy), []).extend(job.result())
    for key in results:
        results[key] = [rec for _, rec in sorted(results[key], key=lambda x: x[0])]
    print(f"{ENV} (InvertedPendulumBulletEnv-v0 / ours), {n} episodes per policy per engine, at "
          f"most {MAX_STEPS} steps. Episode i starts from PyBullet's reset `env.seed(i); "
          f"env.reset()`, ours from the same hinge angle, under the same actions. Mean ± SE over "
          f"episodes; \"fell\": the fraction that ended early. Agree: |Δ| <= 2 combined SE.")
    print()
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_agreement_table(results, policies, QUANTITIES)
