//! The service under vision faults on the embedded default flight: wrong fixes injected among
//! the right ones, a camera outage followed by re-acquisition, and a calibration it cannot use.

use nalgebra::Vector3;
mod common;

use common::{default_config, replay_default, replay_log, root};
use orthonav::config::ServiceConfig;
use orthonav::pipeline::ReplayReport;
use orthonav::service::Pacing;
use orthonav_replay::{LogMessage, read_all};
use std::path::Path;

fn replay(config: ServiceConfig, out: Option<&Path>) -> ReplayReport {
    replay_default(config, out, Pacing::Replay, 1.0, None)
}

#[test]
fn thirty_percent_wrong_fixes_are_rejected_and_the_error_stays_near_the_clean_run() {
    let clean = replay(default_config(), None);
    let mut c = default_config();
    c.faults.wrong_fix_fraction = 0.3;
    let faulty = replay(c, None);
    let k = &faulty.counters;
    let rejected = k.wrong_fixes_injected - k.wrong_fixes_fused;
    let ratio = faulty.horizontal_error_m.rms / clean.horizontal_error_m.rms;
    println!(
        "{rejected} of {} wrong fixes rejected; horizontal RMS {:.2} m against {:.2} m clean \
         ({ratio:.2}×)",
        k.wrong_fixes_injected, faulty.horizontal_error_m.rms, clean.horizontal_error_m.rms
    );
    assert!(k.wrong_fixes_injected > 200, "too few injected to judge");
    assert!(
        rejected as f64 >= 0.99 * k.wrong_fixes_injected as f64,
        "only {rejected} of {} wrong fixes rejected",
        k.wrong_fixes_injected
    );
    assert!(ratio <= 1.5, "RMS {ratio:.2}× the clean run's");
}

#[test]
fn after_a_60_s_camera_outage_the_matcher_reacquires_within_10_s_and_the_error_recovers() {
    let (start_s, len_s) = (100.0, 60.0);
    let back_s = start_s + len_s;
    let tmp = common::temp::temp_dir("outage");
    let out = tmp.path().join("out");
    let mut c = default_config();
    c.faults.camera_outage_start_s = Some(start_s);
    c.faults.camera_outage_s = len_s;
    replay(c, Some(&out));
    let (nav, _) = read_all(&out.join("nav.mcap")).expect("nav.mcap");
    let (log, _) = read_all(&root().join("data/default.mcap")).expect("default log");
    let first_fix_s = nav
        .iter()
        .filter_map(|m| match m {
            LogMessage::NavFix(f) if f.msg.fused => Some(f.msg.exposure.as_secs_f64()),
            _ => None,
        })
        .find(|&t| t >= back_s)
        .expect("no fix fused after the outage");
    // Horizontal error against the truth (50 Hz), carried to the estimate's stamp by its velocity.
    let truth: std::collections::BTreeMap<i64, (Vector3<f64>, Vector3<f64>)> = log
        .iter()
        .filter_map(|m| match m {
            LogMessage::Truth(t) => Some((
                t.t.0,
                (
                    Vector3::from(t.msg.pos_ned_m),
                    Vector3::from(t.msg.vel_ned_m_s),
                ),
            )),
            _ => None,
        })
        .collect();
    let errors: Vec<(f64, f64)> = nav
        .iter()
        .filter_map(|m| match m {
            LogMessage::NavState(s) => truth.range(..=s.t.0).next_back().map(|(t, (p, v))| {
                let dt_s = (s.t.0 - t) as f64 * 1e-9;
                let e = Vector3::from(s.msg.pos_ned_m) - (p + v * dt_s);
                (s.t.as_secs_f64(), e.x.hypot(e.y))
            }),
            _ => None,
        })
        .collect();
    let worst_in_outage = errors
        .iter()
        .filter(|(t, _)| (start_s..back_s).contains(t))
        .map(|e| e.1)
        .fold(0.0, f64::max);
    let recovered_s = errors
        .iter()
        .filter(|(t, _)| *t >= back_s)
        .find(|(_, e)| *e < 10.0)
        .map(|e| e.0)
        .expect("never back under 10 m");
    let worst_after = errors
        .iter()
        .filter(|(t, _)| *t >= back_s + 30.0)
        .map(|e| e.1)
        .fold(0.0, f64::max);
    println!(
        "outage {start_s}–{back_s} s: worst error in it {worst_in_outage:.1} m; first fix fused \
         at {first_fix_s:.2} s; under 10 m at {recovered_s:.2} s; worst from {} s on \
         {worst_after:.1} m",
        back_s + 30.0
    );
    assert!(errors.len() > 1000, "only {} epochs compared", errors.len());
    assert!(first_fix_s - back_s <= 10.0, "first fix at {first_fix_s} s");
    assert!(
        recovered_s - back_s <= 30.0,
        "under 10 m only at {recovered_s} s"
    );
    assert!(
        worst_after < 10.0,
        "error {worst_after:.1} m after recovery"
    );
}

#[test]
fn a_calibration_with_an_impossible_vignetting_skips_the_frames_and_the_run_completes() {
    let (log, _) = read_all(&root().join("data/default.mcap")).expect("default log");
    let path = common::temp::temp_file("bad-cal", "bad-cal.mcap");
    let mut w = orthonav_replay::LogWriter::create(&path).expect("temporary log");
    let mut calibrations = 0;
    for mut m in log.into_iter().filter(|m| m.t().as_secs_f64() <= 80.0) {
        if let LogMessage::CameraCalibration(c) = &mut m {
            c.msg.vignetting = 1.5;
            calibrations += 1;
        }
        w.write(&m).expect("write");
    }
    w.finish().expect("finish");
    assert!(calibrations > 0, "the default log has no calibration");
    let r = replay_log(&path, default_config(), None, Pacing::Replay, 1.0, None);
    let k = &r.counters;
    println!(
        "{} frames skipped, {} matched, {} fixes accepted",
        k.frames_skipped, k.frames, k.fixes_accepted
    );
    assert!(r.complete);
    assert_eq!((k.frames, k.fixes_accepted), (0, 0));
    assert!(
        k.frames_skipped >= 390,
        "{} frames skipped",
        k.frames_skipped
    );
}
