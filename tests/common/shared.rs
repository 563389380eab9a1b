//! Finds `../shared`, the real data (NAIP GeoTIFFs, autopilot logs) kept beside the checkout.
//!
//! `$ORTHONAV_SHARED` names the folder; unset, it is `<workspace root>/../shared`. A test whose
//! data is absent prints why and skips, except under `CI=true`, where the data is always laid out
//! and its absence is a failure.

use std::path::{Path, PathBuf};

/// The workspace root: the nearest folder above the crate whose Cargo.toml declares `[workspace]`.
fn workspace_root() -> PathBuf {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    crate_dir
        .ancestors()
        .find(|d| {
            std::fs::read_to_string(d.join("Cargo.toml"))
                .is_ok_and(|t| t.lines().any(|l| l.trim() == "[workspace]"))
        })
        .unwrap_or(crate_dir)
        .to_path_buf()
}

/// Prints why the test skips, or panics with it under `CI=true`.
fn absent(what: &str) {
    let fix = "set ORTHONAV_SHARED or lay ../shared beside the checkout";
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{what}: {fix} (CI=true, where the shared data must be present)");
    }
    eprintln!("skipped: {what}: {fix}");
}

/// The shared data folder, if there is one.
#[allow(dead_code)] // not every test file needs the folder itself
pub fn shared_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("ORTHONAV_SHARED") {
        // Set but missing counts as absent: a wrong path must not fall back to another copy.
        Some(d) => PathBuf::from(d),
        None => workspace_root().join("../shared"),
    };
    if dir.is_dir() {
        Some(dir)
    } else {
        absent(&format!("no shared data folder {}", dir.display()));
        None
    }
}

/// `rel` inside the shared data folder (e.g. `data/naip/…tif`), if it is there.
#[allow(dead_code)] // not every test file reads a single file
pub fn shared_file(rel: &str) -> Option<PathBuf> {
    let dir = shared_dir()?;
    let path = dir.join(rel);
    if path.is_file() {
        Some(path)
    } else {
        absent(&format!("{} not found", path.display()));
        None
    }
}
