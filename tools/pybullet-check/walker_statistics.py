"""`check.py walker-statistics ENV`: episode statistics of a planar walker (half-cheetah, hopper,
walker2d) in both engines under open-loop policies, as `statistics` does for the Ant.

Episode i of a policy, in both engines: PyBullet's own reset, `env.seed(i); env.reset()` (each
joint U(-0.1, 0.1), the root at rest at its anchor); ours from the same joint angles through
`learner trajectory --env ENV --state q0,...`; the same action sequence; the episode ends where
the env ends it (Hopper and Walker2D at a fall; HalfCheetah never: its `_isDone` is false) or
after 1000 steps. Per episode: the return, the length, whether it ended early, and each reward
term summed (PyBullet's `env.rewards`, ours the trajectory's `terms`). Prints the same two
tables as `statistics`. `--solver-iterations K` runs both engines with K solver iterations per
physics substep, as `statistics` does for the Ant.
"""

from functools import partial

import numpy as np

import pybullet_shim
from ant_statistics import MAX_STEPS, PYBULLET_SOLVER_ITERATIONS, _episode_record, print_tables
from engine_pairs import both_engines, chosen_policies, trajectory

WALKERS = {"half-cheetah": 6, "hopper": 3, "walker2d": 6}
POLICIES = {
    "zero": "a = 0",
    "uniform-random": "a ~ U(-1, 1) per joint each step, numpy default_rng(episode)",
    "constant": "a = +0.5 on every joint",
}

_ENV = None


def actions(policy, episode, act_dim):
    if policy == "zero":
        a = np.zeros((MAX_STEPS, act_dim))
    elif policy == "uniform-random":
        a = np.random.default_rng(episode).uniform(-1.0, 1.0, size=(MAX_STEPS, act_dim))
    elif policy == "constant":
        a = np.full((MAX_STEPS, act_dim), 0.5)
    else:
        raise ValueError(policy)
    return a.astype(np.float32)


def _pybullet_env(env_name, solver_iterations=None):
    """This process's PyBullet walker; with `solver_iterations`, the count its next resets apply."""
    global _ENV
    if _ENV is None:
        _ENV = pybullet_shim.make_connected(env_name)
    _ENV.unwrapped.scene.cpp_world.numSolverIterations = (solver_iterations
                                                          or PYBULLET_SOLVER_ITERATIONS)
    return _ENV


def initial_states(env_name, episodes):
    env = _pybullet_env(env_name)
    states = []
    for i in range(episodes):
        env.seed(i)
        env.reset()
        states.append([float(j.current_position()[0]) for j in env.robot.ordered_joints])
    return states


def pybullet_episodes(env_name, policy, episodes, solver_iterations=None):
    env = _pybullet_env(env_name, solver_iterations)
    out = []
    for i in episodes:
        env.seed(i)
        env.reset()
        rewards, terms, done = [], [], False
        for a in actions(policy, i, WALKERS[env_name]):
            _, r, done, _ = env.step(a)
            rewards.append(float(r))
            terms.append(list(env.rewards))
            if done:
                break
        out.append((i, _episode_record(rewards, terms, done)))
    return out


def our_episodes(learner, env_name, policy, episodes, states, solver_iterations=None):
    extra = [] if solver_iterations is None else ["--solver-iterations", str(solver_iterations)]
    out = []
    for i in episodes:
        state = ",".join(repr(float(np.float32(q))) for q in states[i])
        steps = trajectory(learner, env_name, state, actions(policy, i, WALKERS[env_name]), extra)
        out.append((i, _episode_record([s["reward"] for s in steps],
                                       [s["terms"] for s in steps], steps[-1]["terminated"])))
    return out


def statistics(args):
    env_name, n, iterations = args.env, args.episodes, args.solver_iterations
    if env_name not in WALKERS:
        raise SystemExit(f"unknown walker {env_name!r}: expected one of {sorted(WALKERS)}")
    policies = chosen_policies(args.policies, POLICIES)
    if iterations is not None and iterations < 1:
        raise SystemExit(f"--solver-iterations must be at least 1, got {iterations}")
    results = both_engines(
        n, policies, partial(initial_states, env_name),
        partial(pybullet_episodes, env_name, solver_iterations=iterations),
        partial(our_episodes, args.learner, env_name, solver_iterations=iterations))
    solver = (f"{iterations} in both engines" if iterations
              else f"{PYBULLET_SOLVER_ITERATIONS} in both engines (the env's own)")
    print(f"{env_name}, {n} episodes per policy per engine, at most {MAX_STEPS} steps. Episode i "
          f"starts from PyBullet's reset `env.seed(i); env.reset()`, ours from the same joint "
          f"angles, under the same actions. Mean ± SE over episodes of each quantity summed over "
          f"an episode; \"fell\": the fraction that ended early. Agree: |Δ| <= 2 combined SE. Solver "
          f"iterations per physics substep: {solver}.")
    print()
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_tables(results, policies)
