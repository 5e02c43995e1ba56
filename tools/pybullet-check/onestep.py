"""`check.py onestep RUN_DIR...`: our engine stepped once from each state a trained policy visits
in PyBullet (the Ant and the planar walkers).

A long open-loop run of a walker parts within tens of steps whatever the engines do (contacts
make it chaotic), so it cannot say *where* the engines differ. Here the policy drives PyBullet
for a few episodes; every visited full state (the Ant: torso pose and velocity; a planar walker:
its root's x, z, pitch and their rates, the MJCF's `ignore*` joints; with
the joint angles and velocities) with the action taken is handed to `learner trajectory
--from-states`, which steps a fresh env of ours once from it. The difference to PyBullet's next
state is the engines' one-step error on the states that matter for that policy, per state
variable, and split by what the feet were doing.
"""

import json
import os
import subprocess
import tempfile

import numpy as np
import pybullet as p

import pybullet_shim
from policy_np import Policy

class AntLayout:
    """The Ant's state: torso pose (a quaternion: sign-matched before differencing) and velocity."""
    env = "ant"
    joints = 8
    VARS = (["x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz"]
            + [f"q{i}" for i in range(joints)] + [f"qd{i}" for i in range(joints)])
    linear, angular = slice(7, 10), slice(10, 13)
    joint_speeds = slice(13 + joints, None)

    @staticmethod
    def full_state(env):
        return ant_state(env)

    @staticmethod
    def flat(s):
        return (s["torso_pos"] + s["torso_quat_xyzw"] + s["torso_vel"] + s["torso_angvel"]
                + s["q"] + s["qd"])

    @staticmethod
    def matched(theirs, mine):
        return quat_sign(theirs, mine)


class WalkerLayout:
    """A planar walker's state: the root's [x, z, pitch] and rates, then the hinges."""

    def __init__(self, env_name, joints):
        self.env = env_name
        self.joints = joints
        self.VARS = (["x", "z", "pitch", "vx", "vz", "vpitch"]
                     + [f"q{i}" for i in range(joints)] + [f"qd{i}" for i in range(joints)])
        self.linear, self.angular = slice(3, 5), slice(5, 6)
        self.joint_speeds = slice(6 + joints, None)

    @staticmethod
    def full_state(env):
        return walker_state(env)

    @staticmethod
    def flat(s):
        return s["root"] + s["root_vel"] + s["q"] + s["qd"]

    @staticmethod
    def matched(theirs, mine):
        return mine


def layout_of(env_name, env):
    if env_name == "ant":
        return AntLayout()
    return WalkerLayout(env_name, len(env.robot.ordered_joints))


def walker_state(env):
    """A planar walker's full state in `learner trajectory --from-states` fields."""
    robot = env.robot
    body = robot.robot_body.bodies[robot.robot_body.bodyIndex]
    # The MJCF's root joints, slide x, slide z, hinge y in that order (the Hopper names them
    # ignore1..3, the others ignorex, ignorez, ignorey); PyBullet leaves them out of ordered_joints.
    root_joints = [j for j in range(p.getNumJoints(body))
                   if p.getJointInfo(body, j)[1].decode().startswith("ignore")]
    assert len(root_joints) == 3, f"expected 3 root joints, found {len(root_joints)}"
    root = [p.getJointState(body, j)[:2] for j in root_joints]
    q, qd = zip(*(j.current_position() for j in robot.ordered_joints))
    return {"root": [r[0] for r in root], "root_vel": [r[1] for r in root],
            "q": list(q), "qd": list(qd)}


def ant_state(env):
    """The Ant's full state in `learner trajectory --from-states` fields."""
    robot = env.robot
    body = robot.robot_body
    pos, quat = p.getBasePositionAndOrientation(body.bodies[body.bodyIndex])
    vel, angvel = p.getBaseVelocity(body.bodies[body.bodyIndex])
    q, qd = zip(*(j.current_position() for j in robot.ordered_joints))
    return {"torso_pos": list(pos), "torso_quat_xyzw": list(quat), "torso_vel": list(vel),
            "torso_angvel": list(angvel), "q": list(q), "qd": list(qd)}


def record(run_dir, episodes, seed, steps):
    """The state layout and [(state, action, next state, feet contacts before)] of the policy in
    PyBullet."""
    policy = Policy(run_dir)
    env = pybullet_shim.make_connected(policy.env)
    layout = layout_of(policy.env, env)
    rows = []
    for i in range(episodes):
        env.seed(seed + i)
        obs = env.reset()
        for _ in range(steps):
            s = layout.full_state(env)
            contacts = list(env.robot.feet_contact)
            a = np.clip(policy.action(obs), -1.0, 1.0)
            obs, _, done, _ = env.step(a)
            rows.append((s, [float(v) for v in a], layout.full_state(env), contacts))
            if done:
                break
    env.close()
    return layout, rows


def ours(learner, env_name, rows):
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        for s, a, _, _ in rows:
            f.write(json.dumps(dict(s, action=a)) + "\n")
        path = f.name
    try:
        out = subprocess.run([learner, "trajectory", "--env", env_name, "--from-states", path],
                             check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    return [json.loads(line)["state"] for line in out.splitlines()]


def quat_sign(a, b):
    """Flips b's quaternion (indices 3..7) onto a's hemisphere."""
    flip = np.sign((a[:, 3:7] * b[:, 3:7]).sum(axis=1, keepdims=True))
    b = b.copy()
    b[:, 3:7] *= np.where(flip == 0, 1, flip)
    return b


def onestep(args):
    for run_dir in args.run_dirs:
        layout, rows = record(run_dir, args.episodes, args.seed, args.steps)
        mine = ours(args.learner, layout.env, rows)
        start = np.array([layout.flat(r[0]) for r in rows])
        theirs = np.array([layout.flat(r[2]) for r in rows])
        got = layout.matched(theirs, np.array([layout.flat(s) for s in mine]))
        err = got - theirs
        motion = theirs - start
        contacts = np.array([sum(r[3]) for r in rows])
        name = os.path.basename(os.path.normpath(run_dir))
        print(f"\n{name} ({layout.env}): {len(rows)} states from {args.episodes} PyBullet episodes")
        print("| variable | mean |step motion| | RMS one-step error | error / motion | mean error (bias) |")
        print("|---|---|---|---|---|")
        for k, v in enumerate(layout.VARS):
            m = np.abs(motion[:, k]).mean()
            e = np.sqrt((err[:, k] ** 2).mean())
            print(f"| {v} | {m:.3g} | {e:.3g} | {e / max(m, 1e-12):.2f} | {err[:, k].mean():+.3g} |")
        def rms(sel, part):
            return np.sqrt((err[sel][:, part] ** 2).mean())

        everywhere = np.ones(len(rows), dtype=bool)
        print(f"overall: RMS error torso v {rms(everywhere, layout.linear):.4g} m/s, "
              f"torso w {rms(everywhere, layout.angular):.4g} rad/s, "
              f"qd {rms(everywhere, layout.joint_speeds):.4g} rad/s")
        for n in sorted(set(contacts)):
            sel = contacts == n
            print(f"feet in contact {n:g}: {sel.sum()} states, RMS qd error "
                  f"{rms(sel, layout.joint_speeds):.3g}, RMS torso v error {rms(sel, layout.linear):.3g}")
        if args.worst:
            worst = np.argsort(-np.abs(err[:, layout.joint_speeds]).max(axis=1))[:args.worst]
            print(f"the {args.worst} states with the largest joint-speed error (row, contacts, max |Δqd|):")
            for i in worst:
                print(f"  row {i}: feet {[float(c) for c in rows[i][3]]}, {np.abs(err[i, layout.joint_speeds]).max():.3g}")
