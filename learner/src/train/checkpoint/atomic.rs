//! Writing a file atomically: to a temporary file beside it, fsync, rename, fsync the directory,
//! so a crash mid-write never leaves a corrupt file under the final name.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Why an atomic write failed, and so what the final path holds.
#[derive(Debug)]
pub(super) enum Failure {
    /// Before the rename: the path holds what it held (the temporary file is removed).
    Unchanged(std::io::Error),
    /// After the rename: the new file is in place, but may not survive a power loss.
    NotDurable(std::io::Error),
}

/// The temporary file `replace` writes `path`'s bytes to first.
fn temporary(path: &Path) -> PathBuf {
    path.with_extension("safetensors.tmp")
}

/// Replaces `path` by `bytes` atomically. Whatever goes wrong before the rename, `path` keeps
/// what it held.
pub(super) fn replace(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    let tmp = temporary(path);
    if let Err(e) = write_synced(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path)) {
        // The partial file is of no use, and may be what filled the disk. If it cannot be
        // removed either, the write's error is still the one to report.
        let _ = std::fs::remove_file(&tmp);
        return Err(Failure::Unchanged(e));
    }
    // Persist the rename itself. A bare file name's parent is "", which is the working directory.
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(Failure::NotDurable)
}

/// Writes `bytes` to `path` and waits until they are on disk.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}
