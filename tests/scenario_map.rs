//! A simulated log is replayed against the navigation map its scenario names, not silently
//! against the default one: `orthonav simulate` records the scenario's `nav_map` in the log,
//! `orthonav replay` uses it unless the configuration names a map, and refuses (exit 2) when the
//! named map is not there.

mod cli;

use cli::{orthonav, root};
use std::path::{Path, PathBuf};
use std::process::Output;

fn scratch(name: &str) -> PathBuf {
    cli::scratch("scenario_map", name)
}

fn ok(out: &Output) -> String {
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A 6 s version of the default scenario in `dir`, flying over `camera_map` for `nav_map`
/// (paths as written into the scenario, relative to `dir`), simulated into `dir/log.mcap`.
fn simulate(dir: &Path, camera_map: &str, nav_map: &str) -> String {
    let text = std::fs::read_to_string(root().join("data/default.toml")).unwrap();
    let text: String = text
        .lines()
        .map(|l| {
            if l.starts_with("duration_s") {
                "duration_s = 6.0".to_string()
            } else if l.starts_with("camera_map") {
                format!("camera_map = {camera_map:?}")
            } else if l.starts_with("nav_map") {
                format!("nav_map = {nav_map:?}")
            } else {
                l.to_string()
            }
        })
        .map(|l| l + "\n")
        .collect();
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, text).unwrap();
    let log = dir.join("log.mcap").display().to_string();
    ok(&orthonav(&[
        "simulate",
        &scenario.display().to_string(),
        "-o",
        &log,
    ]));
    log
}

fn report(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("report JSON: {e}: {stdout}"))
}

#[test]
fn the_replay_matches_against_the_scenarios_map_and_the_configuration_overrides_it() {
    let d = scratch("named");
    let data = root().join("data");
    // The scenario in a folder of its own: its maps are found relative to it.
    let maps = d.join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    for f in ["naip_2018.tif", "naip_2020.tif"] {
        std::fs::copy(data.join(f), maps.join(f)).unwrap();
    }
    let log = simulate(&d, "maps/naip_2018.tif", "maps/naip_2020.tif");
    let info = ok(&orthonav(&["info", &log]));
    assert!(
        info.contains("nav_map: maps/naip_2020.tif"),
        "info does not state the map: {info}"
    );
    let out = d.join("out").display().to_string();
    let r = report(&ok(&orthonav(&["replay", &log, "--json", "--out", &out])));
    let used = r["nav_map"].as_str().expect("nav_map in the report");
    assert_eq!(
        Path::new(used),
        maps.join("naip_2020.tif").canonicalize().unwrap(),
        "the scenario's map"
    );
    // `[vision] map` of the configuration wins.
    let cfg = d.join("cfg.toml");
    std::fs::write(
        &cfg,
        format!(
            "[vision]\nmap = {:?}\n",
            data.join("naip_2018.tif").display().to_string()
        ),
    )
    .unwrap();
    let cfg = cfg.display().to_string();
    let r = report(&ok(&orthonav(&[
        "replay", &log, "--json", "--out", &out, "--config", &cfg,
    ])));
    assert!(
        r["nav_map"]
            .as_str()
            .is_some_and(|p| p.ends_with("data/naip_2018.tif")),
        "the configured map: {}",
        r["nav_map"]
    );
}

#[test]
fn a_log_whose_scenario_map_is_missing_is_refused_naming_both() {
    let d = scratch("missing");
    let camera = root().join("data/naip_2020.tif").display().to_string();
    let log = simulate(&d, &camera, "gone.tif");
    let out = d.join("out").display().to_string();
    let o = orthonav(&["replay", &log, "--out", &out]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for needle in ["log.mcap", "gone.tif", "[vision] map"] {
        assert!(
            err.contains(needle),
            "stderr does not mention {needle:?}: {err}"
        );
    }
}
