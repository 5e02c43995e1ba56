//! A small, seedable, serializable random number generator: the one stream type every part of a
//! run draws from (environment resets, action sampling, minibatch shuffles, initial weights).
//!
//! Why our own: the full state is two `u64`s, so a checkpoint can store it exactly and a resumed
//! run continues the same random stream; and no external crate's algorithm can change under us.
//!
//! May depend on: serde only. Known by: everything else in the workspace.

use serde::{Deserialize, Serialize};

pub mod fuzz;

// Measures the allocations of `fuzz`'s own test.
#[cfg(test)]
#[global_allocator]
static ALLOCATIONS: fuzz::LargestAllocation = fuzz::LargestAllocation;

/// xorshift128+ over two `u64`s, seeded through SplitMix64.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rng {
    state: [u64; 2],
    /// A second normal deviate from the last Box–Muller draw, kept so draws come in pairs.
    spare_normal: Option<u64>,
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator whose stream depends only on `seed`.
    pub fn new(seed: u64) -> Self {
        let mut s = seed;
        let state = [splitmix64(&mut s), splitmix64(&mut s)];
        Self {
            state,
            spare_normal: None,
        }
    }

    /// An independent stream for a sub-component (an actor id, an episode), derived from `seed`.
    pub fn derive(seed: u64, stream: u64) -> Self {
        let mut s = seed ^ stream.wrapping_mul(0xD605_BBB5_8C8A_BE8F);
        Self::new(splitmix64(&mut s))
    }

    pub fn next_u64(&mut self) -> u64 {
        let [mut s0, s1] = [self.state[1], self.state[0]];
        let result = s0.wrapping_add(s1);
        s0 = s1;
        let mut t = self.state[1];
        t ^= t << 23;
        let new1 = t ^ s0 ^ (t >> 17) ^ (s0 >> 26);
        self.state = [self.state[1], new1];
        result
    }

    /// The complete state (the generator words and the pending normal deviate), for formats
    /// that carry it across processes; [`Rng::from_parts`] rebuilds the same stream.
    pub fn to_parts(&self) -> ([u64; 2], Option<u64>) {
        (self.state, self.spare_normal)
    }

    /// The generator whose state [`Rng::to_parts`] returned.
    pub fn from_parts(state: [u64; 2], spare_normal: Option<u64>) -> Self {
        Self {
            state,
            spare_normal,
        }
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        (self.uniform() * n as f64) as usize
    }

    /// Standard normal deviate (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        if let Some(bits) = self.spare_normal.take() {
            return f64::from_bits(bits);
        }
        let u1 = 1.0 - self.uniform(); // (0, 1], so ln is finite
        let u2 = self.uniform();
        let radius = (-2.0 * u1.ln()).sqrt();
        let angle = std::f64::consts::TAU * u2;
        self.spare_normal = Some((radius * angle.sin()).to_bits());
        radius * angle.cos()
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the same seed gives the same stream; a different seed a different one.
    #[test]
    fn seeded_streams_repeat_and_differ() {
        let a: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(1);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(1);
                move |_| r.next_u64()
            })
            .collect();
        let c: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(2);
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    /// Invariant: uniform draws stay in range and normals have about zero mean and unit variance.
    #[test]
    fn distributions_have_the_right_moments() {
        let mut rng = Rng::new(7);
        let n = 200_000;
        let mut sum = 0.0;
        let mut sum_sq = 0.0;
        for _ in 0..n {
            let u = rng.uniform();
            assert!((0.0..1.0).contains(&u));
            let z = rng.normal();
            sum += z;
            sum_sq += z * z;
        }
        let mean = sum / n as f64;
        let var = sum_sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    /// Invariant: a shuffle is a permutation.
    #[test]
    fn shuffle_permutes() {
        let mut rng = Rng::new(3);
        let mut v: Vec<usize> = (0..100).collect();
        rng.shuffle(&mut v);
        assert_ne!(v, (0..100).collect::<Vec<_>>());
        v.sort_unstable();
        assert_eq!(v, (0..100).collect::<Vec<_>>());
    }

    /// Invariant: a generator rebuilt from its parts, mid-pair of normal deviates, continues the
    /// same stream.
    #[test]
    fn parts_rebuild_the_stream() {
        let mut a = Rng::new(11);
        a.normal();
        let (state, spare) = a.to_parts();
        assert!(spare.is_some());
        let mut b = Rng::from_parts(state, spare);
        for _ in 0..5 {
            assert_eq!(a.normal().to_bits(), b.normal().to_bits());
        }
        assert_eq!(a, b);
    }
}
