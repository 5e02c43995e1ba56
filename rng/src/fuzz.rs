//! Inputs for the property tests of decoders that read bytes from outside (frames off the
//! network, files on disk): seeded mutations of a valid input, and the largest allocation a
//! decode made, so a test can show that a declared length is not allocated before it is checked.
//!
//! Why here: every crate with such a decoder already knows this one, and the mutations must be
//! reproducible from a seed, which is what [`Rng`] is.

use crate::Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// `n` times the multiplier in `PPO_FUZZ_ROUNDS` (a whole number, at least 1; 1 when unset): the
/// property tests run their mutations and random inputs `rounds(count)` times, so CI runs them
/// as written and a longer hunt is `PPO_FUZZ_ROUNDS=100 cargo test --release --workspace fuzz`.
/// More rounds go on along the same seeded stream: every input of a shorter run is also tried.
///
/// # Panics
///
/// When `PPO_FUZZ_ROUNDS` is not a whole number of at least 1 (a test run asked for something
/// it cannot do, said at once).
pub fn rounds(n: usize) -> usize {
    static MULTIPLIER: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    let multiplier = *MULTIPLIER.get_or_init(|| match std::env::var("PPO_FUZZ_ROUNDS") {
        Err(_) => 1,
        Ok(text) => match text.trim().parse::<usize>() {
            Ok(m) if m >= 1 => m,
            _ => panic!("PPO_FUZZ_ROUNDS={text:?}: give a whole number of at least 1"),
        },
    });
    n.saturating_mul(multiplier)
}

/// `bytes` as lowercase hex, for failure messages that must reproduce the input.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// `bytes` with `remove` bytes at `at` (clamped to the end) replaced by `with`.
pub fn splice(bytes: &[u8], at: usize, remove: usize, with: &[u8]) -> Vec<u8> {
    let at = at.min(bytes.len());
    let end = at.saturating_add(remove).min(bytes.len());
    [&bytes[..at], with, &bytes[end..]].concat()
}

/// Integers that sit on the edges decoders get wrong: 0, 1, the largest values of each width
/// and their neighbours, sign bits.
const EDGES: [u64; 14] = [
    0,
    1,
    2,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    i64::MAX as u64,
    u64::MAX,
];

/// Seeded edits of byte strings: each one of the changes damage or a hostile sender makes.
pub struct Mutator {
    rng: Rng,
}

impl Mutator {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Rng::new(seed),
        }
    }

    /// The stream the edits draw from, for a test's own choices.
    pub fn rng(&mut self) -> &mut Rng {
        &mut self.rng
    }

    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.rng.below(n)
    }

    /// An edge integer (0, 1, a width's largest values and their neighbours) or, one time in
    /// four, a random one.
    pub fn integer(&mut self) -> u64 {
        if self.rng.below(4) == 0 {
            self.rng.next_u64()
        } else {
            EDGES[self.rng.below(EDGES.len())]
        }
    }

    /// `len` random bytes.
    pub fn bytes(&mut self, len: usize) -> Vec<u8> {
        (0..len).map(|_| self.rng.next_u64() as u8).collect()
    }

    /// Random bytes of a random length below `max_len`.
    pub fn random(&mut self, max_len: usize) -> Vec<u8> {
        let len = self.rng.below(max_len);
        self.bytes(len)
    }

    /// A copy of `valid` with one to four edits.
    pub fn mutate(&mut self, valid: &[u8]) -> Vec<u8> {
        self.mutate_with(valid, &[])
    }

    /// As [`Mutator::mutate`], some edits inserting or writing over bytes with one of `tokens`
    /// (a text format's punctuation and keywords, which random bytes seldom hit).
    pub fn mutate_with(&mut self, valid: &[u8], tokens: &[&str]) -> Vec<u8> {
        let mut bytes = valid.to_vec();
        for _ in 0..1 + self.rng.below(4) {
            bytes = self.edit(&bytes, tokens);
        }
        bytes
    }

    /// One edit of `bytes`.
    fn edit(&mut self, bytes: &[u8], tokens: &[&str]) -> Vec<u8> {
        let len = bytes.len();
        let at = self.rng.below(len + 1);
        let span = 1 + self.rng.below(8);
        match self.rng.below(if tokens.is_empty() { 8 } else { 10 }) {
            0 if len > 0 => {
                let mut bytes = bytes.to_vec();
                let bit = self.rng.below(8 * len);
                bytes[bit / 8] ^= 1 << (bit % 8);
                bytes
            }
            1 => {
                let random = self.bytes(span);
                splice(bytes, at, span, &random)
            }
            2 => {
                let random = self.bytes(span);
                splice(bytes, at, 0, &random)
            }
            3 => splice(bytes, at, span, &[]),
            4 => bytes[..at].to_vec(),
            5 => {
                // A run of the input repeated elsewhere: a field read twice, a length that
                // counts more elements than there are.
                let from = self.rng.below(len + 1);
                let run = bytes[from..(from + span).min(len)].to_vec();
                splice(bytes, at, 0, &run)
            }
            6 => {
                // An integer field (a length, a count, an offset) set to an edge value, in
                // each width and both byte orders.
                let width = [1, 2, 4, 8][self.rng.below(4)];
                let value = self.integer().to_le_bytes();
                let mut word = value[..width].to_vec();
                if self.rng.below(2) == 0 {
                    word.reverse();
                }
                splice(bytes, at, width, &word)
            }
            7 => splice(bytes, at, 1, &[[0x00, 0xff, 0x80, 0x7f][self.rng.below(4)]]),
            8 => {
                let token = tokens[self.rng.below(tokens.len())].as_bytes();
                splice(bytes, at, 0, token)
            }
            9 => {
                let token = tokens[self.rng.below(tokens.len())].as_bytes();
                splice(bytes, at, token.len(), token)
            }
            _ => bytes.to_vec(),
        }
    }
}

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, noting the largest single allocation of each thread. Install it in a
/// test binary (`#[global_allocator]`) and measure with [`LargestAllocation::during`].
pub struct LargestAllocation;

impl LargestAllocation {
    fn note(size: usize) {
        // Not during thread teardown, when the thread-local is gone.
        let _ = LARGEST.try_with(|largest| largest.set(largest.get().max(size)));
    }

    /// `f`'s result and the largest single allocation it made on this thread, in bytes.
    ///
    /// Panics unless this is the binary's global allocator: a measurement that saw nothing
    /// would pass any bound.
    pub fn during<T>(f: impl FnOnce() -> T) -> (T, usize) {
        const PROBE: usize = 1000;
        LARGEST.with(|largest| largest.set(0));
        drop(std::hint::black_box(vec![0u8; PROBE]));
        assert!(
            LARGEST.with(Cell::get) >= PROBE,
            "rng::fuzz::LargestAllocation is not the #[global_allocator] of this binary"
        );
        LARGEST.with(|largest| largest.set(0));
        let value = f();
        (value, LARGEST.with(Cell::get))
    }
}

// SAFETY: every call is passed to `System` unchanged; noting the size allocates nothing.
unsafe impl GlobalAlloc for LargestAllocation {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::note(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        Self::note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the same seed gives the same mutations, and they do change the input.
    #[test]
    fn mutations_repeat_from_a_seed_and_change_the_input() {
        let valid: Vec<u8> = (0..64).collect();
        let draw = |seed| {
            let mut m = Mutator::new(seed);
            (0..200).map(|_| m.mutate(&valid)).collect::<Vec<_>>()
        };
        let a = draw(5);
        assert_eq!(a, draw(5));
        assert_ne!(a, draw(6));
        let changed = a.iter().filter(|m| **m != valid).count();
        assert!(
            changed > 190,
            "only {changed} of 200 mutations changed the input"
        );
        assert!(a.iter().any(|m| m.len() < valid.len()));
        assert!(a.iter().any(|m| m.len() > valid.len()));
    }

    /// Invariant: the measurement sees an allocation made inside it, and none made before.
    #[test]
    fn the_largest_allocation_is_measured() {
        let early = std::hint::black_box(vec![0u8; 1 << 22]);
        let (len, largest) =
            LargestAllocation::during(|| std::hint::black_box(vec![1u8; 5000]).len());
        assert_eq!((len, largest), (5000, 5000));
        drop(early);
    }

    #[test]
    fn splice_clamps_to_the_end() {
        assert_eq!(splice(b"abcd", 1, 2, b"XYZ"), b"aXYZd");
        assert_eq!(splice(b"abcd", 9, 9, b"!"), b"abcd!");
        assert_eq!(hex(&[0, 0xab]), "00ab");
    }
}
