"""Loads PyBullet's env classes under gym 0.26 without running `pybullet_envs/__init__.py`.

That `__init__` registers the envs through `registry.env_specs`, which gym 0.26 no longer has
(its registry is a plain dict), so importing the package fails. The env classes themselves work:
a bare package object whose `__path__` is the installed directory lets their submodules import.
"""

import contextlib
import importlib
import importlib.util
import os
import sys
import types


def _bare_package(name):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(f"{name} is not installed (pip install -r requirements.txt)")
    package = types.ModuleType(name)
    package.__path__ = list(spec.submodule_search_locations)
    sys.modules[name] = package
    return package


def make(env_name):
    """A fresh env with the old gym API: seed(s), reset() -> obs, step(a) -> (obs, r, done, info)."""
    _bare_package("pybullet_envs")
    if env_name == "pendulum-swingup":
        module = importlib.import_module("pybullet_envs.gym_pendulum_envs")
        return module.InvertedPendulumSwingupBulletEnv()
    if env_name == "inverted-pendulum":
        module = importlib.import_module("pybullet_envs.gym_pendulum_envs")
        return module.InvertedPendulumBulletEnv()
    if env_name == "inverted-double-pendulum":
        module = importlib.import_module("pybullet_envs.gym_pendulum_envs")
        return module.InvertedDoublePendulumBulletEnv()
    if env_name == "reacher":
        module = importlib.import_module("pybullet_envs.gym_manipulator_envs")
        return module.ReacherBulletEnv()
    walkers = {
        "ant": "AntBulletEnv",
        "half-cheetah": "HalfCheetahBulletEnv",
        "hopper": "HopperBulletEnv",
        "walker2d": "Walker2DBulletEnv",
    }
    if env_name in walkers:
        module = importlib.import_module("pybullet_envs.gym_locomotion_envs")
        return getattr(module, walkers[env_name])()
    raise ValueError(f"unknown environment {env_name!r}")


@contextlib.contextmanager
def silenced_stdout():
    """Sends file descriptor 1 to /dev/null for the duration: PyBullet's C code prints
    `argv[0]=` there when it connects (at an env's first `reset()`), into our Markdown output."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def make_connected(env_name):
    """`make(env_name)`, connected to its physics server (one `reset()` done) without the
    connection's stdout chatter."""
    env = make(env_name)
    with silenced_stdout():
        env.reset()
    return env
