"""`check.py transfer RUN_DIR...`: a trained policy of ours evaluated in PyBullet and in our env.

PyBullet side: the numpy policy (policy_np.py), episode i from `env.seed(seed + i); env.reset()`,
at most 1000 steps (the registered time limit), summing rewards until done. Our side:
`learner eval RUN_DIR --episodes N --seed seed`, its per-episode lines parsed.

Verification of the numpy forward (`--verify`, on by default): episode 1 of `learner eval` is
replayed in our env with the numpy policy closing the loop. Our envs are deterministic and
`learner trajectory` reruns an episode from a forced state, so the replay re-runs the trajectory
with one more action each time (the initial state rebuilt by our_rng.py as eval draws it) and
feeds the last observation to the numpy policy. Its return must equal eval's episode 1.

`--paired`: our side runs from PyBullet's own start states instead of eval's (closed loop through
`learner trajectory --actions -`, the numpy policy reading each of our observations), so the
episodes pair one to one: for a task whose return depends on where an episode starts (Reacher's
target), the two engines' medians over different starts differ by more than the engines do.
"""

import json
import math
import os
import re
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import our_rng
import sb3_transfer
import pybullet_shim
from policy_np import Policy

MAX_STEPS = 1000
# The registered time limits where not 1000 steps.
EPISODE_STEPS = {"reacher": 150}
# PyBullet's "solved" thresholds (the `reward_threshold` of the registered envs).
SOLVED = {"pendulum-swingup": 800.0, "inverted-pendulum": 950.0, "inverted-double-pendulum": 9100.0,
          "reacher": 18.0, "ant": 2500.0, "hopper": 2500.0, "walker2d": 2500.0,
          "half-cheetah": 3000.0}
EPISODE_LINE = re.compile(r"^episode\s+(\d+): return\s+(-?[\d.]+(?:e[+-]?\d+)?|-?inf|NaN)\s+"
                          r"length\s+(\d+)")


def pybullet_returns(run_dir, episodes, seed, starts=None):
    """[(return, length)] of the deterministic policy in PyBullet; each episode's start state
    (as `learner trajectory --state` takes it) appended to `starts` if given."""
    policy = Policy(run_dir)
    env = pybullet_shim.make_connected(policy.env)
    out = []
    for i in range(episodes):
        env.seed(seed + i)
        obs = env.reset()
        if starts is not None:
            starts.append(sb3_transfer.start_state(policy.env, env))
        total, length = 0.0, 0
        for _ in range(EPISODE_STEPS.get(policy.env, MAX_STEPS)):
            obs, r, done, _ = env.step(policy.action(obs))
            total += float(r)
            length += 1
            if done:
                break
        out.append((total, length))
    env.close()
    return out


def pybullet_returns_and_starts(run_dir, episodes, seed):
    starts = []
    return pybullet_returns(run_dir, episodes, seed, starts), starts


def paired_returns(learner, run_dir, starts):
    """[(return, length)] of the deterministic numpy policy in ours from each start state."""
    policy = Policy(run_dir)
    env = sb3_transfer.make_our_env_class(policy.env, learner)()
    out = []
    try:
        for start in starts:
            obs, _ = env.reset(options={"state": start})
            total, length = 0.0, 0
            while True:
                obs, r, terminated, truncated, _ = env.step(policy.action(obs))
                total += r
                length += 1
                if terminated or truncated:
                    break
            out.append((total, length))
    finally:
        env.close()
    return out


def our_returns(learner, run_dir, episodes, seed):
    """[(return, length)] from `learner eval`, and its header line."""
    text = subprocess.run(
        [learner, "eval", run_dir, "--episodes", str(episodes), "--seed", str(seed)],
        check=True, capture_output=True, text=True,
    ).stdout
    out = []
    for line in text.splitlines():
        m = EPISODE_LINE.match(line.strip())
        if m:
            out.append((float(m.group(2)), int(m.group(3))))
    if len(out) != episodes:
        raise RuntimeError(f"learner eval {run_dir}: parsed {len(out)} of {episodes} episodes:\n"
                           + text)
    return out, text.splitlines()[0]


def _trajectory(learner, env, state, actions, path):
    with open(path, "w") as f:
        for a in actions:
            f.write(",".join(repr(float(v)) for v in a) + "\n")
    out = subprocess.run(
        [learner, "trajectory", "--env", env, "--state", ",".join(map(repr, state)),
         "--actions", path],
        check=True, capture_output=True, text=True,
    ).stdout
    return out.splitlines()


def replay_episode(learner, run_dir, seed, index=0, act=None):
    """Episode index + 1 of `learner eval --seed seed`, rerun in our env with the numpy policy
    (or `act(policy, obs)`).

    Returns (return, length, max |f32 - f64| of the net's output over the episode)."""
    policy = Policy(run_dir)
    act = act or (lambda p, o: p.action(o))
    state = our_rng.eval_initial_states(policy.env, seed, index + 1)[index]
    actions = []
    fd, path = tempfile.mkstemp(suffix=".txt")
    os.close(fd)
    try:
        lines = _trajectory(learner, policy.env, state, actions, path)
        obs = json.loads(lines[-1])["obs"]
        worst = 0.0
        while True:
            x = policy.normalized(obs)
            worst = max(worst, float(np.max(np.abs(policy.net(x) - policy.net_float64(x)))))
            actions.append(act(policy, obs))
            lines = _trajectory(learner, policy.env, state, actions, path)
            last = json.loads(lines[-1])
            obs = last["obs"]
            if last["terminated"] or last["truncated"] or len(actions) >= 100 * MAX_STEPS:
                break
        # Summed as eval sums: f64 of each f32 reward, in order.
        total = sum(float(json.loads(l)["reward"]) for l in lines[1:])
        return total, len(lines) - 1, worst
    finally:
        os.unlink(path)


def act_float64(policy, obs):
    """The action from the float64 net, rounded to f32: differs from `Policy.action` by
    rounding only."""
    x = policy.normalized(obs)
    return np.clip(policy.net_float64(x), -1.0, 1.0).astype(np.float32)


def summary(rows, threshold, episode_steps):
    r = np.array([x for x, _ in rows])
    lengths = np.array([n for _, n in rows])
    return {
        "mean": r.mean(), "std": r.std(), "median": float(np.median(r)), "min": r.min(),
        "below": float(np.mean(r < threshold)),
        "length": lengths.mean(), "fell": float(np.mean(lengths < episode_steps)),
    }


def _fmt(s):
    return (f"{s['mean']:.1f} ± {s['std']:.1f} | {s['median']:.1f} | {s['min']:.1f} | "
            f"{s['below']:.2f} | {s['length']:.1f} ({s['fell']:.2f})")


def transfer(args):
    runs = [os.path.abspath(r) for r in args.run_dirs]
    policies = {r: Policy(r) for r in runs}
    with ProcessPoolExecutor(max_workers=2) as pool:
        if args.paired:
            started = {r: pool.submit(pybullet_returns_and_starts, r, args.episodes, args.seed)
                       for r in runs}
            theirs, ours = {}, {}
            for r in runs:
                theirs[r], starts = started[r].result()
                ours[r] = pool.submit(paired_returns, args.learner, r, starts)
        else:
            theirs = {r: pool.submit(pybullet_returns, r, args.episodes, args.seed) for r in runs}
            ours = {r: pool.submit(our_returns, args.learner, r, args.episodes, args.seed)
                    for r in runs}
        replays = {r: (pool.submit(replay_episode, args.learner, r, args.seed),
                       pool.submit(replay_episode, args.learner, r, args.seed, 0, act_float64))
                   for r in runs} if args.verify and not args.paired else {}
        if args.paired:
            results = {r: (theirs[r], (ours[r].result(), None)) for r in runs}
        else:
            results = {r: (theirs[r].result(), ours[r].result()) for r in runs}
        replays = {r: (a.result(), b.result()) for r, (a, b) in replays.items()}

    print(f"Deterministic policy (the Gaussian mean, clipped to [-1, 1]), {args.episodes} episodes "
          f"per engine; PyBullet episode i from env.seed({args.seed} + i), ours "
          + (f"from the same start state (paired)" if args.paired
             else f"`learner eval --seed {args.seed}`")
          + f". Columns per engine: mean ± std (population) of the return, "
          f"median, min, fraction of episodes below PyBullet's solved threshold (the "
          f"registered env's: swing-up 800, double pendulum 9100, Ant 2500, ...), mean length (in brackets the fraction of episodes that ended early: "
          f"the Ant fell).")
    print()
    print("| run | env | seed | steps | PyBullet: mean ± std | median | min | below solved "
          "| length (ended early) | ours: mean ± std | median | min | below solved "
          "| length (ended early) | median PyB/ours |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        p = policies[r]
        steps = EPISODE_STEPS.get(p.env, MAX_STEPS)
        a = summary(results[r][0], SOLVED[p.env], steps)
        b = summary(results[r][1][0], SOLVED[p.env], steps)
        ratio = 100.0 * a["median"] / b["median"] if b["median"] else math.nan
        print(f"| {os.path.basename(r)} | {p.env} | {p.seed} | {p.global_step} | {_fmt(a)} | "
              f"{_fmt(b)} | {ratio:.1f}% |")
    if args.paired:
        print()
        for r in runs:
            deltas = [abs(x - y) for (x, _), (y, _) in zip(results[r][0], results[r][1][0])]
            print(f"- {os.path.basename(r)}: paired episodes' max |Δ return| {max(deltas):.3g}, "
                  f"median {float(np.median(deltas)):.3g}")
    if replays:
        print()
        print("Numpy forward check: eval's episode 1 replayed in our env with the numpy policy "
              "closing the loop (initial state rebuilt from our Rng, one `learner trajectory` "
              "per step); \"f64\" replays with the same net computed in float64 and rounded to "
              "f32, a perturbation of the actions by rounding only (~1e-7), to show how much "
              "the episode amplifies it.")
        print()
        print("| run | learner eval episode 1 | numpy f32 replay | Δ | f64 replay | Δ "
              "| lengths eval / f32 / f64 | max \\|net f32 − f64\\| |")
        print("|---|---|---|---|---|---|---|---|")
        for r in runs:
            eval_return, eval_length = results[r][1][0][0]
            (r32, n32, worst), (r64, n64, _) = replays[r]
            print(f"| {os.path.basename(r)} | {eval_return:.2f} | {r32:.2f} | "
                  f"{r32 - eval_return:+.2f} | {r64:.2f} | {r64 - eval_return:+.2f} | "
                  f"{eval_length} / {n32} / {n64} | {worst:.1e} |")
    print()
    print("PyBullet per-episode returns:")
    for r in runs:
        print(f"- {os.path.basename(r)}: " + " ".join(f"{x:.1f}" for x, _ in results[r][0]))
    print("Ours per-episode returns:")
    for r in runs:
        print(f"- {os.path.basename(r)}: " + " ".join(f"{x:.1f}" for x, _ in results[r][1][0]))
