"""The other direction of `transfer`: Stable-Baselines3 PPO trained in PyBullet with the study's
hyperparameters, its deterministic policy evaluated in PyBullet and in ours from the same start
states.

    VENV/bin/pip install torch stable-baselines3 gymnasium shimmy "setuptools<81"
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --env pendulum-swingup --steps 300000 --seed 1
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --env ant --steps 2000000 --seed 1 --save DIR
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --env ant --load DIR --episodes 20
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --env ant --engine ours --steps 2000000 --save DIR
    VENV/bin/python tools/pybullet-check/sb3_transfer.py --env hopper --hyperparameters zoo --steps 2000000 --save DIR

`--engine ours` trains SB3 in ours instead of PyBullet (evaluation as below), to tell what SB3's
algorithm does from what PyBullet's simulator does; `--obs-stats per-rollout` has VecNormalize
keep its observation statistics as ours does (frozen during a rollout, updated after it).

SB3's settings: PPO, 2 environments (DummyVecEnv) of 1024 steps (N·T = 2048), minibatch 64, 10
epochs, lr 2e-4, γ 0.99, GAE λ 0.95, clip 0.2, no entropy bonus, value coefficient 0.5, max
grad norm 0.5, separate 64-64 Tanh networks, initial action variance 0.5 (log σ = log √0.5),
VecNormalize on observations and rewards (clip 10); one torch thread. The rest is SB3's own: no
Tanh on the mean (the action is clipped to [−1, 1]), MSE value loss, orthogonal initialization,
Adam ε 1e-5, where the study preset has a Tanh mean, Huber, PyTorch's default initialization and
ε 1e-8 (`learner --value-loss mse --tanh-mean false --ortho-init true --adam-eps 1e-5` trains
ours as SB3 trains here). `--hyperparameters zoo` trains with rl-baselines3-zoo's
`hyperparams/ppo.yml` entry instead, what `learner --preset zoo` runs: on the walkers and the
Ant 16 environments of 512 steps, minibatch 128, 20 epochs, lr 3e-5, clip 0.4 (`lin_0.4` for
Hopper and Walker2D), λ 0.9, gSDE every 4 steps, log σ −2 (Ant −1), ReLU 256-256, no
orthogonal initialization; on Reacher the same with 8 environments, minibatch 64, `lin_0.4`
and log σ −2.7; on the pendulums 8 of 2048, minibatch 64, lr 2.5e-4. Episodes are truncated at
the registered PyBullet time limit (1000 steps; Reacher 150). `--save DIR` keeps the model and its normalizer (`model.zip`,
`vecnormalize.pkl`), how it was trained (`training.json`) and its training episodes
(`monitor-*.monitor.csv`); `--load DIR` evaluates a saved one without training. `--shipped` evaluates the policy PyBullet ships
for the env instead of training one (`pybullet_envs/examples/enjoy_TF_*_2017may.py`: a ReLU 128-64
MLP on the raw observation, trained in PyBullet by its authors).

Evaluation: episode i starts from PyBullet's `env.seed(10000 + i); env.reset()`; ours from the
same state through `learner trajectory --state … --actions -` (the pendulums' x, ẋ, θ, θ̇, and
the double's γ, γ̇; Reacher's θ, θ̇, γ, γ̇ and target; the Ant's 8 joint angles, at rest, as PyBullet's reset leaves it), closed loop: the SB3 policy (its
VecNormalize statistics frozen) reads each of our observations and writes the next action to
the trajectory's stdin. Prints each episode's return in both engines and a JSON summary line.
"""

import argparse
import importlib
import json
import math
import os
import subprocess
import time

import numpy as np

import pybullet_shim

MAX_STEPS = 1000
# The registered time limits where not 1000 steps.
EPISODE_STEPS = {"reacher": 150}
TRAINING_FILE = "training.json"
DIMS = {"pendulum-swingup": (5, 1), "inverted-pendulum": (5, 1),
        "inverted-double-pendulum": (9, 1), "ant": (28, 8), "hopper": (15, 3), "walker2d": (22, 6),
        "half-cheetah": (26, 6), "reacher": (9, 2)}
WALKERS = ("ant", "hopper", "walker2d", "half-cheetah")
PENDULUMS = ("pendulum-swingup", "inverted-pendulum", "inverted-double-pendulum")


def episode_steps(env_name):
    return EPISODE_STEPS.get(env_name, MAX_STEPS)


def make_env_class(env_name):
    import gymnasium
    from gymnasium import spaces

    obs_dim, act_dim = DIMS[env_name]

    class Bullet(gymnasium.Env):
        """A PyBullet env under gymnasium's API, truncated at its registered time limit."""

        def __init__(self):
            self.env = pybullet_shim.make_connected(env_name)
            self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
            self.t = 0

        def reset(self, seed=None, options=None):
            if seed is not None:
                self.env.seed(seed)
            self.t = 0
            return np.asarray(self.env.reset(), np.float32), {}

        def step(self, a):
            obs, r, done, _ = self.env.step(np.clip(a, -1, 1))
            self.t += 1
            return (np.asarray(obs, np.float32), float(r), bool(done), self.t >= episode_steps(env_name),
                    {})

    return Bullet


def make_our_env_class(env_name, learner):
    """Ours under gymnasium's API: each episode one `learner trajectory --actions -` process,
    stepped closed loop through its stdin, from the reset distribution of ours and PyBullet's
    (joint angles uniform in ±0.1 rad about the rest pose, at rest) or from
    `reset(options={"state": …})`, a `learner trajectory --state`."""
    import gymnasium
    from gymnasium import spaces

    obs_dim, act_dim = DIMS[env_name]

    class Ours(gymnasium.Env):
        def __init__(self):
            self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
            self.rng = np.random.default_rng()
            self.proc = None

        def start(self):
            if env_name in WALKERS:
                return self.rng.uniform(-0.1, 0.1, act_dim).tolist()
            if env_name == "inverted-double-pendulum":
                theta, gamma = self.rng.uniform(-0.1, 0.1, 2)
                return [0.0, 0.0, theta, 0.0, gamma, 0.0]
            if env_name == "inverted-pendulum":
                return [0.0, 0.0, self.rng.uniform(-0.1, 0.1), 0.0]
            if env_name == "reacher":
                # PyBullet's order: the target's x and y, then the shoulder and the elbow.
                tx, ty = self.rng.uniform(-0.27, 0.27, 2)
                theta, gamma = self.rng.uniform(-3.14, 3.14, 2)
                return [theta, 0.0, gamma, 0.0, tx, ty]
            # PyBullet's swing-up reset: the cart at rest at 0, the hinge at rest at
            # 3.1415 + U(−0.1, 0.1) (its literal, not π).
            return [0.0, 0.0, 3.1415 + self.rng.uniform(-0.1, 0.1), 0.0]

        def reset(self, seed=None, options=None):
            if seed is not None:
                self.rng = np.random.default_rng(seed)
            self.close()
            state = (options or {}).get("state") or self.start()
            self.proc = subprocess.Popen(
                [learner, "trajectory", "--env", env_name, "--state",
                 ",".join(map(repr, state)), "--actions", "-"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
            return np.asarray(json.loads(self.proc.stdout.readline())["obs"], np.float32), {}

        def step(self, a):
            a = np.clip(a, -1.0, 1.0)
            self.proc.stdin.write(",".join(repr(float(v)) for v in a) + "\n")
            self.proc.stdin.flush()
            line = json.loads(self.proc.stdout.readline())
            return (np.asarray(line["obs"], np.float32), float(line["reward"]),
                    bool(line["terminated"]), bool(line["truncated"]), {})

        def close(self):
            """Ends the episode's process; an error if it failed rather than being cut short."""
            if self.proc is not None:
                self.proc.kill()
                code = self.proc.wait()
                self.proc = None
                if code not in (0, -9):
                    raise RuntimeError(f"learner trajectory exited with {code}")

    return Ours


def rollout_obs_stats(rms):
    """VecNormalize's observation statistics `rms` kept as ours keeps them: frozen while a
    rollout is collected, then updated from all of its raw observations at once (SB3 updates
    them every step); `flush()` at the end of each rollout."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    class RolloutObsStats(RunningMeanStd):
        def update(self, obs):
            self.pending.append(np.array(obs, copy=True))

        def flush(self):
            if self.pending:
                RunningMeanStd.update(self, np.concatenate(self.pending))
                self.pending = []

    stats = RolloutObsStats(shape=rms.mean.shape)
    stats.mean, stats.var, stats.count, stats.pending = rms.mean, rms.var, rms.count, []
    return stats


def hyperparameters(env_name, which):
    """(environments, PPO keyword arguments) of the study's settings or the zoo's."""
    import torch

    if which == "study":
        return 2, dict(n_steps=1024, batch_size=64, n_epochs=10, learning_rate=2e-4, gamma=0.99,
                       gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5,
                       max_grad_norm=0.5,
                       policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
                                          activation_fn=torch.nn.Tanh,
                                          log_std_init=math.log(math.sqrt(0.5))))
    if env_name in PENDULUMS:
        return 8, dict(n_steps=2048, batch_size=64, gae_lambda=0.95, gamma=0.99, n_epochs=10,
                       ent_coef=0.0, learning_rate=2.5e-4, clip_range=0.2)
    clip = 0.4
    if env_name in ("hopper", "walker2d", "reacher"):
        def clip(progress_remaining):
            return 0.4 * progress_remaining
    # Reacher's entry is the walkers' with 8 environments, minibatch 64 and log σ −2.7.
    reacher = env_name == "reacher"
    log_std = {"ant": -1.0, "reacher": -2.7}.get(env_name, -2.0)
    return 8 if reacher else 16, dict(n_steps=512, batch_size=64 if reacher else 128, gamma=0.99,
                    gae_lambda=0.9, n_epochs=20,
                    ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5, learning_rate=3e-5,
                    clip_range=clip, use_sde=True, sde_sample_freq=4,
                    policy_kwargs=dict(log_std_init=log_std,
                                       ortho_init=False, activation_fn=torch.nn.ReLU,
                                       net_arch=dict(pi=[256, 256], vf=[256, 256])))


def train(env_name, steps, seed, save, engine="pybullet", learner=None, obs_stats="per-step",
          which="study"):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    bullet = make_env_class(env_name) if engine == "pybullet" else make_our_env_class(env_name,
                                                                                        learner)
    if save:
        os.makedirs(save, exist_ok=True)

    def monitored(i):
        # The training curve (episode returns, lengths, wall time) when the model is kept.
        return lambda: Monitor(bullet(), os.path.join(save, f"monitor-{i}") if save else None)

    envs, kwargs = hyperparameters(env_name, which)
    venv = VecNormalize(DummyVecEnv([monitored(i) for i in range(envs)]), norm_obs=True,
                        norm_reward=True, clip_obs=10.0, clip_reward=10.0, gamma=0.99)
    venv.seed(seed)
    callback = None
    if obs_stats == "per-rollout":
        from stable_baselines3.common.callbacks import BaseCallback

        venv.obs_rms = rollout_obs_stats(venv.obs_rms)

        class Flush(BaseCallback):
            def _on_step(self):
                return True

            def _on_rollout_end(self):
                venv.obs_rms.flush()

        callback = Flush()
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, **kwargs)
    start = time.time()
    model.learn(steps, callback=callback)
    seconds = time.time() - start
    print(f"trained {steps} steps in {seconds:.0f} s ({steps / seconds:.0f} steps/s)", flush=True)
    if save:
        if hasattr(venv.obs_rms, "flush"):
            # Saved as SB3's own class, which loads anywhere.
            from stable_baselines3.common.running_mean_std import RunningMeanStd

            venv.obs_rms.flush()
            plain = RunningMeanStd(shape=venv.obs_rms.mean.shape)
            plain.mean, plain.var, plain.count = (venv.obs_rms.mean, venv.obs_rms.var,
                                                  venv.obs_rms.count)
            venv.obs_rms = plain
        model.save(os.path.join(save, "model.zip"))
        venv.save(os.path.join(save, "vecnormalize.pkl"))
        with open(os.path.join(save, TRAINING_FILE), "w") as f:
            json.dump({"env": env_name, "engine": engine, "steps": steps, "seed": seed,
                       "seconds": seconds, "hyperparameters": which}, f)
    return model, venv


def load(env_name, directory):
    """A kept model, its normalizer and how it was trained (None where not recorded)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    training = {"env": env_name, "steps": None, "seed": None}
    path = os.path.join(directory, TRAINING_FILE)
    if os.path.exists(path):
        with open(path) as f:
            training = json.load(f)
        if training["env"] != env_name:
            raise SystemExit(f"{directory} holds a model trained on {training['env']}, "
                             f"not {env_name}")
    bullet = make_env_class(env_name)
    venv = VecNormalize.load(os.path.join(directory, "vecnormalize.pkl"), DummyVecEnv([bullet]))
    return PPO.load(os.path.join(directory, "model.zip")), venv, training


SHIPPED = {"pendulum-swingup": "InvertedPendulumSwingupBulletEnv", "inverted-pendulum":
           "InvertedPendulumBulletEnv", "inverted-double-pendulum":
           "InvertedDoublePendulumBulletEnv", "ant": "AntBulletEnv", "hopper": "HopperBulletEnv",
           "walker2d": "Walker2DBulletEnv", "half-cheetah": "HalfCheetahBulletEnv"}


def shipped_actor(env_name):
    """PyBullet's shipped policy for `env_name`, read from its example file's weight arrays (the
    module's own `SmallReactivePolicy.act`: ReLU, ReLU, linear; no observation normalization)."""
    pybullet_shim._bare_package("pybullet_envs")
    module = importlib.import_module(
        f"pybullet_envs.examples.enjoy_TF_{SHIPPED[env_name]}_v0_2017may")
    layers = [(module.weights_dense1_w, module.weights_dense1_b),
              (module.weights_dense2_w, module.weights_dense2_b),
              (module.weights_final_w, module.weights_final_b)]
    obs_dim, act_dim = DIMS[env_name]
    if layers[0][0].shape[0] != obs_dim or layers[-1][0].shape[1] != act_dim:
        raise SystemExit(f"the shipped {SHIPPED[env_name]} policy maps "
                         f"{layers[0][0].shape[0]} -> {layers[-1][0].shape[1]}, "
                         f"not {obs_dim} -> {act_dim}")

    def act(obs):
        x = np.asarray(obs, np.float64)
        for w, b in layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        w, b = layers[-1]
        return np.clip(x @ w + b, -1.0, 1.0).astype(np.float32)

    return act


def actor(model, venv):
    venv.training = False

    def act(obs):
        o = venv.normalize_obs(np.asarray(obs, np.float32)[None])
        a, _ = model.predict(o, deterministic=True)
        return np.clip(np.asarray(a[0], np.float32), -1.0, 1.0)

    return act


def start_state(env_name, env):
    """What `learner trajectory --state` needs of PyBullet's state just after reset."""
    robot = env.robot
    if env_name in ("pendulum-swingup", "inverted-pendulum"):
        return list(robot.slider.current_position()) + list(robot.j1.current_position())
    if env_name == "inverted-double-pendulum":
        return (list(robot.slider.current_position()) + list(robot.j1.current_position())
                + list(robot.j2.current_position()))
    if env_name == "reacher":
        return (list(robot.central_joint.current_position())
                + list(robot.elbow_joint.current_position())
                + [float(robot.jdict["target_x"].current_position()[0]),
                   float(robot.jdict["target_y"].current_position()[0])])
    return [float(j.current_position()[0]) for j in robot.ordered_joints]


def our_return(learner, env_name, start, act):
    """Our closed-loop episode from `start`, stepped one action at a time through stdin."""
    env = make_our_env_class(env_name, learner)()
    try:
        obs, _ = env.reset(options={"state": start})
        total = 0.0
        for _ in range(episode_steps(env_name)):
            obs, r, terminated, truncated, _ = env.step(act(obs))
            total += r
            if terminated or truncated:
                break
    finally:
        env.close()
    return total


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=sorted(DIMS), default="pendulum-swingup")
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--learner", default="target/release/learner")
    parser.add_argument("--engine", choices=["pybullet", "ours"], default="pybullet",
                        help="the simulator SB3 trains in (ours: through `learner trajectory`)")
    parser.add_argument("--obs-stats", choices=["per-step", "per-rollout"], default="per-step",
                        help="when VecNormalize updates its observation statistics (per-rollout: "
                             "as ours does)")
    parser.add_argument("--hyperparameters", choices=["study", "zoo"], default="study",
                        help="the study's settings or rl-baselines3-zoo's for the env")
    parser.add_argument("--save", metavar="DIR", help="keep the trained model and normalizer")
    parser.add_argument("--load", metavar="DIR", help="evaluate a saved model, train nothing")
    parser.add_argument("--shipped", action="store_true",
                        help="evaluate PyBullet's shipped policy for the env, train nothing")
    args = parser.parse_args()
    if args.shipped:
        act = shipped_actor(args.env)
        training = {"env": args.env, "steps": None, "seed": None, "policy": "shipped"}
    elif args.load:
        model, venv, training = load(args.env, args.load)
    else:
        model, venv = train(args.env, args.steps, args.seed, args.save, args.engine, args.learner,
                            args.obs_stats, args.hyperparameters)
        training = {"env": args.env, "steps": args.steps, "seed": args.seed}
    if not args.shipped:
        act = actor(model, venv)
    env = make_env_class(args.env)()
    pyb, ours = [], []
    for i in range(args.episodes):
        obs, _ = env.reset(seed=10_000 + i)
        start = start_state(args.env, env.env)
        total = 0.0
        for _ in range(episode_steps(args.env)):
            obs, r, terminated, truncated, _ = env.step(act(obs))
            total += r
            if terminated or truncated:
                break
        pyb.append(total)
        ours.append(our_return(args.learner, args.env, start, act))
        print(f"episode {i}: PyBullet {pyb[-1]:.2f}, ours {ours[-1]:.2f}", flush=True)
    print(json.dumps({"env": args.env, "steps": training["steps"], "seed": training["seed"],
                      "pybullet": pyb, "ours": ours,
                      "median_pybullet": float(np.median(pyb)),
                      "median_ours": float(np.median(ours))}))


if __name__ == "__main__":
    main()
