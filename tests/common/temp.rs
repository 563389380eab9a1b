//! Scratch folders for tests, removed when dropped, panics included.

use std::ops::Deref;
use std::path::{Path, PathBuf};

/// A new empty folder `orthonav-<what>-XXXXXX` under the system's temporary folder.
#[allow(dead_code)] // not every test file needs a whole folder
pub fn temp_dir(what: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("orthonav-{what}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("temporary folder for {what}: {e}"))
}

/// The path `name` inside a new [`temp_dir`] of its own, which goes when this is dropped.
pub struct TempFile {
    path: PathBuf,
    _dir: tempfile::TempDir,
}

/// The path of a file `name` that is removed, with its folder, when the result is dropped.
#[allow(dead_code)] // not every test file needs a single file
pub fn temp_file(what: &str, name: &str) -> TempFile {
    let dir = temp_dir(what);
    TempFile {
        path: dir.path().join(name),
        _dir: dir,
    }
}

impl Deref for TempFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for TempFile {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}
