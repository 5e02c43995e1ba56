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

from functools import partial

import numpy as np

import pybullet_shim
from ant_statistics import MAX_STEPS, print_agreement_table
from engine_pairs import both_engines, chosen_policies, trajectory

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
    for i in episodes:
        hinges = [repr(float(np.float32(v))) for v in angles[i]]
        state = ",".join(["0", "0", hinges[0], "0"] + ([hinges[1], "0"] if env_name == DOUBLE else []))
        steps = trajectory(learner, env_name, state, actions(policy, i))
        rewards = [s["reward"] for s in steps]
        # The alive bonus is 10 per step; the rest of each reward is the distance term.
        distance = sum(r - 10.0 for r in rewards) if env_name == DOUBLE else 0.0
        out.append((i, _record(env_name, rewards, distance, steps[-1]["state"]["theta"],
                               steps[-1]["terminated"])))
    return out


def statistics(args):
    env_name = args.env
    n = args.episodes
    policies = chosen_policies(args.policies, POLICIES)
    results = both_engines(n, policies, partial(initial_angles, env_name),
                           partial(pybullet_episodes, env_name),
                           partial(our_episodes, env_name, args.learner))
    print(f"{env_name} ({ENVS[env_name]} / ours), {n} episodes per policy per engine, at "
          f"most {MAX_STEPS} steps. Episode i starts from PyBullet's reset `env.seed(i); "
          f"env.reset()`, ours from the same hinge angles, under the same actions. Mean ± SE over "
          f"episodes; \"fell\": the fraction that ended early. Agree: |Δ| <= 2 combined SE.")
    print()
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_agreement_table(results, policies, quantities(env_name))
