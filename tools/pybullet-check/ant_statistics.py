"""`check.py statistics`: episode statistics of the Ant in both engines under open-loop policies.

(Not named `statistics.py`: that would shadow the standard library's module for everything
imported from this directory.)

Episode i of a policy, in both engines:
- the initial joint angles are PyBullet's own reset draws, `env.seed(i); env.reset()` (each
  joint U(-0.1, 0.1), absolute, torso at rest at z 0.75); ours starts from the same angles
  through `learner trajectory --env ant --state q0,...,q7`, so both engines draw from the same
  distribution and the pairs share their start;
- the same action sequence of 1000 steps (f32 values); the episode ends at termination (a fall:
  torso z <= 0.26) or after 1000 steps. `learner trajectory` stops by itself at termination
  (or truncation); PyBullet's env has no time limit of its own here, so the loop stops at 1000.
Per episode: the return, the length, and each reward term summed over the episode (PyBullet:
`env.rewards` after each step, WalkerBaseBulletEnv's [alive, progress, electricity,
joints_at_limit, feet_collision]; ours: the trajectory's `terms`, in the same order).

`--solver-iterations K` runs both engines with K solver iterations per physics substep instead of
the env's 5 (PyBullet: the scene's `numSolverIterations`, which every reset applies; ours:
`learner trajectory --solver-iterations K`): whatever differs at 5 and agrees once both solvers
converge is the solvers' unconverged residue, not the model. `--policies` picks a subset.
"""

import math
from functools import partial

import numpy as np

import pybullet_shim
from engine_pairs import both_engines, chosen_policies, trajectory

MAX_STEPS = 1000
TERMS = ["alive", "progress", "electricity", "joints_at_limit", "feet_collision"]
QUANTITIES = ["return", "length", "fell"] + TERMS

# Joint order of the action: [hip_1, ankle_1, ..., hip_4, ankle_4] for the legs front_left
# d = (+1, +1), front_right (-1, +1), left_back (-1, -1), right_back (+1, -1) (docs: ENVS.md).
# A positive ankle rotation about the (unnormalised) axes turns the foot down for legs 1 and 4
# and up for legs 2 and 3 (their ranges, +30..+100 deg and -100..-30 deg, are the stance side).
ANKLE_DOWN = np.array([1.0, -1.0, -1.0, 1.0])
# A positive hip rotation (about +z) swings the foot of legs 1 and 2 towards -x (backwards,
# the target being at +x) and of legs 3 and 4 towards +x.
HIP_BACK = np.array([1.0, 1.0, -1.0, -1.0])
# Trot: the diagonal pairs (legs 1 and 3, legs 2 and 4) in antiphase.
TROT_PHASE = np.array([0.0, math.pi, 0.0, math.pi])
TROT_PERIOD = 40        # steps (0.66 s)
TROT_HIP = 0.6          # hip torque amplitude (of 250 N m)
TROT_ANKLE_BIAS = 0.3   # constant push of every foot down, to carry the body
TROT_ANKLE = 0.5        # ankle torque amplitude


def trot(steps):
    """Open-loop trot: each hip sweeps its foot back and forth sinusoidally; the ankle presses
    the foot down a quarter period ahead of the backward sweep (tried in PyBullet: the torque
    lags make this phase the one that walks forward; in phase or behind, the ant drifts back)."""
    t = np.arange(steps)[:, None]
    w = 2 * math.pi * t / TROT_PERIOD + TROT_PHASE[None, :]
    a = np.zeros((steps, 8))
    a[:, 0::2] = TROT_HIP * HIP_BACK * np.sin(w)
    a[:, 1::2] = ANKLE_DOWN * (TROT_ANKLE_BIAS + TROT_ANKLE * np.cos(w))
    return np.clip(a, -1.0, 1.0)


POLICIES = {
    "zero": "a = 0",
    "uniform-random": "a ~ U(-1, 1)^8 each step, numpy default_rng(episode)",
    "constant": "a = +0.5 on every joint",
    "trot": (f"diagonal pairs (legs 1+3, 2+4) in antiphase, period {TROT_PERIOD} steps: "
             f"hip {TROT_HIP}·sin, ankle {TROT_ANKLE_BIAS} + {TROT_ANKLE}·cos towards the floor"),
}


def actions(policy, episode):
    """The (1000, 8) float32 action sequence of `policy` in episode `episode`."""
    if policy == "zero":
        a = np.zeros((MAX_STEPS, 8))
    elif policy == "uniform-random":
        a = np.random.default_rng(episode).uniform(-1.0, 1.0, size=(MAX_STEPS, 8))
    elif policy == "constant":
        a = np.full((MAX_STEPS, 8), 0.5)
    elif policy == "trot":
        a = trot(MAX_STEPS)
    else:
        raise ValueError(policy)
    return a.astype(np.float32)


def _episode_record(rewards, terms, terminated):
    terms = np.asarray(terms, dtype=np.float64).reshape(-1, len(TERMS))
    rec = {"return": float(np.sum(rewards)), "length": len(rewards),
           "fell": float(bool(terminated))}
    rec.update({k: float(v) for k, v in zip(TERMS, terms.sum(axis=0))})
    return rec


_ENV = None
# What pybullet_envs' World sets (scene_abstract.py) and ours uses.
PYBULLET_SOLVER_ITERATIONS = 5


def _pybullet_env(solver_iterations=None):
    """This process's PyBullet Ant; with `solver_iterations`, the count its next resets apply."""
    global _ENV
    if _ENV is None:
        _ENV = pybullet_shim.make_connected("ant")
    world = _ENV.unwrapped.scene.cpp_world
    world.numSolverIterations = solver_iterations or PYBULLET_SOLVER_ITERATIONS
    return _ENV


def initial_states(episodes):
    """PyBullet's reset joint angles of episodes 0..episodes-1 (action order)."""
    env = _pybullet_env()
    states = []
    for i in range(episodes):
        env.seed(i)
        env.reset()
        states.append([float(j.current_position()[0]) for j in env.robot.ordered_joints])
    return states


def pybullet_episodes(policy, episodes, solver_iterations=None):
    env = _pybullet_env(solver_iterations)
    out = []
    for i in episodes:
        env.seed(i)
        env.reset()
        rewards, terms, done = [], [], False
        for a in actions(policy, i):
            _, r, done, _ = env.step(a)
            rewards.append(float(r))
            terms.append(list(env.rewards))
            if done:
                break
        out.append((i, _episode_record(rewards, terms, done)))
    return out


def our_episodes(learner, policy, episodes, states, solver_iterations=None):
    extra = [] if solver_iterations is None else ["--solver-iterations", str(solver_iterations)]
    out = []
    for i in episodes:
        state = ",".join(repr(float(np.float32(q))) for q in states[i])
        steps = trajectory(learner, "ant", state, actions(policy, i), extra)
        out.append((i, _episode_record([s["reward"] for s in steps],
                                       [s["terms"] for s in steps], steps[-1]["terminated"])))
    return out


def _mean_se(values):
    v = np.asarray(values, dtype=np.float64)
    se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else math.nan
    return v.mean(), se


def _num(x):
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    if a >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2e}"


def _agree(ma, sa, mb, sb):
    """(verdict, |Δ| in combined SEs)."""
    se = math.hypot(sa, sb)
    d = abs(ma - mb)
    if se == 0:
        # No spread in either engine (e.g. every episode 1000 steps long): equal or not. Ours
        # sums f32 terms (-0.4 is -0.40000001 in f32), so equal means to f32 rounding.
        if d <= 1e-6 * max(1.0, abs(ma)):
            return "yes (equal)", 0.0
        return "**NO** (no spread)", math.inf
    z = d / se
    return ("yes" if z <= 2 else "**NO**"), z


def print_agreement_table(results, policies, quantities):
    """Per policy and quantity the engines' mean ± SE and whether they agree within 2 combined
    SE, as a Markdown table. `results[(engine, policy)]` is a list of episode records (dicts
    holding every one of `quantities`)."""
    print("| policy | quantity | PyBullet | ours | Δ (ours − PyB) | agree (2 SE) | z |")
    print("|---|---|---|---|---|---|---|")
    for policy in policies:
        a, b = results[("PyBullet", policy)], results[("ours", policy)]
        for q in quantities:
            ma, sa = _mean_se([r[q] for r in a])
            mb, sb = _mean_se([r[q] for r in b])
            verdict, z = _agree(ma, sa, mb, sb)
            print(f"| {policy} | {q} | {_num(ma)} ± {_num(sa)} | {_num(mb)} ± {_num(sb)} | "
                  f"{_num(mb - ma)} | {verdict} | {z:.1f} |")


def print_tables(results, policies):
    """The two Markdown tables of both statistics checks: the agreement table over `QUANTITIES`,
    then each term's per-step mean. `results[(engine, policy)]` is the list of episode records
    of `_episode_record`."""
    print_agreement_table(results, policies, QUANTITIES)
    print()
    print("Per-step means (each term's total over all episodes / total steps):")
    print()
    print("| policy | engine | steps | " + " | ".join(TERMS) + " |")
    print("|---|---|---|" + "---|" * len(TERMS))
    for policy in policies:
        for engine in ("PyBullet", "ours"):
            recs = results[(engine, policy)]
            steps = sum(r["length"] for r in recs)
            cells = " | ".join(_num(sum(r[t] for r in recs) / steps) for t in TERMS)
            print(f"| {policy} | {engine} | {steps} | {cells} |")


def statistics(args):
    n = args.episodes
    iterations = args.solver_iterations
    policies = chosen_policies(args.policies, POLICIES)
    if iterations is not None and iterations < 1:
        raise SystemExit(f"--solver-iterations must be at least 1, got {iterations}")
    results = both_engines(n, policies, initial_states,
                           partial(pybullet_episodes, solver_iterations=iterations),
                           partial(our_episodes, args.learner, solver_iterations=iterations))

    solver = (f"{iterations} in both engines" if iterations
              else f"{PYBULLET_SOLVER_ITERATIONS} in both engines (the env's own)")
    print(f"Ant (AntBulletEnv-v0 / ours), {n} episodes per policy per engine, at most "
          f"{MAX_STEPS} steps, ending at termination (torso z <= 0.26). Episode i starts from "
          f"PyBullet's reset `env.seed(i); env.reset()`, ours from the same joint angles "
          f"(`learner trajectory --state`), under the same action sequence. Each quantity is "
          f"summed over an episode; mean ± SE (SE = sample std / sqrt(n)) over episodes; "
          f"\"fell\": fraction of episodes that terminated. Agree: |Δ| <= 2 combined SE "
          f"(sqrt(SE_PyB² + SE_ours²)); z = |Δ| / combined SE. Solver iterations per "
          f"physics substep: {solver}.")
    print()
    print("Policies:")
    for policy in policies:
        print(f"- {policy}: {POLICIES[policy]}")
    print()
    print_tables(results, policies)
