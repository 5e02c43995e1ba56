"""Reads the planar walkers' model numbers out of PyBullet 3.2.7: what `envs/src/walker/robots.rs`
is built from.

    walker_model.py [--robot hopper|walker2d|half-cheetah]

For each robot, with every joint at 0 (the model's zero pose) and gravity off: per link that
carries mass, its mass, principal inertia (the inertial frame is the link frame, unrotated, in all
three) and its COM in world coordinates; per actuated hinge its world position and axis, its
limits and `power · power_coef`; per link the contact threshold, i.e. the largest gap to the floor
at which Bullet already has a contact point (bisection on the root height; Bullet derives it from
each shape's bounding sphere, so it differs per link); the torso COM height at reset
(`initial_z`); and the friction and restitution of the links and of the floor. The geoms are not
read back (PyBullet's `getCollisionShapeData` crashes on these multibodies): they are the MJCF's
capsules, which `robots.rs` transcribes and whose masses (density 1000) the masses here confirm.
"""

import argparse
import importlib
import sys

import numpy as np

import pybullet_shim as shim

ROBOTS = {
    "hopper": "HopperBulletEnv",
    "walker2d": "Walker2DBulletEnv",
    "half-cheetah": "HalfCheetahBulletEnv",
}


def _env(name):
    shim._bare_package("pybullet_envs")
    module = importlib.import_module("pybullet_envs.gym_locomotion_envs")
    env = getattr(module, ROBOTS[name])()
    with shim.silenced_stdout():
        env.seed(0)
        env.reset()
    return env


def _contact_threshold(p, body, floor, link):
    """The gap below which `link` has a contact point with the floor (root z joint moved)."""

    def probe(root_z):
        p.resetJointState(body, 1, root_z, 0)
        p.performCollisionDetection()
        contact = any(c[3] == link for c in p.getContactPoints(body, floor))
        gap = min(c[8] for c in p.getClosestPoints(body, floor, 5.0, linkIndexA=link))
        return gap, contact

    gap0, _ = probe(0.0)
    lo, hi = 0.0, 0.05
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        _, contact = probe(-gap0 + mid)
        lo, hi = (mid, hi) if contact else (lo, mid)
    p.resetJointState(body, 1, 0.0, 0)
    return lo


def describe(name):
    env = _env(name)
    p = env._p
    body = env.robot.objects[0]
    floor = env.stadium_scene.ground_plane_mjcf[0]
    print(f"## {name} ({ROBOTS[name]}-v0)\n")
    print(f"initial_z {env.robot.initial_z!r}; power {env.robot.power}")
    floor_info = p.getDynamicsInfo(floor, -1)
    print(f"floor: lateral friction {floor_info[1]}, restitution {floor_info[5]}")
    p.setGravity(0, 0, 0)
    for j in range(p.getNumJoints(body)):
        p.resetJointState(body, j, 0.0, 0.0)
    coefs = {j.joint_name: j.power_coef for j in env.robot.ordered_joints}
    print("\n| link | mass | inertia (x, y, z) | COM (world, zero pose) | friction | restitution | contact threshold |")
    print("|---|---|---|---|---|---|---|")
    for j in range(p.getNumJoints(body)):
        info = p.getDynamicsInfo(body, j)
        if info[0] <= 0:
            continue
        link = p.getJointInfo(body, j)[12].decode()
        com = p.getLinkState(body, j)[0]
        threshold = _contact_threshold(p, body, floor, j)
        print(f"| {link} | {info[0]:.6f} | {np.array2string(np.array(info[2]), precision=6)} "
              f"| {np.array2string(np.array(com), precision=6)} | {info[1]:.3f} | {info[5]} | {threshold:.6f} |")
    print("\n| hinge | world position (zero pose) | axis | range | torque gain |")
    print("|---|---|---|---|---|")
    for j in range(p.getNumJoints(body)):
        info = p.getJointInfo(body, j)
        joint = info[1].decode()
        if joint not in coefs:
            continue
        frame = p.getLinkState(body, j)[4]
        print(f"| {joint} | {np.array2string(np.array(frame), precision=6)} | {info[13]} "
              f"| [{info[8]!r}, {info[9]!r}] | {env.robot.power * coefs[joint]:g} |")
    print()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", choices=sorted(ROBOTS), action="append")
    args = parser.parse_args()
    for name in args.robot or list(ROBOTS):
        describe(name)


if __name__ == "__main__":
    sys.exit(main())
