//! The default replay (`orthonav replay` on the embedded flight and map) against its golden file,
//! `tests/golden/default_replay.json`: the output digest and every figure of the report (errors,
//! the INS-only baseline, fix counts, NEES) must be exactly those recorded, so that a change of
//! the navigation output is always a decision, never an accident. Wall time is not compared.
//!
//! When a change of the output is meant, regenerate the file and commit it with the change:
//!
//! ```text
//! ORTHONAV_BLESS=1 cargo test --release --test golden_replay
//! ```

#[path = "common/temp.rs"]
mod temp;

use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

/// The report's fields that are compared: deterministic for a given code, log and configuration.
const COMPARED: [&str; 10] = [
    "output_digest",
    "complete",
    "duration_s",
    "gps_denied_after_s",
    "reference",
    "horizontal_error_m",
    "vertical_error_m",
    "ins_only",
    "fixes",
    "nees",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn golden_path() -> PathBuf {
    root().join("tests/golden/default_replay.json")
}

/// The compared fields of `report`; a field the report lacks is `null`.
fn compared(report: &Value) -> Value {
    let fields: Map<String, Value> = COMPARED
        .iter()
        .map(|k| (k.to_string(), report.get(k).cloned().unwrap_or(Value::Null)))
        .collect();
    Value::Object(fields)
}

/// Every leaf of `v` by its dotted path (`fixes.accepted`, `nees.horizontal.mean`, …).
fn leaves(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Object(m) if !m.is_empty() => {
            for (k, x) in m {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaves(&path, x, out);
            }
        }
        _ => {
            out.insert(prefix.to_string(), v.clone());
        }
    }
}

/// One line per differing leaf: `path: golden X, now Y`.
fn differences(golden: &Value, now: &Value) -> Vec<String> {
    let (mut g, mut n) = (BTreeMap::new(), BTreeMap::new());
    leaves("", golden, &mut g);
    leaves("", now, &mut n);
    let keys: std::collections::BTreeSet<&String> = g.keys().chain(n.keys()).collect();
    let show = |v: Option<&Value>| v.map_or("(absent)".to_string(), Value::to_string);
    keys.into_iter()
        .filter(|k| g.get(*k) != n.get(*k))
        .map(|k| format!("  {k}: golden {}, now {}", show(g.get(k)), show(n.get(k))))
        .collect()
}

#[test]
fn default_replay_matches_the_golden_file() {
    let tmp = temp::temp_dir("golden-replay");
    let out = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .args(["replay", "--json", "--out"])
        .arg(tmp.path())
        .current_dir(root())
        .output()
        .expect("run orthonav replay");
    assert!(
        out.status.success(),
        "orthonav replay failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("the report is JSON");
    let now = compared(&report);
    let path = golden_path();
    if std::env::var("ORTHONAV_BLESS").is_ok_and(|v| v == "1") {
        let text = serde_json::to_string_pretty(&now).unwrap() + "\n";
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        eprintln!("blessed {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; create it with ORTHONAV_BLESS=1 cargo test --release --test golden_replay",
            path.display()
        )
    });
    let golden: Value = serde_json::from_str(&text).expect("the golden file is JSON");
    let diff = differences(&golden, &now);
    assert!(
        diff.is_empty(),
        "the default replay differs from {} in {} field(s):\n{}\nIf the change is meant: \
         ORTHONAV_BLESS=1 cargo test --release --test golden_replay",
        path.display(),
        diff.len(),
        diff.join("\n")
    );
}

#[test]
fn a_changed_figure_is_named_in_the_difference() {
    let golden =
        serde_json::json!({"output_digest": "ab", "fixes": {"accepted": 899, "frames": 999}});
    let now = serde_json::json!({"output_digest": "ab", "fixes": {"accepted": 900, "frames": 999}, "new": 1.5});
    assert_eq!(
        differences(&golden, &now),
        [
            "  fixes.accepted: golden 899, now 900",
            "  new: golden (absent), now 1.5"
        ]
    );
    assert!(differences(&golden, &golden).is_empty());
}
