//! What `orthonav replay` writes, checked from outside: a summary whose parts add up, a
//! `nav.mcap` that names its log, and a `/nav/location` that carries the estimate's own variances.

#[path = "common/temp.rs"]
mod temp;

use orthonav::config::ServiceConfig;
use orthonav_replay::mcap_io::{LogMessage, LogReader, topics};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Seconds of the default flight replayed: past the GPS-aided start, so that fixes are fused.
const SPAN_S: f64 = 30.0;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `orthonav replay` over the first [`SPAN_S`] of the default flight; its stdout.
fn replay(out: &Path) -> String {
    let run = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .args(["replay", "--duration", &SPAN_S.to_string(), "--out"])
        .arg(out)
        .output()
        .expect("run orthonav replay");
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "replay failed: {}\n{stdout}\n{}",
        run.status,
        String::from_utf8_lossy(&run.stderr)
    );
    stdout
}

/// The summary's `fixes` line: its total and its named parts.
fn fixes_line(stdout: &str) -> (u64, Vec<(u64, String)>) {
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("fixes"))
        .unwrap_or_else(|| panic!("no fixes line in\n{stdout}"));
    let (total, parts) = line
        .split_once(':')
        .unwrap_or_else(|| panic!("fixes line without parts: {line:?}"));
    let total = total
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no total in {line:?}"));
    let parts = parts
        .split(", ")
        .map(|p| {
            let (n, what) = p.trim().split_once(' ').expect("count and name");
            let n = n
                .parse()
                .unwrap_or_else(|_| panic!("part {p:?} of {line:?} starts with no count"));
            (n, what.to_string())
        })
        .collect();
    (total, parts)
}

/// Camera frames of the log within the replayed span.
fn frames_in_span(log: &Path) -> u64 {
    let reader = LogReader::open(log).expect("open the log");
    let raw: Vec<_> = reader.raw_messages().collect();
    let t0 = raw.iter().map(|m| m.log_time).min().expect("messages");
    let end = t0 + orthonav_filter::TimeNs::from_secs_f64(SPAN_S);
    raw.iter()
        .filter(|m| &*m.topic == topics::CAMERA_IMAGE && m.log_time <= end)
        .count() as u64
}

fn sha256_hex(path: &Path) -> String {
    let bytes = std::fs::read(path).expect("read the log");
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn replay_outputs_add_up_name_their_log_and_carry_the_estimates_variances() {
    let dir = temp::temp_dir("replay-outputs");
    let stdout = replay(dir.path());
    let log = root().join("data/default.mcap");

    // The summary's parts add up to the frames the log holds in the span, and to the report's.
    let (total, parts) = fixes_line(&stdout);
    let names: Vec<&str> = parts.iter().map(|(_, w)| w.as_str()).collect();
    for want in [
        "fused",
        "refused",
        "rejected",
        "late",
        "skipped",
        "undecided",
    ] {
        assert!(
            names.iter().any(|n| n.starts_with(want)),
            "no {want:?} part in {names:?}"
        );
    }
    let sum: u64 = parts.iter().map(|(n, _)| n).sum();
    assert_eq!(sum, total, "the parts {parts:?} do not add up to {total}");
    assert_eq!(
        total,
        frames_in_span(&log),
        "frames read vs frames in the log"
    );
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("report.json")).expect("report.json"),
    )
    .expect("report.json parses");
    let f = &report["fixes"];
    let n = |k: &str| {
        f[k].as_u64()
            .unwrap_or_else(|| panic!("fixes.{k} missing in {f}"))
    };
    assert_eq!(n("frames_read"), total);
    assert_eq!(
        n("accepted")
            + n("refused_by_matcher")
            + n("rejected_by_gate")
            + n("dropped_late")
            + n("skipped")
            + n("undecided_at_end"),
        total
    );
    assert_eq!(
        n("rejected"),
        n("refused_by_matcher") + n("rejected_by_gate")
    );
    assert_eq!(n("frames"), total - n("skipped"));
    assert!(n("accepted") > 0, "no fix fused in {SPAN_S} s: {f}");

    for png in ["error_vs_time.png", "error_ins_only.png", "track.png"] {
        assert!(dir.path().join(png).is_file(), "no {png}");
    }

    // nav.mcap says which log, configuration, map and version it came from.
    let nav = LogReader::open(&dir.path().join("nav.mcap")).expect("open nav.mcap");
    let meta: BTreeMap<String, String> = nav
        .metadata("orthonav.replay")
        .expect("read the metadata")
        .expect("an orthonav.replay record");
    let get = |k: &str| {
        meta.get(k)
            .unwrap_or_else(|| panic!("no {k:?} in {meta:?}"))
            .as_str()
    };
    assert!(get("log").ends_with("default.mcap"), "log {}", get("log"));
    assert_eq!(get("log_sha256"), sha256_hex(&log));
    let len = std::fs::metadata(&log).expect("log size").len();
    assert_eq!(get("log_bytes"), len.to_string());
    assert_eq!(get("orthonav_version"), env!("CARGO_PKG_VERSION"));
    assert!(
        get("nav_map").ends_with(".tif"),
        "nav_map {}",
        get("nav_map")
    );
    assert_eq!(get("replayed_s"), SPAN_S.to_string());
    assert_eq!(get("config_format"), "toml");
    let cfg: ServiceConfig = toml::from_str(get("config")).expect("the config reads back");
    assert!(cfg.vision.enabled);

    // /nav/location's covariance: σE², σN², σD² (ENU) of the /nav/state at the same stamp.
    let mut sigmas = BTreeMap::new();
    let mut locations = Vec::new();
    for raw in nav.raw_messages() {
        if &*raw.topic == topics::NAV_STATE {
            let Ok(LogMessage::NavState(s)) = LogMessage::decode(&raw) else {
                panic!("undecodable /nav/state at {}", raw.log_time);
            };
            sigmas.insert(raw.log_time, s.msg.sigma_pos_ned_m);
        } else if &*raw.topic == topics::NAV_LOCATION {
            let v: serde_json::Value = serde_json::from_slice(&raw.data).expect("location JSON");
            locations.push((raw.log_time, v));
        }
    }
    assert!(!locations.is_empty(), "no /nav/location");
    assert_eq!(locations.len(), sigmas.len(), "one location per state");
    for (t, v) in &locations {
        let [sn, se, sd] = sigmas[t];
        let c: Vec<f64> = v["position_covariance"]
            .as_array()
            .expect("position_covariance")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        let want = [se * se, 0.0, 0.0, 0.0, sn * sn, 0.0, 0.0, 0.0, sd * sd];
        assert_eq!(c, want, "covariance at {t} vs σ NED {:?}", [sn, se, sd]);
        assert_eq!(v["position_covariance_type"], 2, "DIAGONAL_KNOWN at {t}");
    }
    // Whenever north and east differ, the two horizontal entries do too.
    assert!(
        sigmas.values().any(|[sn, se, _]| sn != se),
        "σN = σE throughout: the test shows nothing"
    );
}
