"""Cross-engine check: our rapier environments against PyBullet 3.2.7 (see README.md).

    python check.py trajectories [--learner PATH] [--steps N]
    python check.py statistics [--learner PATH] [--episodes N]
    python check.py walker-statistics ENV [--learner PATH] [--episodes N] [--solver-iterations K]
    python check.py pendulum-statistics [ENV] [--learner PATH] [--episodes N]
    python check.py reacher-statistics [--learner PATH] [--episodes N]
    python check.py transfer RUN_DIR... [--learner PATH] [--episodes N] [--seed S] [--no-verify] [--paired]

trajectories: both engines open-loop from the same forced states under the same action
sequences; prints, per case, each state variable's max |Δ| and the first steps where |Δθ| > 0.01
and > 0.1 (for the Ant, θ is the largest joint-angle difference). Our side runs through
`learner trajectory`.

statistics: the Ant's episode statistics (return, length, falls, each reward term summed over
the episode) under fixed open-loop policies in both engines, mean ± SE, and whether the means
agree within 2 combined SE (ant_statistics.py).

walker-statistics: the same for a planar walker, half-cheetah, hopper or walker2d
(walker_statistics.py).

pendulum-statistics: the same for a balance pendulum, inverted-pendulum (the default) or
inverted-double-pendulum (pendulum_statistics.py).

reacher-statistics: the same for Reacher, its three reward terms summed and the final distance
to the target (reacher_statistics.py).

transfer: trained runs' deterministic policies in PyBullet (numpy forward, policy_np.py) and in
ours (`learner eval`), side by side, with a check of the numpy forward against ours
(transfer.py).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

import pybullet_shim

PENDULUM_VARS = ["x", "xdot", "theta", "thetadot"]
DOUBLE_PENDULUM_VARS = PENDULUM_VARS + ["gamma", "gammadot"]
DOUBLE = "inverted-double-pendulum"
REACHER = "reacher"
REACHER_VARS = ["theta", "thetadot", "gamma", "gammadot"]
ANT_VARS = ["torso_x", "torso_y", "torso_z", "roll", "pitch", "yaw"] + [
    f"q{j}" for j in range(8)
]


def action_sequences(dim, steps, seed):
    """The open-loop sequences, each a (steps, dim) array."""
    t = np.arange(steps)[:, None]
    phase = np.arange(dim)[None, :] * (math.pi / 4)
    rng = np.random.default_rng(seed)
    return {
        "sine": 0.8 * np.sin(2 * math.pi * t / 60 + phase),
        "bang-bang": np.where((t // 25 + np.arange(dim)[None, :]) % 2 == 0, 1.0, -1.0),
        "uniform-random": rng.uniform(-1.0, 1.0, size=(steps, dim)),
        "into-limit": np.ones((steps, dim)),
    }


def ours(learner, env, state, actions, through_ends=False):
    """Our trajectory: a list of per-step state vectors, step 0 the forced state."""
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        for a in actions:
            f.write(",".join(repr(float(np.float32(v))) for v in a) + "\n")
        path = f.name
    try:
        out = subprocess.run(
            [learner, "trajectory", "--env", env, "--state", ",".join(map(repr, state)),
             "--actions", path] + (["--through-ends"] if through_ends else []),
            check=True, capture_output=True, text=True,
        ).stdout
    finally:
        os.unlink(path)
    rows = []
    for line in out.splitlines():
        s = json.loads(line)["state"]
        if env == "pendulum-swingup":
            rows.append([s[k] for k in PENDULUM_VARS])
        elif env == DOUBLE:
            rows.append([s[k] for k in DOUBLE_PENDULUM_VARS])
        elif env == REACHER:
            rows.append([s[k] for k in REACHER_VARS])
        else:
            rows.append(list(s["torso_pos"]) + list(s["torso_rpy"]) + list(s["q"]))
    return np.array(rows)


def pybullet_state(env_name, env):
    import pybullet as p

    if env_name == "pendulum-swingup":
        x, xd = env.robot.slider.current_position()
        th, thd = env.robot.j1.current_position()
        return [x, xd, th, thd]
    if env_name == DOUBLE:
        x, xd = env.robot.slider.current_position()
        th, thd = env.robot.j1.current_position()
        ga, gad = env.robot.j2.current_position()
        return [x, xd, th, thd, ga, gad]
    if env_name == REACHER:
        th, thd = env.robot.central_joint.current_position()
        ga, gad = env.robot.elbow_joint.current_position()
        return [th, thd, ga, gad]
    pose = env.robot.robot_body.pose()
    rpy = p.getEulerFromQuaternion(pose.orientation())
    q = [j.current_position()[0] for j in env.robot.ordered_joints]
    return list(pose.xyz()) + list(rpy) + q


def theirs(env_name, state, actions, through_ends=False):
    env = pybullet_shim.make(env_name)
    env.seed(0)
    env.reset()
    if env_name == "pendulum-swingup":
        env.robot.slider.reset_current_position(state[0], state[1])
        env.robot.j1.reset_current_position(state[2], state[3])
    elif env_name == DOUBLE:
        env.robot.slider.reset_current_position(state[0], state[1])
        env.robot.j1.reset_current_position(state[2], state[3])
        env.robot.j2.reset_current_position(state[4], state[5])
    elif env_name == REACHER:
        env.robot.central_joint.reset_current_position(state[0], state[1])
        env.robot.elbow_joint.reset_current_position(state[2], state[3])
        env.robot.jdict["target_x"].reset_current_position(state[4], 0.0)
        env.robot.jdict["target_y"].reset_current_position(state[5], 0.0)
    else:
        for joint, q in zip(env.robot.ordered_joints, state):
            joint.reset_current_position(q, 0.0)
        # The potential of the forced pose, so the first step's progress is as ours.
        env.robot.calc_state()
        env.potential = env.robot.calc_potential()
    rows = [pybullet_state(env_name, env)]
    for a in actions:
        _, _, done, _ = env.step(np.asarray(a, dtype=np.float32))
        rows.append(pybullet_state(env_name, env))
        if done and not through_ends:
            break
    env.close()
    return np.array(rows)


def first_above(delta, limit):
    idx = np.nonzero(delta > limit)[0]
    return int(idx[0]) if idx.size else None


def cases(steps):
    pend = [
        ("hanging", [0.0, 0.0, 3.1415 + 0.05, 0.0]),
        ("swinging", [0.2, -0.5, 2.0, 1.5]),
    ]
    rng = np.random.default_rng(7)
    ant = [("reset-like", [float(v) for v in rng.uniform(-0.1, 0.1, 8)])]
    for name, state in pend:
        for seq, acts in action_sequences(1, steps, 1).items():
            yield "pendulum-swingup", f"{name}/{seq}", state, acts, False
    # The double pendulum's episodes end within ~50 steps of a fall; "hanging" runs the
    # physics through the ends (the task would end it at once) for the swing-up's 400 steps.
    double = [
        ("upright", [0.0, 0.0, 0.05, 0.0, -0.03, 0.0], False),
        ("swinging", [0.2, -0.5, 0.3, 1.0, -0.6, -1.5], False),
        ("hanging", [0.0, 0.0, 3.1415 + 0.05, 0.0, 0.02, 0.0], True),
    ]
    for name, state, through in double:
        for seq, acts in action_sequences(1, steps, 3).items():
            yield DOUBLE, f"{name}/{seq}", state, acts, through
    # Reacher's episodes are truncated after 150 steps: the arm is run through that end.
    reacher = [
        ("at-rest", [1.0, 0.0, -2.0, 0.0, 0.1, -0.15]),
        ("spinning", [-0.5, 5.0, 0.5, -8.0, -0.2, 0.2]),
    ]
    for name, state in reacher:
        for seq, acts in action_sequences(2, steps, 4).items():
            yield REACHER, f"{name}/{seq}", state, acts, True
    for name, state in ant:
        for seq, acts in action_sequences(8, steps, 2).items():
            yield "ant", f"{name}/{seq}", state, acts, False


def trajectories(args):
    print(f"| env | case | steps | first |Δθ|>0.01 | first |Δθ|>0.1 | max |Δ| per variable |")
    print("|---|---|---|---|---|---|")
    for env, name, state, acts, through in cases(args.steps):
        if args.env and env != args.env:
            continue
        a = ours(args.learner, env, state, acts, through)
        b = theirs(env, state, acts, through)
        n = min(len(a), len(b))
        d = np.abs(a[:n] - b[:n])
        if env == "pendulum-swingup":
            names, theta = PENDULUM_VARS, d[:, 2]
        elif env == DOUBLE:
            names, theta = DOUBLE_PENDULUM_VARS, np.maximum(d[:, 2], d[:, 4])
        elif env == REACHER:
            names, theta = REACHER_VARS, np.maximum(d[:, 0], d[:, 2])
        else:
            names, theta = ANT_VARS, d[:, 6:].max(axis=1)
        maxes = ", ".join(f"{k} {v:.3g}" for k, v in zip(names, d.max(axis=0)))
        ends = "" if len(a) == len(b) else f" (ours {len(a) - 1}, PyBullet {len(b) - 1})"
        print(f"| {env} | {name} | {n - 1}{ends} | {first_above(theta, 0.01)} | "
              f"{first_above(theta, 0.1)} | {maxes} |")
        sys.stdout.flush()


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def learner_flag(p):
        p.add_argument("--learner", default="target/release/learner",
                       help="the learner binary (default: %(default)s)")

    t = sub.add_parser("trajectories", help="both engines open-loop from forced states")
    learner_flag(t)
    t.add_argument("--steps", type=int, default=400)
    t.add_argument("--env", help="only this env's cases (pendulum-swingup, inverted-double-pendulum, reacher, ant)")
    s = sub.add_parser("statistics", help="Ant episode statistics under open-loop policies")
    learner_flag(s)
    s.add_argument("--episodes", type=int, default=100, help="per policy per engine")
    s.add_argument("--solver-iterations", type=int, metavar="K",
                   help="K solver iterations per physics substep in both engines (default: the env's 5)")
    s.add_argument("--policies", nargs="+", metavar="POLICY",
                   help="only these (zero, uniform-random, constant, trot; default: all)")
    w = sub.add_parser("walker-statistics", help="a planar walker's episode statistics under open-loop policies")
    learner_flag(w)
    w.add_argument("env", choices=["half-cheetah", "hopper", "walker2d"])
    w.add_argument("--episodes", type=int, default=100, help="per policy per engine")
    w.add_argument("--solver-iterations", type=int, metavar="K",
                   help="K solver iterations per physics substep in both engines (default: the env's 5)")
    w.add_argument("--policies", nargs="+", metavar="POLICY",
                   help="only these (zero, uniform-random, constant; default: all)")
    q = sub.add_parser("pendulum-statistics",
                       help="a balance pendulum's episode statistics under open-loop policies")
    learner_flag(q)
    q.add_argument("env", nargs="?", default="inverted-pendulum",
                   choices=["inverted-pendulum", "inverted-double-pendulum"])
    q.add_argument("--episodes", type=int, default=100, help="per policy per engine")
    q.add_argument("--policies", nargs="+", metavar="POLICY",
                   help="only these (zero, uniform-random, constant; default: all)")
    e = sub.add_parser("reacher-statistics", help="Reacher's episode statistics under open-loop policies")
    learner_flag(e)
    e.add_argument("--episodes", type=int, default=100, help="per policy per engine")
    e.add_argument("--policies", nargs="+", metavar="POLICY",
                   help="only these (zero, uniform-random, constant; default: all)")
    r = sub.add_parser("transfer", help="trained policies evaluated in PyBullet and in ours")
    learner_flag(r)
    r.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                   help="run directories with config.toml and checkpoint.safetensors")
    r.add_argument("--episodes", type=int, default=50, help="per run per engine")
    r.add_argument("--seed", type=int, default=0,
                   help="PyBullet episode i: env.seed(seed + i); ours: learner eval --seed")
    r.add_argument("--paired", action="store_true",
                   help="ours from PyBullet's own start states, closed loop, instead of learner eval's")
    r.add_argument("--no-verify", dest="verify", action="store_false",
                   help="skip the replay of eval's episode 1 with the numpy policy")
    o = sub.add_parser("onestep", help="ours stepped once from each state a policy visits in PyBullet")
    learner_flag(o)
    o.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    o.add_argument("--episodes", type=int, default=3, help="PyBullet episodes per run")
    o.add_argument("--steps", type=int, default=1000, help="at most, per episode")
    o.add_argument("--seed", type=int, default=0, help="PyBullet episode i: env.seed(seed + i)")
    o.add_argument("--worst", type=int, default=0, metavar="N",
                   help="also list the N states with the largest joint-speed error")
    args = parser.parse_args()
    if args.command == "trajectories":
        trajectories(args)
    elif args.command == "statistics":
        import ant_statistics

        ant_statistics.statistics(args)
    elif args.command == "walker-statistics":
        import walker_statistics

        walker_statistics.statistics(args)
    elif args.command == "pendulum-statistics":
        import pendulum_statistics

        pendulum_statistics.statistics(args)
    elif args.command == "reacher-statistics":
        import reacher_statistics

        reacher_statistics.statistics(args)
    elif args.command == "onestep":
        import onestep

        onestep.onestep(args)
    elif args.command == "transfer":
        import transfer

        transfer.transfer(args)


if __name__ == "__main__":
    main()
