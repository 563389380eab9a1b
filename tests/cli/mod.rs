//! Running the `orthonav` binary from the integration tests, in a scratch folder of their own.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// An empty folder `target/test-output/<group>/<name>`.
pub fn scratch(group: &str, name: &str) -> PathBuf {
    let d = root().join("target/test-output").join(group).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `orthonav ARGS` from the repository root.
pub fn orthonav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}
