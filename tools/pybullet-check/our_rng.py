"""A Python port of our `rng::Rng` (rng/src/lib.rs), just the draws env resets use.

`learner eval --seed S` runs its episodes one after another from `Rng::new(S)`; each reset takes
one `uniform_range(-0.1, 0.1)` (pendulum: θ = 3.1415 + u), two (the double pendulum: θ then γ), four (Reacher: the target's x and y in
U(-0.27, 0.27), then θ and γ in U(-3.14, 3.14)) or eight (Ant: the joint angles in
action order). With this port `transfer` rebuilds eval's initial states exactly, to replay an
episode of ours under the numpy policy.
"""

MASK = (1 << 64) - 1


def _splitmix64(x):
    """(new x, output), as `splitmix64(&mut x)`."""
    x = (x + 0x9E3779B97F4A7C15) & MASK
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return x, z ^ (z >> 31)


class Rng:
    def __init__(self, seed):
        s = seed & MASK
        s, a = _splitmix64(s)
        s, b = _splitmix64(s)
        self.state = [a, b]

    def next_u64(self):
        # Word for word as the Rust (whose roles of the two words differ from the textbook
        # xorshift128+; what matters here is the same stream).
        lo, hi = self.state
        result = (hi + lo) & MASK
        t = hi
        t ^= (t << 23) & MASK
        new = t ^ lo ^ (t >> 17) ^ (lo >> 26)
        self.state = [hi, new]
        return result

    def uniform(self):
        return (self.next_u64() >> 11) * (1.0 / (1 << 53))

    def uniform_range(self, lo, hi):
        return lo + (hi - lo) * self.uniform()


THETA0 = 3.1415


# The walkers' joints, each drawn U(−0.1, 0.1) at reset in order.
JOINTS = {"ant": 8, "hopper": 3, "walker2d": 6, "half-cheetah": 6}


def eval_initial_states(env, seed, episodes):
    """The initial states `learner eval --seed seed` starts its episodes from, in the form
    `learner trajectory --state` takes (f32 values, as our envs hold them)."""
    import numpy as np

    rng = Rng(seed)
    states = []
    for _ in range(episodes):
        if env in ("pendulum-swingup", "inverted-pendulum"):
            center = THETA0 if env == "pendulum-swingup" else 0.0
            theta = float(np.float32(center + rng.uniform_range(-0.1, 0.1)))
            states.append([0.0, 0.0, theta, 0.0])
        elif env == "inverted-double-pendulum":
            theta = float(np.float32(rng.uniform_range(-0.1, 0.1)))
            gamma = float(np.float32(rng.uniform_range(-0.1, 0.1)))
            states.append([0.0, 0.0, theta, 0.0, gamma, 0.0])
        elif env == "reacher":
            tx, ty = (float(np.float32(rng.uniform_range(-0.27, 0.27))) for _ in range(2))
            theta, gamma = (float(np.float32(rng.uniform_range(-3.14, 3.14))) for _ in range(2))
            states.append([theta, 0.0, gamma, 0.0, tx, ty])
        else:
            joints = JOINTS[env]
            states.append([float(np.float32(rng.uniform_range(-0.1, 0.1))) for _ in range(joints)])
    return states
