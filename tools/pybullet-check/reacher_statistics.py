"""`check.py reacher-statistics`: episode statistics of `reacher` (`ReacherBulletEnv-v0`) in both
engines under open-loop policies, as `walker-statistics` does for the walkers.

Episode i of a policy, in both engines: PyBullet's own reset, `env.seed(i); env.reset()` (the
target at U(-0.27, 0.27)², the shoulder and elbow at U(-3.14, 3.14), at rest); ours from the same
target and angles through `learner trajectory --state`; the same action sequence; 150 steps (the
registered time limit: the env never ends an episode itself). Per episode: the return, each reward
term summed (PyBullet's `env.rewards`: progress, electricity, stuck joint) and the final distance
|d| of the observation's fingertip-to-target vector.
"""

from functools import partial

import numpy as np

import pybullet_shim
from ant_statistics import print_agreement_table
from engine_pairs import both_engines, chosen_policies, trajectory

ENV = "reacher"
STEPS = 150
TERMS = ["progress", "electricity", "stuck joint"]
QUANTITIES = ["return"] + TERMS + ["final distance"]
POLICIES = {
    "zero": "a = 0",
    "uniform-random": "a ~ U(-1, 1)² each step, numpy default_rng(episode)",
    "constant": "a = (+0.5, +0.5)",
}

_ENV = {}


def actions(policy, episode):
    if policy == "zero":
        a = np.zeros((STEPS, 2))
    elif policy == "uniform-random":
        a = np.random.default_rng(episode).uniform(-1.0, 1.0, size=(STEPS, 2))
    elif policy == "constant":
        a = np.full((STEPS, 2), 0.5)
    else:
        raise ValueError(policy)
    return a.astype(np.float32)


def _pybullet_env():
    if ENV not in _ENV:
        _ENV[ENV] = pybullet_shim.make_connected(ENV)
    return _ENV[ENV]


def _reset_state(env):
    """The reset's (theta, gamma, target_x, target_y) as PyBullet holds them."""
    robot = env.robot
    return [float(robot.central_joint.current_position()[0]),
            float(robot.elbow_joint.current_position()[0]),
            float(robot.jdict["target_x"].current_position()[0]),
            float(robot.jdict["target_y"].current_position()[0])]


def initial_states(episodes):
    env = _pybullet_env()
    out = []
    for i in range(episodes):
        env.seed(i)
        env.reset()
        out.append(_reset_state(env))
    return out


def _record(rewards, terms, last_obs):
    rec = {"return": float(np.sum(rewards)),
           "final distance": float(np.hypot(last_obs[2], last_obs[3]))}
    for k, name in enumerate(TERMS):
        rec[name] = float(sum(t[k] for t in terms))
    return rec


def pybullet_episodes(policy, episodes):
    env = _pybullet_env()
    out = []
    for i in episodes:
        env.seed(i)
        env.reset()
        rewards, terms, obs = [], [], None
        for a in actions(policy, i):
            obs, r, _, _ = env.step(a)
            rewards.append(float(r))
            terms.append(list(env.rewards))
        out.append((i, _record(rewards, terms, obs)))
    return out


def our_episodes(learner, policy, episodes, states):
    out = []
    for i in episodes:
        theta, gamma, tx, ty = (repr(float(np.float32(v))) for v in states[i])
        state = ",".join([theta, "0", gamma, "0", tx, ty])
        steps = trajectory(learner, ENV, state, actions(policy, i))
        if len(steps) != STEPS:
            raise SystemExit(f"episode {i}: ours ran {len(steps)} steps, expected {STEPS}")
        out.append((i, _record([s["reward"] for s in steps], [s["terms"] for s in steps],
                               steps[-1]["obs"])))
    return out


def statistics(args):
    n = args.episodes
    policies = chosen_policies(args.policies, POLICIES)
    results = both_engines(n, policies, initial_states, pybullet_episodes,
                           partial(our_episodes, args.learner))
    print(f"reacher (ReacherBulletEnv-v0 / ours), {n} episodes per policy per engine, {STEPS} "
          f"steps each. Episode i starts from PyBullet's reset `env.seed(i); env.reset()`, ours "
          f"from the same target and hinge angles, under the same actions. Mean ± SE over "
          f"episodes of each quantity's episode total. Agree: |Δ| <= 2 combined SE.")
    print()
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_agreement_table(results, policies, QUANTITIES)
