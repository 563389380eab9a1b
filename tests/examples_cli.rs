//! The evaluation examples' command lines: a misspelt flag, a malformed number or an unknown
//! configuration key stops the run with a usage error (exit 2) instead of a silent default.

#[path = "common/temp.rs"]
mod temp;

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::Mutex;

/// Builds example `name` in this test's profile, once per process, and returns its executable.
fn example(name: &str) -> PathBuf {
    static BUILT: Mutex<Vec<(String, PathBuf)>> = Mutex::new(Vec::new());
    let mut built = BUILT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, exe)) = built.iter().find(|(n, _)| n == name) {
        return exe.clone();
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(env!("CARGO_MANIFEST_DIR")).args([
        "build",
        "--quiet",
        "--message-format=json",
        "--example",
        name,
    ]);
    if !cfg!(debug_assertions) {
        cmd.arg("--release");
    }
    let out = cmd.output().expect("cargo build");
    assert!(
        out.status.success(),
        "cargo build --example {name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let exe = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == name)
        .find_map(|m| m["executable"].as_str().map(PathBuf::from))
        .unwrap_or_else(|| panic!("cargo build named no executable of example {name}"));
    built.push((name.to_string(), exe.clone()));
    exe
}

fn run(name: &str, args: &[&str]) -> Output {
    Command::new(example(name))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

/// Exit 2 with `needle` in the message, and nothing evaluated.
fn assert_usage_error(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.contains(needle), "{needle:?} not in: {stderr}");
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// The arguments every run needs; the maps are only opened once the command line is valid.
const MAPS: [&str; 4] = [
    "--map",
    "data/naip_2018.tif",
    "--frames",
    "data/naip_2020.tif",
];

#[test]
fn vision_eval_rejects_an_unknown_flag() {
    let out = run("vision_eval", &["--no-such-flag"]);
    assert_usage_error(&out, "--no-such-flag");
}

#[test]
fn vision_eval_rejects_a_malformed_number() {
    for (flag, value) in [
        ("--min-peak-z", "4,5"),
        ("--agl", "6OO"),
        ("--n", "1e2"),
        ("--agl", "-600"),
    ] {
        let out = run("vision_eval", &[&MAPS[..], &[flag, value]].concat());
        assert_usage_error(&out, flag);
    }
}

#[test]
fn vision_eval_rejects_a_matcher_not_built_in() {
    let out = run(
        "vision_eval",
        &[&MAPS[..], &["--matchers", "no-such-matcher"]].concat(),
    );
    assert_usage_error(&out, "no-such-matcher");
}

#[test]
fn vision_eval_rejects_an_unknown_locate_config_key() {
    let dir = temp::temp_dir("overlay");
    let toml = dir.path().join("overlay.toml");
    std::fs::write(&toml, "max_peak_ratio = 0.7\nmin_peak_zz = [4.0, 5.0]\n").unwrap();
    let out = run(
        "vision_eval",
        &[&MAPS[..], &["--locate-config", toml.to_str().unwrap()]].concat(),
    );
    assert_usage_error(&out, "min_peak_zz");
}

#[test]
fn vision_eval_applies_the_locate_config_overlay() {
    let dir = temp::temp_dir("overlay");
    let toml = dir.path().join("overlay.toml");
    // No template is textured enough: every frame is refused before matching.
    std::fs::write(&toml, "min_texture = 1e9\n").unwrap();
    let json = dir.path().join("rows.json");
    let args = [
        &MAPS[..],
        &[
            "--n",
            "3",
            "--matchers",
            "go-tiles6",
            "--locate-config",
            toml.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
    ]
    .concat();
    let out = run("vision_eval", &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows[0]["matcher"], "go-tiles6");
    assert_eq!(rows[0]["frames"], 3);
    assert_eq!(rows[0]["refusals_before_match"], 3, "{rows}");
    assert_eq!(rows[0]["accepted"], 0, "{rows}");
}

#[test]
fn trust_curve_rejects_an_unknown_flag_and_a_malformed_bound() {
    let out = run("trust_curve", &["out/trust", "--no-such-flag"]);
    assert_usage_error(&out, "--no-such-flag");
    let out = run("trust_curve", &["out/trust", "--bound", "O.99"]);
    assert_usage_error(&out, "--bound");
}
