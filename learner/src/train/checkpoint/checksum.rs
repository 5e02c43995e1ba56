//! The checksum a checkpoint carries of its tensors, so that damage after the write (a flipped
//! byte in the optimizer state, which nothing else would notice) is refused at load instead of
//! silently poisoning the resumed run: SHA-256 over every tensor's name, dtype, shape and bytes.

use safetensors::Dtype;
use sha2::{Digest, Sha256};

/// The checksum of tensors given as (name, dtype, shape, data), in ascending name order, as 64
/// lowercase hex digits: the SHA-256 of, per tensor, the name, the dtype's name (as safetensors
/// spells it), the shape and the data, each preceded by its length (the shape by its rank, then
/// each dimension) as a little-endian u64, so that moving bytes from one field (or tensor) to
/// the next changes the checksum.
pub(super) fn checksum<'a>(
    tensors: impl IntoIterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> String {
    let mut hash = Sha256::new();
    for (name, dtype, shape, data) in tensors {
        let dtype = dtype.to_string();
        write_len(&mut hash, name.len());
        hash.update(name.as_bytes());
        write_len(&mut hash, dtype.len());
        hash.update(dtype.as_bytes());
        write_len(&mut hash, shape.len());
        for &dim in shape {
            write_len(&mut hash, dim);
        }
        write_len(&mut hash, data.len());
        hash.update(data);
    }
    hash.finalize()
        .iter()
        .map(|byte| format!("{byte:02x}"))
        .collect()
}

fn write_len(hash: &mut Sha256, len: usize) {
    hash.update((len as u64).to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the checksum is SHA-256 (the digest of no tensor is SHA-256's of no bytes).
    #[test]
    fn no_tensor_is_the_sha256_of_nothing() {
        assert_eq!(
            checksum([]),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    /// Invariant: the checksum changes with any tensor's name, dtype, shape or bytes, and when
    /// bytes move from one tensor to the next.
    #[test]
    fn checksum_covers_names_dtypes_shapes_and_bytes() {
        type Tensors<'a> = [(&'a str, Dtype, &'a [usize], &'a [u8]); 2];
        let base: Tensors = [("a", Dtype::U8, &[2], b"ab"), ("b", Dtype::U8, &[1], b"c")];
        let variants: [Tensors; 5] = [
            [("A", Dtype::U8, &[2], b"ab"), base[1]],
            [("a", Dtype::I8, &[2], b"ab"), base[1]],
            [("a", Dtype::U8, &[2, 1], b"ab"), base[1]],
            [("a", Dtype::U8, &[2], b"ac"), base[1]],
            [("a", Dtype::U8, &[1], b"a"), ("b", Dtype::U8, &[2], b"bc")],
        ];
        let mut sums: Vec<String> = variants.into_iter().map(checksum).collect();
        sums.push(checksum(base));
        sums.sort();
        sums.dedup();
        assert_eq!(sums.len(), 6, "two variants collide");
    }
}
