//! The `../shared` lookup of the tests: `ORTHONAV_SHARED` names the folder and is never second-
//! guessed, an absent folder is a printed skip, and under `CI=true` it is a failure. Each case
//! runs this test binary again with its own environment.

#[path = "common/shared.rs"]
mod shared;
#[path = "common/temp.rs"]
mod temp;

use std::process::{Command, Output};

const LOG: &str = "data/logs/ardupilot-copter-log171.bin";

/// Prints what the lookup finds; it does its work only as the child of the tests below.
#[test]
fn probe() {
    if std::env::var_os("ORTHONAV_SHARED_PROBE").is_none() {
        return;
    }
    let found = shared::shared_file(LOG);
    println!(
        "probe: {}",
        found.map_or("none".to_string(), |p| p.display().to_string())
    );
}

/// Runs [`probe`] alone in a child with `ORTHONAV_SHARED=shared` and `CI` as given.
fn probe_with(shared: &str, ci: Option<&str>) -> (Output, String) {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "probe", "--nocapture", "--test-threads=1"])
        .env("ORTHONAV_SHARED_PROBE", "1")
        .env("ORTHONAV_SHARED", shared)
        .env_remove("CI");
    if let Some(ci) = ci {
        cmd.env("CI", ci);
    }
    let out = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out, text)
}

#[test]
fn a_missing_shared_folder_is_a_printed_skip() {
    let (out, text) = probe_with("/nonexistent/orthonav-shared", None);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("probe: none"), "{text}");
    assert!(
        text.contains(
            "skipped: no shared data folder /nonexistent/orthonav-shared: set ORTHONAV_SHARED"
        ),
        "{text}"
    );
}

#[test]
fn a_missing_shared_folder_fails_under_ci() {
    let (out, text) = probe_with("/nonexistent/orthonav-shared", Some("true"));
    assert!(!out.status.success(), "{text}");
    assert!(text.contains("no shared data folder"), "{text}");
    assert!(!text.contains("probe: "), "{text}");
}

#[test]
fn orthonav_shared_names_the_folder_and_a_missing_file_is_a_skip() {
    let dir = temp::temp_dir("shared");
    let (out, text) = probe_with(dir.path().to_str().unwrap(), None);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("probe: none"), "{text}");
    assert!(
        text.contains("ardupilot-copter-log171.bin not found"),
        "{text}"
    );
    let file = dir.path().join(LOG);
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    std::fs::write(&file, b"").unwrap();
    let (out, text) = probe_with(dir.path().to_str().unwrap(), None);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains(&format!("probe: {}", file.display())),
        "{text}"
    );
}
