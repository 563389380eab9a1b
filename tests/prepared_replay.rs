//! The default flight replayed on a map read by window gives the same output digest before and
//! after `orthonav map prepare`: a run reads the prepared level beside the map, and what it
//! reads is what it would have computed.

mod cli;

use cli::{orthonav, root, scratch};

fn replay(config: &std::path::Path, out: &std::path::Path) -> (serde_json::Value, String) {
    let run = orthonav(&[
        "replay",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    (report, err)
}

#[test]
fn a_prepared_map_replays_to_the_unprepared_digest() {
    let dir = scratch("prepared_replay", "replay");
    std::fs::copy(root().join("data/naip_2018.tif"), dir.join("map.tif")).unwrap();
    // 8 MB: the map (29 MB held whole) is read by window, each search region built from level
    // blocks.
    let config = dir.join("config.toml");
    std::fs::write(
        &config,
        "[vision]\nmap = \"map.tif\"\nmap_cache_mb = 8\n\n[output]\nplots = false\n",
    )
    .unwrap();
    let (before, err) = replay(&config, &dir.join("before"));
    assert!(!err.contains("prepared levels"), "{err}");
    let fused = before["fixes"]["accepted"].as_u64().unwrap();
    assert!(fused > 500, "only {fused} fixes fused: {before}");

    let map = dir.join("map.tif");
    let prep = orthonav(&[
        "map",
        "prepare",
        map.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--agl-m",
        "600",
    ]);
    assert!(
        prep.status.success(),
        "{}",
        String::from_utf8_lossy(&prep.stderr)
    );
    let (after, err) = replay(&config, &dir.join("after"));
    assert!(err.contains("prepared levels of factors [1]"), "{err}");
    assert!(!err.contains("not prepared"), "{err}");
    assert_eq!(after["output_digest"], before["output_digest"]);
    assert_eq!(after["fixes"], before["fixes"]);
}
