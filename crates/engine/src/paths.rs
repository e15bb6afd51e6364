//! The one place paths are spelled for comparison: cache keys, the refusal of a graph that
//! writes a file it reads, and `sample watch`'s list of watched files all use these, so that
//! `graphs/a.obj`, `./graphs/a.obj`, `x/../graphs/a.obj` and an absolute path are one file.

use std::path::{Component, Path, PathBuf};

/// The spelling keys use: the canonical path when the file exists (symbolic links resolved),
/// else [`canonical_folder`] (an output not written yet).
pub fn canonical(p: &Path) -> PathBuf {
    p.canonicalize().unwrap_or_else(|_| canonical_folder(p))
}

/// The path with its folder canonicalized and its own name kept as written (a symbolic link
/// stays the link: what a file watcher reports for the folder it watches), else the absolute
/// path with `.` and `..` resolved by hand.
pub fn canonical_folder(p: &Path) -> PathBuf {
    let absolute = std::path::absolute(p).unwrap_or_else(|_| p.to_owned());
    if let (Some(dir), Some(name)) = (absolute.parent(), absolute.file_name())
        && let Ok(c) = dir.canonicalize()
    {
        return c.join(name);
    }
    let mut out = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}
