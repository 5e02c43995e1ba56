"""A trained run's deterministic policy in numpy, computed as `learner eval` computes it.

What eval does (learner-tools/src/eval.rs, model/src/policy.rs, model/src/normalize.rs):

- the observation (f32) is normalized when `normalize_obs` is set:
  `clip((x - mean) / sqrt(var + eps), -clip, clip)`, every operation in f32, with the
  checkpoint's f64 `obs_norm.mean` / `obs_norm.var` rounded to f32 and `eps = norm_eps`,
  `clip = obs_clip` from config.toml (both rounded to f32);
- the policy MLP: `h = h @ W.T + b` per layer (`policy.{i}.weight` is `[out, in]`), the
  config's `activation` (tanh, or relu: max(h, 0)) after every hidden layer and, with
  `tanh_mean`, a Tanh after the output layer too; f32 throughout;
- the action is that mean (no noise); the env clips it to [-1, 1].
"""

import os
import tomllib

import numpy as np
from safetensors.numpy import load_file

CHECKPOINT = "checkpoint.safetensors"
CONFIG = "config.toml"


class Policy:
    def __init__(self, run_dir):
        with open(os.path.join(run_dir, CONFIG), "rb") as f:
            config = tomllib.load(f)
        run, ppo = config["run"], config["ppo"]
        self.run_dir = run_dir
        self.env = run["env"]
        self.seed = run.get("seed")
        self.tanh_mean = bool(ppo["tanh_mean"])
        # Configs from before the setting existed are Tanh's.
        self.activation = ppo.get("activation", "tanh")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"{run_dir}: unknown activation {self.activation!r}")
        self.normalize = bool(ppo["normalize_obs"])
        self.eps = np.float32(ppo["norm_eps"])
        self.clip = np.float32(ppo["obs_clip"])
        tensors = load_file(os.path.join(run_dir, CHECKPOINT))
        counters = tensors.get("counters.policy_version_global_step")
        self.global_step = int(counters[1]) if counters is not None else None
        self.layers = []
        i = 0
        while f"policy.{i}.weight" in tensors:
            w = tensors[f"policy.{i}.weight"].astype(np.float32)
            b = tensors[f"policy.{i}.bias"].astype(np.float32)
            self.layers.append((np.ascontiguousarray(w.T), b))
            i += 1
        if not self.layers:
            raise ValueError(f"{run_dir}/{CHECKPOINT} has no policy.0.weight")
        hidden = [w.shape[1] for w, _ in self.layers[:-1]]
        if "hidden_sizes" in ppo and list(ppo["hidden_sizes"]) != hidden:
            raise ValueError(f"{run_dir}: checkpoint hidden sizes {hidden}, "
                             f"config {ppo['hidden_sizes']}")
        self.mean = tensors["obs_norm.mean"].astype(np.float64).astype(np.float32)
        self.var = tensors["obs_norm.var"].astype(np.float64).astype(np.float32)
        self.obs_dim = self.layers[0][0].shape[0]
        self.act_dim = self.layers[-1][0].shape[1]

    def normalized(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if not self.normalize:
            return x
        out = (x - self.mean) / np.sqrt(self.var + self.eps)
        return np.minimum(np.maximum(out, -self.clip), self.clip).astype(np.float32)

    def net(self, x):
        """The MLP on normalized observations (one row or a batch of rows)."""
        h = np.asarray(x, dtype=np.float32)
        last = len(self.layers) - 1
        for i, (wt, b) in enumerate(self.layers):
            h = self.after(i, last, h @ wt + b)
        return h.astype(np.float32)

    def after(self, layer, last, h):
        """What follows layer `layer` of `last + 1`: the activation, or on the output the
        optional Tanh."""
        if layer < last:
            return np.tanh(h) if self.activation == "tanh" else np.maximum(h, 0)
        return np.tanh(h) if self.tanh_mean else h

    def action(self, obs):
        """The deterministic action for one raw observation, clipped to [-1, 1] as our env and
        PyBullet's both clip it."""
        return np.clip(self.net(self.normalized(obs)), -1.0, 1.0).astype(np.float32)

    def net_float64(self, x):
        """The same MLP in float64: a reference for the f32 rounding of `net`."""
        h = np.asarray(x, dtype=np.float64)
        last = len(self.layers) - 1
        for i, (wt, b) in enumerate(self.layers):
            h = self.after(i, last, h @ wt.astype(np.float64) + b.astype(np.float64))
        return h
