"""`check.py pendulum-statistics`: episode statistics of the balance pendulums in both engines under
open-loop policies, as `walker-statistics` does for the walkers: `inverted-pendulum`
(`InvertedPendulumBulletEnv-v0`) or `inverted-double-pendulum`
(`InvertedDoublePendulumBulletEnv-v0`).

Episode i of a policy, in both engines: PyBullet's own reset, `env.seed(i); env.reset()` (the
hinge angles at U(-0.1, 0.1), everything else at rest); ours from the same angles through
`learner trajectory --state`; the same action sequence; the episode ends where the env ends it
(the single pole past |theta| > 0.2; the double's second pole COM below 0.7 m), or after 1000
steps. Per episode: the return, the length, whether it ended early, the final |theta|
(`final abs(θ)`), and for the double pendulum the summed distance penalty (`distance`,
PyBullet's `-dist_penalty` term; its alive bonus is 10 per step, the length's).
"""

import json
import os
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import pybullet_shim
from ant_statistics import MAX_STEPS, print_agreement_table

ENVS = {
    "inverted-pendulum": "InvertedPendulumBulletEnv-v0",
    "inverted-double-pendulum": "InvertedDoublePendulumBulletEnv-v0",
}
DOUBLE = "inverted-double-pendulum"
POLICIES = {
    "zero": "a = 0",
    "uniform-random": "a ~ U(-1, 1) each step, numpy default_rng(episode)",
    "constant": "a = +0.5",
}

_ENV = {}


def quantities(env_name):
    base = ["return", "length", "fell", "final abs(θ)"]
    return base + ["distance"] if env_name == DOUBLE else base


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


def _pybullet_env(env_name):
    if env_name not in _ENV:
        _ENV[env_name] = pybullet_shim.make_connected(env_name)
    return _ENV[env_name]


def _hinges(env_name, env):
    """The reset's hinge angles: [theta] or [theta, gamma]."""
    angles = [float(env.robot.j1.current_position()[0])]
    if env_name == DOUBLE:
        angles.append(float(env.robot.j2.current_position()[0]))
    return angles


def initial_angles(env_name, episodes):
    env = _pybullet_env(env_name)
    out = []
    for i in range(episodes):
        env.seed(i)
        env.reset()
        out.append(_hinges(env_name, env))
    return out


def _record(env_name, rewards, distance, final_theta, terminated):
    rec = {"return": float(np.sum(rewards)), "length": len(rewards),
           "fell": float(bool(terminated)), "final abs(θ)": abs(float(final_theta))}
    if env_name == DOUBLE:
        rec["distance"] = float(distance)
    return rec


def pybullet_episodes(env_name, policy, episodes):
    env = _pybullet_env(env_name)
    out = []
    for i in episodes:
        env.seed(i)
        env.reset()
        rewards, distance, done = [], 0.0, False
        for a in actions(policy, i):
            _, r, done, _ = env.step(a)
            rewards.append(float(r))
            if env_name == DOUBLE:
                distance += env.rewards[1]
            if done:
                break
        theta = env.robot.j1.current_position()[0]
        out.append((i, _record(env_name, rewards, distance, theta, done)))
    return out


def our_episodes(env_name, learner, policy, episodes, angles):
    out = []
    fd, path = tempfile.mkstemp(suffix=".txt")
    os.close(fd)
    try:
        for i in episodes:
            with open(path, "w") as f:
                for a in actions(policy, i):
                    f.write(repr(float(a[0])) + "\n")
            hinges = [repr(float(np.float32(v))) for v in angles[i]]
            state = ",".join(["0", "0", hinges[0], "0"] + ([hinges[1], "0"] if env_name == DOUBLE else []))
            text = subprocess.run(
                [learner, "trajectory", "--env", env_name, "--state", state, "--actions", path],
                check=True, capture_output=True, text=True,
            ).stdout
            steps = [json.loads(line) for line in text.splitlines()[1:]]
            rewards = [s["reward"] for s in steps]
            # The alive bonus is 10 per step; the rest of each reward is the distance term.
            distance = sum(r - 10.0 for r in rewards) if env_name == DOUBLE else 0.0
            out.append((i, _record(env_name, rewards, distance, steps[-1]["state"]["theta"],
                                   steps[-1]["terminated"])))
    finally:
        os.unlink(path)
    return out


def statistics(args):
    env_name = args.env
    n = args.episodes
    policies = args.policies or list(POLICIES)
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise SystemExit(f"unknown policies {unknown}: expected some of {list(POLICIES)}")
    chunks = [list(range(n))[k::2] for k in range(2)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        angles = pool.submit(initial_angles, env_name, n).result()
        jobs = []
        for policy in policies:
            for c in chunks:
                jobs.append(("PyBullet", policy, pool.submit(pybullet_episodes, env_name, policy, c)))
                jobs.append(("ours", policy,
                             pool.submit(our_episodes, env_name, args.learner, policy, c, angles)))
        results = {}
        for engine, policy, job in jobs:
            results.setdefault((engine, policy), []).extend(job.result())
    for key in results:
        results[key] = [rec for _, rec in sorted(results[key], key=lambda x: x[0])]
    print(f"{env_name} ({ENVS[env_name]} / ours), {n} episodes per policy per engine, at "
          f"most {MAX_STEPS} steps. Episode i starts from PyBullet's reset `env.seed(i); "
          f"env.reset()`, ours from the same hinge angles, under the same actions. Mean ± SE over "
          f"episodes; \"fell\": the fraction that ended early. Agree: |Δ| <= 2 combined SE.")
    print()
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_agreement_table(results, policies, quantities(env_name))
