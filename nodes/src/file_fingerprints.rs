//! Content fingerprints of the files nodes read and check (a `load` node's mesh, a texture,
//! a file a node wrote), remembered per file with the metadata it had, so that a long-lived
//! process (`sample watch`, the editor) does not read and hash an unchanged file on every
//! evaluation. At 1M vertices that was a third of a `sample watch` re-run after a threshold
//! change: the mesh file read twice (the watcher's change check and the `load` node's key)
//! and the saved distances file once (is it still what was written?).
//!
//! A remembered fingerprint is used only when the file's length, modification and
//! status-change times and identity (device and inode) are all as they were when it was
//! hashed, and it was hashed at least [`SETTLED`] after its last modification: a file changed
//! again within the same timestamp tick would otherwise keep its stamp (git's rule for
//! "racily clean" entries). A write after that moves the modification time past the old one,
//! and anything else that touches the file (even setting its times back) moves the
//! status-change time.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{LazyLock, Mutex};
use std::time::{Duration, SystemTime};

use sample_engine::{Fingerprint, fingerprint_of};

/// How long after its last modification a file must have been hashed for its fingerprint to
/// be remembered.
pub const SETTLED: Duration = Duration::from_secs(1);

/// What a file's metadata says about its content.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Stamp {
    len: u64,
    modified: Option<SystemTime>,
    /// Status-change time (seconds, nanoseconds) and (device, inode).
    #[cfg(unix)]
    changed: (i64, i64, u64, u64),
}

impl Stamp {
    fn of(path: &Path) -> Option<Self> {
        let meta = std::fs::metadata(path).ok()?;
        #[cfg(unix)]
        let changed = {
            use std::os::unix::fs::MetadataExt;
            (meta.ctime(), meta.ctime_nsec(), meta.dev(), meta.ino())
        };
        Some(Self {
            len: meta.len(),
            modified: meta.modified().ok(),
            #[cfg(unix)]
            changed,
        })
    }

    /// Whether a hash taken at `hashed_at` was taken long enough after the last change.
    fn settled_by(&self, hashed_at: SystemTime) -> bool {
        self.modified
            .and_then(|m| hashed_at.duration_since(m).ok())
            .is_some_and(|d| d >= SETTLED)
    }
}

struct Known {
    stamp: Stamp,
    hashed_at: SystemTime,
    fingerprint: Fingerprint,
}

static KNOWN: LazyLock<Mutex<HashMap<PathBuf, Known>>> = LazyLock::new(Mutex::default);

fn key(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_owned())
}

/// The fingerprint of the file's bytes (`fingerprint_of(&bytes[..])`), with the bytes when
/// they had to be read (`read` reads them; its error is returned as it is). The file is not
/// read when its fingerprint is remembered and its metadata says it has not changed since.
pub fn file_fingerprint_with<E>(
    path: &Path,
    read: impl FnOnce(&Path) -> Result<Vec<u8>, E>,
) -> Result<(Fingerprint, Option<Vec<u8>>), E> {
    let key = key(path);
    let before = Stamp::of(path);
    if let Some(stamp) = before {
        let known = KNOWN.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(k) = known
            .get(&key)
            .filter(|k| k.stamp == stamp && stamp.settled_by(k.hashed_at))
        {
            return Ok((k.fingerprint, None));
        }
    }
    let hashed_at = SystemTime::now();
    let bytes = read(path)?;
    let fingerprint = fingerprint_of(&bytes[..]);
    let mut known = KNOWN.lock().unwrap_or_else(|p| p.into_inner());
    // Remembered only when nothing changed while it was read.
    match before.filter(|&b| Stamp::of(path) == Some(b)) {
        Some(stamp) => {
            known.insert(
                key,
                Known {
                    stamp,
                    hashed_at,
                    fingerprint,
                },
            );
        }
        None => {
            known.remove(&key);
        }
    }
    Ok((fingerprint, Some(bytes)))
}

/// [`file_fingerprint_with`] reading with `std::fs::read`, without the bytes.
pub fn file_fingerprint(path: &Path) -> std::io::Result<Fingerprint> {
    file_fingerprint_with(path, |p| std::fs::read(p)).map(|(f, _)| f)
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;
    use std::fs::File;
    use std::io::Write;
    use std::time::Duration;

    use super::*;

    /// Reads through a counter, so a test sees whether the file was read.
    fn counted(reads: &Cell<usize>) -> impl FnOnce(&Path) -> std::io::Result<Vec<u8>> + '_ {
        |p| {
            reads.set(reads.get() + 1);
            std::fs::read(p)
        }
    }

    fn age(path: &Path, by: Duration) {
        let f = File::options().write(true).open(path).unwrap();
        f.set_modified(SystemTime::now() - by).unwrap();
    }

    #[test]
    fn an_unchanged_settled_file_is_not_read_again_and_any_change_is_seen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.obj");
        std::fs::write(&path, b"v 0 0 0\n").unwrap();
        let reads = Cell::new(0);
        let fp = |reads: &Cell<usize>| file_fingerprint_with(&path, counted(reads)).unwrap().0;
        // Just written: hashed every time until it has settled.
        let first = fp(&reads);
        assert_eq!(fp(&reads), first);
        assert_eq!(reads.get(), 2, "a file modified under a second ago is read each time");
        assert_eq!(first, fingerprint_of(&std::fs::read(&path).unwrap()[..]));
        // Settled: hashed once more, then remembered.
        age(&path, Duration::from_secs(10));
        fp(&reads);
        reads.set(0);
        assert_eq!(fp(&reads), first);
        assert_eq!(reads.get(), 0, "unchanged and settled: not read");
        // The same length written in place, its modification time set back as it was: the
        // status-change time still moves.
        let then = std::fs::metadata(&path).unwrap().modified().unwrap();
        File::options()
            .write(true)
            .open(&path)
            .unwrap()
            .write_all(b"v 1 0 0\n")
            .unwrap();
        File::options()
            .write(true)
            .open(&path)
            .unwrap()
            .set_modified(then)
            .unwrap();
        let second = fp(&reads);
        assert_eq!(reads.get(), 1, "changed: read");
        assert_ne!(second, first);
        // Replaced by a rename (another file at the path).
        age(&path, Duration::from_secs(10));
        fp(&reads);
        let other = dir.path().join("other");
        std::fs::write(&other, b"v 2 0 0\n").unwrap();
        age(&other, Duration::from_secs(10));
        std::fs::rename(&other, &path).unwrap();
        reads.set(0);
        assert_ne!(fp(&reads), second);
        assert_eq!(reads.get(), 1, "another file: read");
    }

    /// The reader's error comes back as it is (not a fingerprint of nothing), and a file
    /// created at the path afterwards is read.
    #[test]
    fn a_missing_file_is_the_readers_error_and_one_created_after_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone.ply");
        assert!(file_fingerprint(&path).is_err());
        std::fs::write(&path, b"ply\n").unwrap();
        assert_eq!(file_fingerprint(&path).unwrap(), fingerprint_of(&b"ply\n"[..]));
    }
}
