//! A small zlib (RFC 1950) / deflate (RFC 1951) compressor for the PNG film strips: greedy LZ77
//! over a 32 KiB window with hash chains, coded with deflate's fixed Huffman tables in one
//! block. Rendered frames are mostly flat colour, which LZ77 alone shrinks ~10×; dynamic
//! Huffman tables would add little for the code they need.

/// Window of back-references deflate allows.
const WINDOW: usize = 32 * 1024;
const MIN_MATCH: usize = 3;
const MAX_MATCH: usize = 258;
/// Candidates tried per position: enough for these images, bounded for speed.
const MAX_CHAIN: usize = 32;
const HASH_BITS: u32 = 15;

/// Base length of length codes 257..=285 and their extra bits.
const LENGTH_BASE: [u16; 29] = [
    3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131,
    163, 195, 227, 258,
];
const LENGTH_EXTRA: [u8; 29] = [
    0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
];
/// Base distance of distance codes 0..=29 and their extra bits.
const DIST_BASE: [u16; 30] = [
    1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
    2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
];
const DIST_EXTRA: [u8; 30] = [
    0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13,
    13,
];

/// Bits go out least significant first, as deflate packs them.
struct BitWriter {
    out: Vec<u8>,
    acc: u64,
    bits: u32,
}

impl BitWriter {
    fn bits(&mut self, value: u32, count: u32) {
        self.acc |= u64::from(value) << self.bits;
        self.bits += count;
        while self.bits >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.bits -= 8;
        }
    }

    /// A Huffman code: deflate stores codes most significant bit first.
    fn code(&mut self, code: u32, len: u32) {
        self.bits(code.reverse_bits() >> (32 - len), len);
    }

    fn finish(mut self) -> Vec<u8> {
        if self.bits > 0 {
            self.out.push(self.acc as u8);
        }
        self.out
    }
}

/// The fixed literal/length code of `symbol` (0..=287): (code, length).
fn fixed_literal_code(symbol: u16) -> (u32, u32) {
    let s = u32::from(symbol);
    match symbol {
        0..=143 => (0x30 + s, 8),
        144..=255 => (0x190 + s - 144, 9),
        256..=279 => (s - 256, 7),
        _ => (0xC0 + s - 280, 8),
    }
}

fn write_literal(w: &mut BitWriter, symbol: u16) {
    let (code, len) = fixed_literal_code(symbol);
    w.code(code, len);
}

fn write_match(w: &mut BitWriter, length: usize, distance: usize) {
    let li = LENGTH_BASE.partition_point(|&b| usize::from(b) <= length) - 1;
    write_literal(w, 257 + li as u16);
    w.bits(
        (length - usize::from(LENGTH_BASE[li])) as u32,
        u32::from(LENGTH_EXTRA[li]),
    );
    let di = DIST_BASE.partition_point(|&b| usize::from(b) <= distance) - 1;
    w.code(di as u32, 5);
    w.bits(
        (distance - usize::from(DIST_BASE[di])) as u32,
        u32::from(DIST_EXTRA[di]),
    );
}

fn hash(data: &[u8], at: usize) -> usize {
    let key = u32::from(data[at]) | u32::from(data[at + 1]) << 8 | u32::from(data[at + 2]) << 16;
    (key.wrapping_mul(0x9E37_79B1) >> (32 - HASH_BITS)) as usize
}

const NONE: usize = usize::MAX;

/// Earlier positions by the hash of their first three bytes: `head` the newest of each hash,
/// `prev` (by position mod the window) the one before it.
struct Chains {
    head: Vec<usize>,
    prev: Vec<usize>,
}

impl Chains {
    fn insert(&mut self, data: &[u8], at: usize) {
        if at + MIN_MATCH <= data.len() {
            let h = hash(data, at);
            self.prev[at % WINDOW] = self.head[h];
            self.head[h] = at;
        }
    }
}

/// `data` as one fixed-Huffman deflate block.
pub fn deflate(data: &[u8]) -> Vec<u8> {
    let mut w = BitWriter {
        out: Vec::with_capacity(data.len() / 4),
        acc: 0,
        bits: 0,
    };
    w.bits(1, 1); // BFINAL
    w.bits(1, 2); // BTYPE 01: fixed Huffman codes
    let mut chains = Chains {
        head: vec![NONE; 1 << HASH_BITS],
        prev: vec![NONE; WINDOW],
    };
    let mut at = 0;
    while at < data.len() {
        let (mut best_len, mut best_dist) = (0, 0);
        if at + MIN_MATCH <= data.len() {
            let max_len = MAX_MATCH.min(data.len() - at);
            let mut candidate = chains.head[hash(data, at)];
            let mut chain = 0;
            while candidate != NONE && at - candidate <= WINDOW && chain < MAX_CHAIN {
                let len = data[candidate..]
                    .iter()
                    .zip(&data[at..at + max_len])
                    .take_while(|(a, b)| a == b)
                    .count();
                if len > best_len {
                    (best_len, best_dist) = (len, at - candidate);
                    if len == max_len {
                        break;
                    }
                }
                let next = chains.prev[candidate % WINDOW];
                // A slot reused by a newer position ends the chain.
                if next == NONE || next >= candidate {
                    break;
                }
                candidate = next;
                chain += 1;
            }
        }
        if best_len >= MIN_MATCH {
            write_match(&mut w, best_len, best_dist);
            for p in at..at + best_len {
                chains.insert(data, p);
            }
            at += best_len;
        } else {
            write_literal(&mut w, u16::from(data[at]));
            chains.insert(data, at);
            at += 1;
        }
    }
    write_literal(&mut w, 256); // end of block
    w.finish()
}

/// `data` as a zlib stream: header, one deflate block, Adler-32.
pub fn zlib(data: &[u8]) -> Vec<u8> {
    // CMF 0x78: deflate, 32 KiB window; FLG 0x01 makes the header a multiple of 31.
    let mut out = vec![0x78, 0x01];
    out.extend(deflate(data));
    out.extend(crate::render::adler32(data).to_be_bytes());
    out
}

/// Test support: inflates fixed-Huffman blocks (all [`deflate`] writes), checking every code on
/// the way; panics on anything else.
#[cfg(test)]
pub fn inflate(stream: &[u8]) -> Vec<u8> {
    struct Bits<'a> {
        data: &'a [u8],
        at: usize,
    }
    impl Bits<'_> {
        fn bit(&mut self) -> u32 {
            let b = (self.data[self.at / 8] >> (self.at % 8)) & 1;
            self.at += 1;
            u32::from(b)
        }
        fn bits(&mut self, count: u32) -> u32 {
            (0..count).fold(0, |v, i| v | self.bit() << i)
        }
        /// Huffman codes arrive most significant bit first.
        fn code(&mut self, len: u32) -> u32 {
            (0..len).fold(0, |v, _| v << 1 | self.bit())
        }
        fn literal(&mut self) -> u16 {
            let mut code = self.code(7);
            if code <= 0x17 {
                return 256 + code as u16;
            }
            code = code << 1 | self.bit();
            match code {
                0x30..=0xBF => return (code - 0x30) as u16,
                0xC0..=0xC7 => return (280 + code - 0xC0) as u16,
                _ => {}
            }
            code = code << 1 | self.bit();
            assert!(
                (0x190..=0x1FF).contains(&code),
                "bad literal code {code:#x}"
            );
            (144 + code - 0x190) as u16
        }
    }
    let mut r = Bits {
        data: stream,
        at: 0,
    };
    let mut out: Vec<u8> = Vec::new();
    loop {
        let last = r.bit() == 1;
        match r.bits(2) {
            1 => loop {
                let symbol = r.literal();
                match symbol {
                    0..=255 => out.push(symbol as u8),
                    256 => break,
                    _ => {
                        let li = usize::from(symbol - 257);
                        let length = usize::from(LENGTH_BASE[li])
                            + r.bits(u32::from(LENGTH_EXTRA[li])) as usize;
                        let di = r.code(5) as usize;
                        let distance =
                            usize::from(DIST_BASE[di]) + r.bits(u32::from(DIST_EXTRA[di])) as usize;
                        assert!(distance <= out.len(), "distance beyond the output");
                        for _ in 0..length {
                            out.push(out[out.len() - distance]);
                        }
                    }
                }
            },
            other => panic!("block type {other} is not written here"),
        }
        if last {
            return out;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rng::Rng;

    /// Invariant: whatever the input (empty, random, runs, repeats farther than a match can
    /// reach), inflating the output gives the input back.
    #[test]
    fn round_trips() {
        let mut rng = Rng::new(3);
        let random: Vec<u8> = (0..70_000).map(|_| rng.below(256) as u8).collect();
        let runs: Vec<u8> = (0..100_000).map(|i| ((i / 997) % 7) as u8).collect();
        let mut far = random[..40_000].to_vec();
        far.extend_from_slice(&random[..40_000]);
        let pixels: Vec<u8> = (0..90_000)
            .map(|i| {
                if (i / 300) % 5 == 0 {
                    200
                } else {
                    (i % 3) as u8 * 40
                }
            })
            .collect();
        for (name, data) in [
            ("empty", Vec::new()),
            ("one byte", vec![7]),
            ("two bytes", vec![7, 7]),
            ("random", random),
            ("runs", runs),
            ("far repeats", far),
            ("pixels", pixels),
            ("one long run", vec![9; 1000]),
        ] {
            assert_eq!(inflate(&deflate(&data)), data, "{name}");
        }
    }

    /// Every length 3..=258 and a spread of distances 1..=32768 encode and decode exactly.
    #[test]
    fn every_length_and_distance_code() {
        for length in MIN_MATCH..=MAX_MATCH {
            for distance in [1, 2, 5, 24, 257, 1024, 4097, 24577, WINDOW] {
                let mut w = BitWriter {
                    out: Vec::new(),
                    acc: 0,
                    bits: 0,
                };
                w.bits(1, 1);
                w.bits(1, 2);
                let prefix: Vec<u8> = (0..distance).map(|i| (i * 7 % 251) as u8).collect();
                for &b in &prefix {
                    write_literal(&mut w, u16::from(b));
                }
                write_match(&mut w, length, distance);
                write_literal(&mut w, 256);
                let out = inflate(&w.finish());
                assert_eq!(out.len(), distance + length, "{length} at {distance}");
                for k in 0..length {
                    assert_eq!(out[distance + k], out[k], "{length} at {distance}");
                }
            }
        }
    }

    /// Flat colour, as in a rendered frame, shrinks by far more than 10×.
    #[test]
    fn flat_images_compress() {
        let row: Vec<u8> = std::iter::once(0)
            .chain([230u8, 235, 240].repeat(400))
            .collect();
        let image = row.repeat(300);
        let compressed = zlib(&image);
        assert!(
            compressed.len() * 50 < image.len(),
            "{} of {}",
            compressed.len(),
            image.len()
        );
    }
}
