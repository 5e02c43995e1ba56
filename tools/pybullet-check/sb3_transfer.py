"""The other direction of `transfer`: Stable-Baselines3 PPO trained in PyBullet's swing-up with the
study's hyperparameters, its deterministic policy evaluated in PyBullet and in ours from the same
start states.

    VENV/bin/pip install torch stable-baselines3 gymnasium shimmy "setuptools<81"
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --steps 300000 --seed 1 --learner target/release/learner

SB3's settings: PPO, 2 environments (DummyVecEnv) of 1024 steps (N·T = 2048), minibatch 64, 10
epochs, lr 2e-4, γ 0.99, GAE λ 0.95, clip 0.2, no entropy bonus, value coefficient 0.5, max
grad norm 0.5, separate 64-64 Tanh networks, initial action variance 0.5 (log σ = log √0.5),
VecNormalize on observations and rewards (clip 10); one torch thread. SB3 has no Tanh on the
mean; the action is clipped to [−1, 1].

Evaluation: episode i starts from PyBullet's `env.seed(10000 + i); env.reset()`; ours from the
same (x, ẋ, θ, θ̇) through `learner trajectory --state`, closed loop: each step reruns the episode's
actions so far (our env is deterministic) and reads the last observation, so the SB3 policy
(its VecNormalize statistics frozen) sees our observations. Prints each episode's return in both
engines and a JSON summary line.
"""

import argparse
import json
import math
import os
import subprocess
import tempfile
import time

import numpy as np

import pybullet_shim

MAX_STEPS = 1000


def make_env_class():
    import gymnasium
    from gymnasium import spaces

    class Swingup(gymnasium.Env):
        """PyBullet's swing-up under gymnasium's API, truncated at 1000 steps."""

        def __init__(self):
            self.env = pybullet_shim.make_connected("pendulum-swingup")
            self.observation_space = spaces.Box(-np.inf, np.inf, (5,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
            self.t = 0

        def reset(self, seed=None, options=None):
            if seed is not None:
                self.env.seed(seed)
            self.t = 0
            return np.asarray(self.env.reset(), np.float32), {}

        def step(self, a):
            obs, r, done, _ = self.env.step(np.clip(a, -1, 1))
            self.t += 1
            return np.asarray(obs, np.float32), float(r), bool(done), self.t >= MAX_STEPS, {}

    return Swingup


def train(steps, seed):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    swingup = make_env_class()
    venv = VecNormalize(DummyVecEnv([swingup, swingup]), norm_obs=True, norm_reward=True,
                        clip_obs=10.0, clip_reward=10.0, gamma=0.99)
    venv.seed(seed)
    model = PPO("MlpPolicy", venv, n_steps=1024, batch_size=64, n_epochs=10, learning_rate=2e-4,
                gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5,
                max_grad_norm=0.5, seed=seed, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
                                   activation_fn=torch.nn.Tanh,
                                   log_std_init=math.log(math.sqrt(0.5))))
    start = time.time()
    model.learn(steps)
    print(f"trained {steps} steps in {time.time() - start:.0f} s", flush=True)
    venv.training = False

    def act(obs):
        o = venv.normalize_obs(np.asarray(obs, np.float32)[None])
        a, _ = model.predict(o, deterministic=True)
        return float(np.clip(a[0][0], -1.0, 1.0))

    return act, swingup


def our_return(learner, start, act):
    """Our closed-loop episode from `start` = (x, ẋ, θ, θ̇)."""
    x, xd, th, thd = start
    obs = [x, xd, math.cos(th), math.sin(th), thd]
    actions, total = [], 0.0
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "actions.txt")
        for _ in range(MAX_STEPS):
            actions.append(act(obs))
            with open(path, "w") as f:
                f.write("\n".join(repr(float(np.float32(a))) for a in actions) + "\n")
            out = subprocess.run([learner, "trajectory", "--env", "pendulum-swingup", "--state",
                                  ",".join(map(repr, start)), "--actions", path],
                                 check=True, capture_output=True, text=True).stdout
            last = json.loads(out.splitlines()[-1])
            obs, total = last["obs"], total + last["reward"]
    return total


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--learner", default="target/release/learner")
    args = parser.parse_args()
    act, swingup = train(args.steps, args.seed)
    env = swingup()
    pyb, ours = [], []
    for i in range(args.episodes):
        obs, _ = env.reset(seed=10_000 + i)
        robot = env.env.robot
        start = list(robot.slider.current_position()) + list(robot.j1.current_position())
        total = 0.0
        for _ in range(MAX_STEPS):
            obs, r, terminated, truncated, _ = env.step(np.array([act(obs)], np.float32))
            total += r
            if terminated or truncated:
                break
        pyb.append(total)
        ours.append(our_return(args.learner, start, act))
        print(f"episode {i}: PyBullet {pyb[-1]:.2f}, ours {ours[-1]:.2f}", flush=True)
    print(json.dumps({"steps": args.steps, "seed": args.seed, "pybullet": pyb, "ours": ours,
                      "median_pybullet": float(np.median(pyb)),
                      "median_ours": float(np.median(ours))}))


if __name__ == "__main__":
    main()
