#!/usr/bin/env python3
"""Reference numbers for the PPO pieces that learner/testdata/ppo_golden.json (SB3/torch) does not
cover: the exact diagonal-Gaussian KL, the KL-penalty loss for fixed β, the adaptive-β rule, the
clipped value losses (SB3's and CleanRL's), Huber with δ ≠ 1 and rewards-to-go that bootstrap at a
truncation or a batch cut.

Plain NumPy in float64, written from the formulas of the papers and libraries rather than from
the learner's code; where a closed form is involved it is taken by another route (the KL through
full covariance matrices, rewards-to-go as forward sums). Run it with a Python that has NumPy:

    /tmp/pyb-venv/bin/python tools/reference/ppo_extra.py > tools/reference/ppo_extra.json

The learner's tests (learner/src/golden.rs) load the JSON it prints.
"""
import json

import numpy as np

SEED = 20250610
rng = np.random.default_rng(SEED)


def gaussian_kl_full_covariance(mean_old, log_std_old, mean_new, log_std_new):
    """KL(N_old ‖ N_new) per row, through the general k-dimensional formula
    ½[tr(Σn⁻¹Σo) + (μn − μo)ᵀ Σn⁻¹ (μn − μo) − k + ln(det Σn / det Σo)]."""
    k = mean_old.shape[1]
    cov_old = np.diag(np.exp(2.0 * log_std_old))
    cov_new = np.diag(np.exp(2.0 * log_std_new))
    inv_new = np.linalg.inv(cov_new)
    log_det_ratio = np.linalg.slogdet(cov_new)[1] - np.linalg.slogdet(cov_old)[1]
    out = []
    for mu_o, mu_n in zip(mean_old, mean_new):
        diff = mu_n - mu_o
        out.append(0.5 * (np.trace(inv_new @ cov_old) + diff @ inv_new @ diff - k + log_det_ratio))
    return np.array(out)


def diag_gaussian_kl_block():
    batch, act_dim = 7, 3
    mean_old = rng.normal(size=(batch, act_dim))
    mean_new = mean_old + 0.3 * rng.normal(size=(batch, act_dim))
    log_std_old = rng.normal(scale=0.4, size=act_dim)
    log_std_new = log_std_old + rng.normal(scale=0.2, size=act_dim)
    kl = gaussian_kl_full_covariance(mean_old, log_std_old, mean_new, log_std_new)
    return {
        "semantics": "KL(old || new) of diagonal Gaussians per row (full-covariance formula) and its mean over the batch",
        "batch": batch,
        "act_dim": act_dim,
        "mean_old": mean_old.ravel().tolist(),
        "log_std_old": log_std_old.tolist(),
        "mean_new": mean_new.ravel().tolist(),
        "log_std_new": log_std_new.tolist(),
        "kl": kl.tolist(),
        "kl_mean": float(kl.mean()),
    }


def kl_penalty_block(kl_block):
    batch = kl_block["batch"]
    log_ratio = 0.2 * rng.normal(size=batch)
    advantages = 1.5 * rng.normal(size=batch)
    ratio = np.exp(log_ratio)
    kl = np.array(kl_block["kl"])
    betas = [0.3, 1.0, 3.0, 10.0]
    # The PPO paper's eq. (8), negated to be minimised: −E[r·Â − β·KL[π_old, π]].
    losses = [float(-np.mean(ratio * advantages - beta * kl)) for beta in betas]
    clip = 0.1
    return {
        "semantics": "-mean(ratio * adv - beta * kl) with the kl of diag_gaussian_kl; clip_fraction = mean(|ratio - 1| > clip)",
        "log_ratio": log_ratio.tolist(),
        "advantages": advantages.tolist(),
        "betas": betas,
        "losses": losses,
        "clip": clip,
        "clip_fraction": float(np.mean(np.abs(ratio - 1.0) > clip)),
    }


def adaptive_beta_block():
    """The PPO paper's §4 rule: after an update with KL d, β ← β/2 if d < d_targ/1.5,
    β ← 2β if d > 1.5·d_targ, else kept."""
    cases = []
    for d_targ in [0.003, 0.01, 0.03]:
        for factor in [0.1, 0.5, 0.66, 1.0, 1.4, 1.6, 5.0]:
            for beta in [0.3, 1.0, 3.0]:
                cases.append((beta, factor * d_targ, d_targ))
        # Exactly on the thresholds the strict comparisons keep β.
        cases.append((1.0, d_targ / 1.5, d_targ))
        cases.append((1.0, d_targ * 1.5, d_targ))
    beta, kl, d_targ = (np.array(column) for column in zip(*cases))
    adapted = np.where(kl < d_targ / 1.5, beta * 0.5, np.where(kl > d_targ * 1.5, beta * 2.0, beta))
    # One β carried through a sequence of updates' KLs.
    sequence_kl = [0.001, 0.001, 0.02, 0.012, 0.04, 0.009, 0.0001]
    sequence = []
    b = 1.0
    for d in sequence_kl:
        b = b * 0.5 if d < 0.01 / 1.5 else (b * 2.0 if d > 0.01 * 1.5 else b)
        sequence.append(b)
    return {
        "semantics": "beta/2 if kl < d_targ/1.5, 2*beta if kl > 1.5*d_targ, else beta; sequence: beta0 = 1, d_targ = 0.01",
        "beta": beta.tolist(),
        "kl": kl.tolist(),
        "d_targ": d_targ.tolist(),
        "adapted": adapted.tolist(),
        "sequence_kl": sequence_kl,
        "sequence_beta": sequence,
    }


def huber(error, delta):
    """torch.nn.HuberLoss(delta) element-wise, and its derivative in the error."""
    inside = np.abs(error) <= delta
    loss = np.where(inside, 0.5 * error**2, delta * (np.abs(error) - 0.5 * delta))
    grad = np.where(inside, error, delta * np.sign(error))
    return loss, grad


def huber_block():
    n = 9
    pred = 2.0 * rng.normal(size=n)
    target = rng.normal(size=n)
    results = {}
    for delta in [0.3, 0.5, 2.0]:
        loss, grad = huber(pred - target, delta)
        results[str(delta)] = {"loss": float(loss.mean()), "grad": (grad / n).tolist()}
    return {
        "semantics": "mean Huber(pred - target, delta) (torch HuberLoss) and its gradient in pred, per delta",
        "pred": pred.tolist(),
        "target": target.tolist(),
        "results": results,
    }


def value_clip_block():
    n, clip, delta = 10, 0.2, 0.7
    old_values = rng.normal(size=n)
    # Some predictions inside ±clip of the old value, some beyond, on both sides.
    pred = old_values + np.array([0.05, -0.1, 0.35, -0.5, 0.19, -0.25, 0.8, 0.0, -0.15, 0.3])
    returns = old_values + 0.6 * rng.normal(size=n)
    step = pred - old_values
    inside = np.abs(step) < clip
    clipped_pred = old_values + np.clip(step, -clip, clip)

    def squared(e):
        return e**2, 2.0 * e

    out = {}
    for name, error in [("mse", squared), ("huber", lambda e: huber(e, delta))]:
        # SB3: values_pred = old + clamp(V − old, ±clip); loss = plain loss(returns, values_pred).
        loss, grad = error(clipped_pred - returns)
        out[f"sb3_{name}"] = {"loss": float(loss.mean()), "grad": (grad * inside / n).tolist()}
        # CleanRL: max of the unclipped and clipped errors; MSE carries CleanRL's ½.
        scale = 0.5 if name == "mse" else 1.0
        plain, d_plain = error(pred - returns)
        clipped, d_clipped = error(clipped_pred - returns)
        worst = np.maximum(plain, clipped)
        d = np.where(plain > clipped, d_plain, d_clipped * inside)
        out[f"cleanrl_{name}"] = {"loss": float(scale * worst.mean()), "grad": (scale * d / n).tolist()}
    return {
        "semantics": "value clipping around old_values by clip: sb3 = plain loss of old + clip(V - old); "
        "cleanrl = max of unclipped and clipped losses (MSE halved); mse = (v - R)^2, huber with huber_delta; grad in pred",
        "clip": clip,
        "huber_delta": delta,
        "pred": pred.tolist(),
        "old_values": old_values.tolist(),
        "returns": returns.tolist(),
        **out,
    }


def rewards_to_go_bootstrap_block():
    gamma = 0.97
    rewards = rng.normal(size=12)
    values = rng.normal(size=12)
    next_values = rng.normal(size=12)
    terminated = np.zeros(12, dtype=bool)
    truncated = np.zeros(12, dtype=bool)
    terminated[3] = True
    truncated[7] = True
    # The last step (11) is neither: the batch cuts its episode.
    n = len(rewards)
    returns = np.zeros(n)
    for t in range(n):
        # Forward: sum the discounted rewards to the episode's last step in the batch, then add
        # the discounted value of the state after it unless the episode terminated there.
        end = t
        while not (terminated[end] or truncated[end]) and end + 1 < n:
            end += 1
        discounts = gamma ** np.arange(end - t + 1)
        total = float(discounts @ rewards[t : end + 1])
        if not terminated[end]:
            total += gamma ** (end - t + 1) * next_values[end]
        returns[t] = total
    return {
        "semantics": "rewards-to-go per episode, bootstrapping gamma*next_values at a truncated step and at the batch's "
        "last step, nothing at a terminated one; advantages = returns - values",
        "gamma": gamma,
        "rewards": rewards.tolist(),
        "values": values.tolist(),
        "next_values": next_values.tolist(),
        "terminated": terminated.astype(int).tolist(),
        "truncated": truncated.astype(int).tolist(),
        "returns": returns.tolist(),
        "advantages": (returns - values).tolist(),
    }


def main():
    kl = diag_gaussian_kl_block()
    blocks = {
        "generator": f"tools/reference/ppo_extra.py, numpy {np.__version__}, float64",
        "seed": SEED,
        "diag_gaussian_kl": kl,
        "kl_penalty": kl_penalty_block(kl),
        "adaptive_beta": adaptive_beta_block(),
        "huber": huber_block(),
        "value_clip": value_clip_block(),
        "rewards_to_go_bootstrap": rewards_to_go_bootstrap_block(),
    }
    print(json.dumps(blocks, indent=1))


if __name__ == "__main__":
    main()
