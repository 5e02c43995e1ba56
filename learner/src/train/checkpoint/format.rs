//! The file: a standard safetensors file, written and read by the `safetensors` crate (the one
//! candle reads with), whose metadata holds the [`checksum`] of its tensors under
//! [`CHECKSUM_KEY`]. The crate orders the tensors widest element first and pads the header to
//! 8 bytes, so every tensor's data is aligned to its element size and readers that map the file
//! can use it in place.

use super::checksum::checksum;
use safetensors::tensor::{Metadata, TensorView};
use safetensors::{Dtype, SafeTensorError, SafeTensors};
use std::collections::{BTreeMap, HashMap};

/// The metadata key of the checksum.
pub(super) const CHECKSUM_KEY: &str = "checksum.sha256";

/// The tensor in which versions before this one kept an FNV-1a-64 checksum; its files load
/// unverified.
pub(super) const OLD_CHECKSUM: &str = "checksum.fnv1a64";

/// One tensor to write: its raw little-endian bytes, as safetensors stores them.
#[derive(Debug, Clone)]
pub(super) struct Blob {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl Blob {
    pub fn bytes(name: &str, bytes: &[u8]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::U8,
            shape: vec![bytes.len()],
            data: bytes.to_vec(),
        }
    }

    pub fn f64s(name: &str, values: &[f64]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::F64,
            shape: vec![values.len()],
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn i64s(name: &str, values: &[i64]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::I64,
            shape: vec![values.len()],
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn f32s(name: &str, shape: &[usize], values: &[f32]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::F32,
            shape: shape.to_vec(),
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

/// The checksum of `tensors` by name (a `BTreeMap` iterates in ascending name order).
fn checksum_of(tensors: &BTreeMap<&str, (Dtype, &[usize], &[u8])>) -> String {
    checksum(
        tensors
            .iter()
            .map(|(&name, &(dtype, shape, data))| (name, dtype, shape, data)),
    )
}

/// The safetensors file of `blobs`, their checksum in its metadata.
pub(super) fn encode(blobs: &[Blob]) -> Result<Vec<u8>, String> {
    let by_name: BTreeMap<&str, (Dtype, &[usize], &[u8])> = blobs
        .iter()
        .map(|b| {
            (
                b.name.as_str(),
                (b.dtype, b.shape.as_slice(), b.data.as_slice()),
            )
        })
        .collect();
    let metadata = HashMap::from([(CHECKSUM_KEY.to_owned(), checksum_of(&by_name))]);
    let views = blobs
        .iter()
        .map(|b| {
            TensorView::new(b.dtype, b.shape.clone(), &b.data)
                .map(|view| (b.name.as_str(), view))
                .map_err(|e| format!("{}: {e}", b.name))
        })
        .collect::<Result<Vec<_>, String>>()?;
    safetensors::serialize(views, Some(metadata)).map_err(|e| e.to_string())
}

/// A tensor as the file stores it.
#[derive(Debug)]
pub(super) struct Stored<'a> {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: &'a [u8],
}

/// A checkpoint file as read: its tensors by name, and whether its checksum could be verified.
#[derive(Debug)]
pub(super) struct Decoded<'a> {
    pub tensors: BTreeMap<String, Stored<'a>>,
    pub checksum: Verified,
}

/// What the checksum says of a file's tensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Verified {
    /// It matches them.
    Match,
    /// It does not: the file was damaged after it was written.
    Mismatch,
    /// The file has none: written before checksums existed.
    Absent,
    /// The file has metadata without a checksum: no version wrote that (those before checksums
    /// wrote no metadata at all), so the file was damaged, the checksum's key for one.
    Missing,
    /// The file has [`OLD_CHECKSUM`], which this version no longer verifies.
    Outdated,
}

/// Every tensor of the safetensors file `file`, read once by the crate (which checks the header
/// against the file's length), and its checksum's verdict. [`OLD_CHECKSUM`] is left out.
pub(super) fn decode(file: &[u8]) -> Result<Decoded<'_>, String> {
    let (header_len, metadata): (usize, Metadata) =
        SafeTensors::read_metadata(file).map_err(|e| match e {
            SafeTensorError::HeaderTooSmall
            | SafeTensorError::InvalidHeaderLength
            | SafeTensorError::MetadataIncompleteBuffer => {
                format!("its length does not match its header, as a truncated file's would ({e})")
            }
            e => e.to_string(),
        })?;
    let body = &file[8 + header_len..];
    let mut tensors = BTreeMap::new();
    for (name, info) in metadata.tensors() {
        let (start, end) = info.data_offsets;
        let data = body
            .get(start..end)
            .ok_or_else(|| format!("{name} lies outside the file"))?;
        let stored = Stored {
            dtype: info.dtype,
            shape: info.shape.clone(),
            data,
        };
        tensors.insert(name, stored);
    }
    let outdated = tensors.remove(OLD_CHECKSUM).is_some();
    let expected = metadata.metadata().as_ref().map(|m| m.get(CHECKSUM_KEY));
    let checksum = match expected {
        None if outdated => Verified::Outdated,
        None => Verified::Absent,
        Some(None) => Verified::Missing,
        Some(Some(expected)) => {
            let by_name = tensors
                .iter()
                .map(|(name, t)| (name.as_str(), (t.dtype, t.shape.as_slice(), t.data)))
                .collect();
            if checksum_of(&by_name) == *expected {
                Verified::Match
            } else {
                Verified::Mismatch
            }
        }
    };
    Ok(Decoded { tensors, checksum })
}
