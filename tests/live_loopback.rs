//! `orthonav live` over loopback against the pymavlink test autopilot (`tests/peers/autopilot.py`)
//! playing the first 30 s of the default flight at 1×: every message orthonav sends decodes with
//! a valid CRC in pymavlink, its fields are the ones the autopilot reads, the positions after the
//! denial are within the bound, and the recording replays to the same `/nav/state` digest; both
//! sides' TIMESYNC exchanges agree with the stream's clock. A second run does the same through
//! every fault the test autopilot can inject, and a GPS jump that resets the estimate twice. The
//! first run's frames carry only their image number and appear 150 ms after their exposure, which
//! comes from ArduPilot's `CAMERA_FEEDBACK` (UNIX time, mapped through `SYSTEM_TIME`): they are
//! fused at their exposures through the reorder window; beside it, the same clip's first 15 s with
//! the frames named by their exposure give the same estimates, byte for byte. The second run's
//! frames carry nothing and take PX4's `CAMERA_TRIGGER` times in order of arrival, through lost
//! triggers and a stalled camera. A third plays the real ArduPilot log 171, imported, with ArduPilot's messages, and
//! compares its figures with `orthonav drift`'s.

use serde_json::Value;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const LOG: &str = "data/default.mcap";
const SECONDS: &str = "30";
const DENY_AT: &str = "20";
/// Horizontal RMS bound after the denial (m): the 3 m. Measured: 1.06 m (ArduPilot run),
/// see docs/results/live.md.
const RMS_BOUND_M: f64 = 3.0;
/// How long after its exposure the test autopilot writes a frame in the first run (s): after the
/// previous frame's fix is fused (frames 0.2 s apart, fused 0.25 s after their exposure: 50 ms
/// after the next one's), so the frame is taken with the filter's estimate after that fusion
/// whatever the scheduling, and within orthonav's default reorder window (0.2 s).
const FRAME_DELAY_S: &str = "0.15";
/// The flight of the run whose frames are named by their exposure, compared with the first 15 s
/// of the run whose frames are matched to their triggers (s).
const NAMED_SECONDS: &str = "15";
/// How far the TIMESYNC offsets may be from the stream's (ms): a clock answered unmapped would be
/// the seconds between the two programs' starts off.
const TIMESYNC_AGREE_MS: f64 = 5.0;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Whether python3 with pymavlink and mcap is there; under CI=true it must be.
fn python_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import pymavlink, mcap"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        let why = "python3 with pymavlink and mcap is needed (pip install pymavlink mcap)";
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("{why}");
        }
        eprintln!("skipped: {why}");
    }
    ok
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

fn origin_arg() -> String {
    let reader = orthonav_replay::LogReader::open(&root().join(LOG)).expect("default log");
    for m in reader.messages() {
        if let Ok(orthonav_replay::LogMessage::Origin(o)) = m {
            let o = o.msg;
            return format!(
                "{},{},{},{}",
                o.lat_deg,
                o.lon_deg,
                o.alt_m,
                o.ground_alt_m.unwrap_or(0.0)
            );
        }
    }
    panic!("the default log has no origin")
}

/// The exposures of the frames in a log (µs, as the test autopilot stamps them), to `until_s`.
fn frame_exposures_us(path: &Path, until_s: f64) -> Vec<i64> {
    let reader = orthonav_replay::LogReader::open(path).expect("a log");
    reader
        .messages()
        .filter_map(|m| match m {
            Ok(orthonav_replay::LogMessage::CameraImage(f)) if f.t.as_secs_f64() <= until_s => {
                Some((f.t.0 as f64 / 1000.0).round() as i64)
            }
            _ => None,
        })
        .collect()
}

/// Every frame of the recording is at the exposure of one of the log's frames (none shifted onto
/// another's trigger), in order; returns how many it holds.
fn frames_at_log_exposures(recording: &Path) -> usize {
    let log: std::collections::BTreeSet<i64> = frame_exposures_us(&root().join(LOG), 1e9)
        .into_iter()
        .collect();
    let rec = frame_exposures_us(recording, 1e9);
    for t in &rec {
        assert!(
            log.contains(t),
            "a recorded frame at {t} µs is at no exposure of the log"
        );
    }
    assert!(
        rec.windows(2).all(|w| w[0] < w[1]),
        "frames in exposure order"
    );
    rec.len()
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

struct Run {
    summary: Value,
    report: Value,
    replay: Value,
    recording: PathBuf,
    /// The replay's `nav.mcap`: the recording's `/nav/state` and `/nav/fix`.
    replayed: PathBuf,
}

fn run_live(
    dir: &Path,
    autopilot: &str,
    seconds: &str,
    live_args: &[&str],
    peer_args: &[&str],
) -> Run {
    let port = free_udp_port();
    let cam = dir.join("cam");
    std::fs::create_dir_all(&cam).unwrap();
    let out = dir.join("out");
    let live = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .args(["live", "--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--camera-dir")
        .arg(&cam)
        .args(["--origin", &origin_arg(), "--gps-denied-after", DENY_AT])
        .args(["--idle-exit", "3", "--autopilot", autopilot])
        .args(live_args)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .spawn()
        .expect("orthonav live");
    let summary_path = dir.join("summary.json");
    let peer = Command::new("python3")
        .current_dir(root())
        .arg("tests/peers/autopilot.py")
        .args([
            "--log",
            LOG,
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
        ])
        .arg("--camera-dir")
        .arg(&cam)
        .args(["--duration", seconds, "--deny-at", DENY_AT])
        .args([
            "--autopilot",
            if autopilot == "ardupilot" {
                "ardupilot"
            } else {
                "px4"
            },
        ])
        .arg("--summary")
        .arg(&summary_path)
        .args(peer_args)
        .status()
        .expect("the test autopilot");
    assert!(peer.success(), "the test autopilot failed");
    let live = live.wait_with_output().expect("orthonav live ends");
    assert!(
        live.status.success(),
        "orthonav live failed: {:?}",
        live.status
    );
    let replay_out = dir.join("replay");
    let replay = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .arg("replay")
        .arg(out.join("inputs.mcap"))
        .args(["--gps-denied-after", DENY_AT, "--json", "--out"])
        .arg(&replay_out)
        .stderr(Stdio::null())
        .output()
        .expect("orthonav replay");
    assert!(replay.status.success());
    Run {
        summary: json(&summary_path),
        report: json(&out.join("report.json")),
        replay: serde_json::from_slice(&replay.stdout).unwrap(),
        recording: out.join("inputs.mcap"),
        replayed: replay_out.join("nav.mcap"),
    }
}

fn check_common(r: &Run, position_msg: &str) {
    let s = &r.summary;
    assert_eq!(s["crc_errors"], 0, "every frame orthonav sent decodes: {s}");
    let positions = s["positions"].as_u64().unwrap();
    // 10 Hz for the ~29 s after initialisation.
    assert!(positions >= 250, "{positions} positions: {s}");
    assert_eq!(s["received"][position_msg].as_u64(), Some(positions));
    assert_eq!(
        s["positions_fields_ok"].as_u64(),
        Some(positions),
        "fields: {}",
        s["fields_bad_examples"]
    );
    assert!(s["received"]["HEARTBEAT"].as_u64().unwrap() >= 25);
    let texts: Vec<&str> = s["status_texts"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| t.as_str())
        .collect();
    assert!(texts.iter().any(|t| t.contains("GPS denied")), "{texts:?}");
    let rms = s["horizontal_rms_m"]
        .as_f64()
        .expect("positions after the denial");
    assert!(rms <= RMS_BOUND_M, "horizontal RMS after denial {rms} m");
    let live_digest = r.report["service"]["output_digest"].as_str().unwrap();
    assert_eq!(
        r.replay["output_digest"].as_str(),
        Some(live_digest),
        "the recording replays to the live run's digest"
    );
    assert_eq!(r.replay["complete"], true);
    let out = &r.report["output"];
    assert!(out["imu_to_position_ms_p99"].as_f64().is_some());
    assert!(
        out["imu_to_position_stages_ms"]["merge_to_ins"]["p99"]
            .as_f64()
            .is_some(),
        "{out}"
    );
    assert!(r.report["clock"]["jitter_ms_p99"].as_f64().is_some());
    // orthonav's requests, answered by the test autopilot: the offset agrees with the stream's.
    let ts = &r.report["clock"]["timesync"];
    assert!(ts["answers"].as_u64().unwrap() >= 20, "{ts}");
    let d = ts["stream_minus_timesync_ms"]
        .as_f64()
        .expect("both offsets");
    assert!(
        d.abs() < TIMESYNC_AGREE_MS,
        "stream − TIMESYNC offset {d} ms: {ts}"
    );
    // The test autopilot's requests, answered by orthonav in the autopilot's clock as it maps it:
    // the autopilot sees its own clock.
    let peer = &s["timesync"];
    assert!(peer["answers"].as_u64().unwrap() >= 20, "{peer}");
    assert!(ts["requests_answered"].as_u64().unwrap() >= 20, "{ts}");
    let o = peer["offset_ms_median"].as_f64().expect("answers");
    assert!(
        o.abs() < TIMESYNC_AGREE_MS,
        "the autopilot's TIMESYNC offset {o} ms: {peer}"
    );
}

/// The nav outputs (`/nav/state`, `/nav/fix`) in order: stamp, whether a state, its JSON.
fn nav_outputs(nav: &Path) -> Vec<(i64, bool, String)> {
    let reader = orthonav_replay::LogReader::open(nav).expect("a nav.mcap");
    reader
        .messages()
        .filter_map(|m| match m.expect("a nav message") {
            orthonav_replay::LogMessage::NavState(s) => {
                Some((s.t.0, true, serde_json::to_string(&s.msg).unwrap()))
            }
            orthonav_replay::LogMessage::NavFix(f) => {
                Some((f.t.0, false, serde_json::to_string(&f.msg).unwrap()))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn ardupilot_loopback_decodes_tracks_and_replays() {
    if !python_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (by_trigger, by_name) = (dir.path().join("trigger"), dir.path().join("name"));
    // The same clip twice, side by side, each written 150 ms after its exposure: frames named by
    // ArduPilot's image number only and timed by CAMERA_FEEDBACK (30 s), and frames named by
    // their exposure (15 s). Each autopilot waits for orthonav's HEARTBEAT, so each run receives
    // the whole clip.
    let (r, named) = std::thread::scope(|s| {
        let named = s.spawn(|| {
            run_live(
                &by_name,
                "ardupilot",
                NAMED_SECONDS,
                &["--frame-times", "name"],
                &[
                    "--frame-names",
                    "time",
                    "--frame-delay",
                    FRAME_DELAY_S,
                    "--wait-link",
                    "30",
                ],
            )
        });
        let r = run_live(
            &by_trigger,
            "ardupilot",
            SECONDS,
            &["--frame-times", "trigger-seq"],
            &[
                "--camera-trigger",
                "--frame-names",
                "seq",
                "--frame-delay",
                FRAME_DELAY_S,
                "--wait-link",
                "30",
            ],
        );
        (r, named.join().expect("the run of named frames"))
    });
    check_common(&r, "GPS_INPUT");
    let link = &r.report["link"];
    assert_eq!(link["sequence_gaps"], 0, "{link}");
    assert_eq!(link["out_of_order"], 0);
    // Every frame written was matched to its CAMERA_FEEDBACK by number, appeared after later IMU
    // samples, and was taken within the reorder window (a 2 % allowance for a stalled machine).
    let cam = &r.report["camera"];
    let n = |v: &Value| v.as_u64().unwrap_or_else(|| panic!("{cam}"));
    let written = n(&r.summary["sent"]["frames"]);
    assert!(written >= 140, "{written} frames written");
    assert_eq!(cam["triggers"]["message"], "CAMERA_FEEDBACK", "{cam}");
    assert_eq!(n(&cam["triggers"]["unmapped"]), 0, "{cam}");
    let matched = n(&cam["triggers"]["matched_by_seq"]);
    assert!(
        matched * 50 >= written * 49,
        "{matched} of {written} matched: {cam}"
    );
    assert!(n(&cam["late"]) * 50 <= written, "{cam}");
    assert!(n(&cam["reordered"]) * 50 >= n(&cam["frames"]) * 49, "{cam}");
    // The recording holds them at their exposures, and replays to the run's digest (checked in
    // check_common): the fixes were fused at the trigger times.
    assert_eq!(
        frames_at_log_exposures(&r.recording) as u64,
        n(&cam["frames"])
    );
    let fused = n(&r.report["service"]["counters"]["fixes_accepted"]);
    assert!(
        fused * 10 >= n(&cam["frames"]) * 7,
        "{fused} fixes fused: {cam}"
    );
    // Trigger-matched or named, the exposures reach the filter alike (the UNIX µs of
    // CAMERA_FEEDBACK less SYSTEM_TIME's UNIX time at boot are the boot µs the names carry), and
    // each frame is consumed between the same two fusions: the estimates of the named run are
    // the first 15 s of the trigger-matched run's, byte for byte. (Frames written at their
    // exposure instead are taken before the previous frame's fusion: 7 mm apart at most,
    // docs/results/live.md.)
    assert_eq!(
        named.replay["output_digest"].as_str(),
        named.report["service"]["output_digest"].as_str(),
        "the named run's recording replays to its digest"
    );
    assert_eq!(named.summary["crc_errors"], 0);
    let named_frames = n(&named.report["camera"]["frames"]);
    assert!(named_frames >= 70, "{}", named.report["camera"]);
    assert_eq!(
        frames_at_log_exposures(&named.recording) as u64,
        named_frames
    );
    let (long, short) = (nav_outputs(&r.replayed), nav_outputs(&named.replayed));
    // Up to the short run's last state: after it, that run's pending fixes are decided at its end.
    let end = short.iter().rev().find(|(_, state, _)| *state);
    let end = end.expect("states in the named run").0;
    let upto = |v: &[(i64, bool, String)]| -> Vec<(i64, bool, String)> {
        v.iter().filter(|(t, _, _)| *t <= end).cloned().collect()
    };
    let (long, short) = (upto(&long), upto(&short));
    assert!(
        short.len() >= 700,
        "{} outputs in the named run",
        short.len()
    );
    let same = long.iter().zip(&short).take_while(|(a, b)| a == b).count();
    assert!(
        same == short.len() && long.len() == short.len(),
        "the named run's outputs are the trigger-matched run's: {same} of {} equal, the first \
         differing at {:?} ns",
        short.len(),
        short.get(same).map(|x| x.0)
    );
    println!("summary {}", r.summary);
    println!("latency/clock {} {}", r.report["output"], r.report["clock"]);
    println!(
        "named run: {} outputs to {end} ns equal the trigger-matched run's",
        short.len()
    );
}

#[test]
fn px4_loopback_survives_every_fault() {
    if !python_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let r = run_live(
        dir.path(),
        "px4",
        SECONDS,
        &["--frame-times", "trigger-order"],
        &[
            "--camera-trigger",
            "--frame-names",
            "plain",
            "--corrupt-every",
            "97",
            "--unknown-every",
            "89",
            "--swap-every",
            "211",
            "--drop-link",
            "24,2",
            "--imu-rate-change-at",
            "26",
            "--camera-stall",
            "8,3",
            "--imu",
            "raw",
            "--gps-jump",
            "8,4,100",
        ],
    );
    check_common(&r, "ODOMETRY");
    // GPS 100 m off from 8 to 12 s: rejected, reset to it, rejected when it comes back, reset
    // back. Each reset is a jump of the estimate: PX4 must see the reset counter move.
    let resets = r.report["service"]["counters"]["gps_resets"]
        .as_u64()
        .unwrap();
    assert!(resets >= 2, "{resets} GPS resets");
    assert!(
        r.summary["reset_counter_max"].as_u64().unwrap() >= resets,
        "reset_counter: {}",
        r.summary
    );
    let texts = r.summary["status_texts"].to_string();
    assert!(texts.contains("position reset to GPS"), "{texts}");
    let s = &r.summary["sent"];
    let link = &r.report["link"];
    let corrupted = s["corrupted"].as_u64().unwrap();
    assert!(corrupted > 50, "{s}");
    // A corrupted frame fails its CRC and is dropped: a sequence gap (the link loses no other).
    assert!(
        link["sequence_gaps"].as_u64().unwrap() >= corrupted * 9 / 10,
        "{link} {s}"
    );
    assert!(link["unknown"].as_u64().unwrap() >= s["unknown"].as_u64().unwrap() * 9 / 10);
    assert!(link["out_of_order"].as_u64().unwrap() > 0, "{link}");
    assert!(link["link_drops"].as_u64().unwrap() >= 1, "{link}");
    assert!(link["longest_silence_s"].as_f64().unwrap() >= 1.9, "{link}");
    assert!(link["imu_rate_changes"].as_u64().unwrap() >= 1, "{link}");
    assert_eq!(link["imu_message"], "RAW_IMU");
    assert!(r.report["camera"]["stalls"].as_u64().unwrap() >= 1);
    // Frames named without a time, matched to CAMERA_TRIGGER in order of arrival: the 15
    // triggers of the stalled camera (8 to 11 s) found no frame, the frames written while the
    // link was down (24 to 26 s) no trigger, and no frame took another's time.
    let trig = &r.report["camera"]["triggers"];
    assert_eq!(trig["message"], "CAMERA_TRIGGER", "{trig}");
    assert!(trig["unmatched_triggers"].as_u64().unwrap() >= 10, "{trig}");
    assert!(trig["unmatched_frames"].as_u64().unwrap() >= 5, "{trig}");
    assert!(trig["matched_in_order"].as_u64().unwrap() >= 100, "{trig}");
    let recorded = frames_at_log_exposures(&r.recording) as u64;
    assert_eq!(recorded, r.report["camera"]["frames"].as_u64().unwrap());
    println!("summary {}", r.summary);
    println!("link {link}");
}

#[test]
fn sigint_ends_the_run_with_its_recording_finished() {
    if !python_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let cam = dir.path().join("cam");
    std::fs::create_dir_all(&cam).unwrap();
    let out = dir.path().join("out");
    let live = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .args(["live", "--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--camera-dir")
        .arg(&cam)
        // GPS denied from the start: already in force when the filter aligns.
        .args(["--origin", &origin_arg(), "--gps-denied-after", "0"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("orthonav live");
    let mut peer = Command::new("python3")
        .current_dir(root())
        .arg("tests/peers/autopilot.py")
        .args([
            "--log",
            LOG,
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
        ])
        .arg("--camera-dir")
        .arg(&cam)
        .args(["--duration", "40", "--drain", "0"])
        .arg("--summary")
        .arg(dir.path().join("summary.json"))
        .stdout(Stdio::null())
        .spawn()
        .expect("the test autopilot");
    // Mid-stream, once the recording has messages.
    let started = std::time::Instant::now();
    while !out.join("inputs.mcap").is_file() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    std::thread::sleep(std::time::Duration::from_secs(8));
    // SAFETY: a signal to the child this test spawned.
    unsafe {
        libc::kill(live.id() as i32, libc::SIGINT);
    }
    let status = live.wait_with_output().expect("orthonav live ends").status;
    let _ = peer.kill();
    let _ = peer.wait();
    assert!(status.success(), "{status:?}");
    let report = json(&out.join("report.json"));
    assert_eq!(report["ended"], "interrupted by a signal");
    assert_eq!(report["service"]["complete"], false);
    let texts = report["output"]["status_texts"].to_string();
    assert!(texts.contains("GPS denied"), "{texts}");
    let replay = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .arg("replay")
        .arg(out.join("inputs.mcap"))
        .args(["--gps-denied-after", "0", "--json", "--out"])
        .arg(dir.path().join("replay"))
        .stderr(Stdio::null())
        .output()
        .expect("orthonav replay");
    assert!(replay.status.success());
    let replay: Value = serde_json::from_slice(&replay.stdout).unwrap();
    assert!(replay["duration_s"].as_f64().unwrap() > 3.0, "{replay}");
    assert_eq!(replay["complete"], true, "the recording was finished");
    assert_eq!(replay["output_digest"], report["service"]["output_digest"]);
}

#[path = "common/shared.rs"]
mod shared;

/// Playback speed of log 171 (its autopilot stamps, not the wall clock, time the filter: the
/// figures do not depend on it).
const LOG171_SPEED: &str = "8";
/// How far the live run's GPS-aided RMS may be from `orthonav drift`'s on the import quantised as
/// the stream quantises it (`scripts/quantise_like_mavlink.py`: RAW_IMU's 1 mG and 1 mrad/s as
/// ArduPilot truncates them, GPS_RAW_INT's 1e-7° and cm/s, SCALED_PRESSURE's float32, whole-µs and
/// ms stamps) (m). What remains between the two is the origin (the first fix against the log's)
/// and aiding taken at the IMU's stamp when its ms stamp trails it: a tenth of the 57 mm the
/// RAW_IMU quanta cost against the import itself (docs/results/live.md), so the test fails if
/// the quanta are not the whole explanation.
const LOG171_AIDED_WITHIN_M: f64 = 0.005;
/// How far the drift medians may be apart, relative: the same tenth of what the quanta move them
/// (1.9 % at 10 s, 5.4 % at 30 s against the import).
const LOG171_DRIFT_WITHIN: f64 = 0.002;
/// How far the GPS-aided RMS of the run over HIGHRES_IMU may be from `orthonav drift`'s on the
/// import itself (m): its float32 values are the floats ArduPilot logs, so what is left are the
/// GPS messages' quanta (0.21 mm, docs/results/live.md) and the origin.
const LOG171_HIGHRES_AIDED_WITHIN_M: f64 = 0.001;
/// How far that run's drift medians may be from the import's, relative.
const LOG171_HIGHRES_DRIFT_WITHIN: f64 = 0.0005;

fn orthonav_json(args: &[&std::ffi::OsStr]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .args(args)
        .stderr(Stdio::null())
        .output()
        .expect("orthonav");
    assert!(out.status.success(), "orthonav {args:?}: {:?}", out.status);
    serde_json::from_slice(&out.stdout).expect("a JSON report")
}

/// A live run of `log` (an import) played by the test autopilot with IMU messages `imu`, GPS
/// aiding throughout (as in `orthonav drift`'s aided run), into `dir`: its report and recording.
fn play_log171(dir: &Path, log: &Path, imu: &str) -> (Value, PathBuf) {
    let port = free_udp_port();
    let out = dir.join("out");
    let live = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .current_dir(root())
        .args(["live", "--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--config")
        .arg(root().join("data/mems_autopilot.toml"))
        .args(["--gps-denied-after", "1000000", "--idle-exit", "3"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .spawn()
        .expect("orthonav live");
    let summary_path = dir.join("summary.json");
    let peer = Command::new("python3")
        .current_dir(root())
        .arg("tests/peers/autopilot.py")
        .arg("--log")
        .arg(log)
        .args(["--connect", &format!("udpout:127.0.0.1:{port}")])
        .args(["--imu", imu, "--autopilot", "ardupilot"])
        .args(["--speed", LOG171_SPEED, "--wait-link", "30"])
        .arg("--summary")
        .arg(&summary_path)
        .stdout(Stdio::null())
        .status()
        .expect("the test autopilot");
    assert!(peer.success(), "the test autopilot failed ({imu})");
    let status = live.wait_with_output().expect("orthonav live ends").status;
    assert!(status.success(), "orthonav live failed ({imu}): {status:?}");
    let report = json(&out.join("report.json"));
    assert_eq!(json(&summary_path)["crc_errors"], 0, "{imu}");
    assert_eq!(report["link"]["out_of_order"], 0, "{}", report["link"]);
    (report, out.join("inputs.mcap"))
}

/// ArduPilot log 171, imported and played live with ArduPilot's messages (RAW_IMU, GPS_RAW_INT,
/// SCALED_PRESSURE): the live run's GPS-aided error is `orthonav drift`'s on its recording exactly,
/// and `orthonav drift`'s on the import quantised as those messages quantise it, within what the
/// quanta do not cover. Beside it the same log played with HIGHRES_IMU (float32, as PX4 streams
/// it and ArduPilot can) gives `orthonav drift`'s figures on the import itself.
#[test]
fn log171_played_live_gives_the_drift_figures() {
    if !python_ready() {
        return;
    }
    let Some(bin) = shared::shared_file("data/logs/ardupilot-copter-log171.bin") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let imported = dir.path().join("log171.mcap");
    orthonav_json(&[
        "import".as_ref(),
        bin.as_os_str(),
        "-o".as_ref(),
        imported.as_os_str(),
        "--json".as_ref(),
    ]);
    // The import quantised as the stream quantises it, beside the live runs.
    let quantised = dir.path().join("log171-quantised.mcap");
    let quantise = Command::new("python3")
        .current_dir(root())
        .arg("scripts/quantise_like_mavlink.py")
        .arg(&imported)
        .arg(&quantised)
        .args(["--imu", "raw", "--stamps", "--baro", "--gps"])
        .stdout(Stdio::null())
        .spawn()
        .expect("the quantiser");
    let (raw_dir, highres_dir) = (dir.path().join("raw"), dir.path().join("highres"));
    let ((report, recording), (highres, highres_recording)) = std::thread::scope(|s| {
        let highres = s.spawn(|| play_log171(&highres_dir, &imported, "highres"));
        let raw = play_log171(&raw_dir, &imported, "raw");
        (raw, highres.join().expect("the HIGHRES_IMU run"))
    });
    assert_eq!(report["link"]["imu_message"], "RAW_IMU");
    assert_eq!(highres["link"]["imu_message"], "HIGHRES_IMU");
    let mems = root().join("data/mems_autopilot.toml");
    let live_aided = report["gps_aided_horizontal_rms_m"]
        .as_f64()
        .expect("GPS aided the live run");
    let drift = |log: &Path, config: Option<&Path>, name: &str| {
        let mut args: Vec<&std::ffi::OsStr> = vec!["drift".as_ref(), log.as_os_str()];
        args.extend(["--deny-for", "30", "--every", "20", "--json"].map(std::ffi::OsStr::new));
        let o = dir.path().join(format!("drift-{name}"));
        args.extend(["--out".as_ref(), o.as_os_str()]);
        if let Some(c) = config {
            args.extend(["--config".as_ref(), c.as_os_str()]);
        }
        orthonav_json(&args)
    };
    // The recording carries no import provenance: the MEMS profile is given, as to the live run.
    let of_recording = drift(&recording, Some(&mems), "recording");
    let quantise = quantise.wait_with_output().expect("the quantiser ends");
    assert!(quantise.status.success(), "the quantiser failed");
    let of_import = drift(&quantised, None, "quantised");
    let aided = |v: &Value| v["aided_horizontal_error_m"]["rms"].as_f64().unwrap();
    println!(
        "log171 live: aided {live_aided:.4} m; drift of the recording {} ; of the quantised import {}",
        of_recording, of_import
    );
    assert!(
        (aided(&of_recording) - live_aided).abs() < 1e-9,
        "drift of the recording {} m, live {live_aided} m",
        aided(&of_recording)
    );
    assert!(
        (aided(&of_import) - live_aided).abs() <= LOG171_AIDED_WITHIN_M,
        "drift of the quantised import {} m, live {live_aided} m",
        aided(&of_import)
    );
    drift_medians_agree(&of_recording, &of_import, LOG171_DRIFT_WITHIN, "");

    // HIGHRES_IMU: against the import as it is.
    let highres_aided = highres["gps_aided_horizontal_rms_m"]
        .as_f64()
        .expect("GPS aided the HIGHRES_IMU run");
    let of_highres = drift(&highres_recording, Some(&mems), "highres");
    let of_unquantised = drift(&imported, None, "import");
    println!(
        "log171 live over HIGHRES_IMU: aided {highres_aided:.6} m; drift of the recording {} ; of the import {}",
        of_highres, of_unquantised
    );
    assert!((aided(&of_highres) - highres_aided).abs() < 1e-9);
    assert!(
        (aided(&of_unquantised) - highres_aided).abs() <= LOG171_HIGHRES_AIDED_WITHIN_M,
        "HIGHRES_IMU: drift of the import {} m, live {highres_aided} m",
        aided(&of_unquantised)
    );
    drift_medians_agree(
        &of_highres,
        &of_unquantised,
        LOG171_HIGHRES_DRIFT_WITHIN,
        "HIGHRES_IMU ",
    );
}

/// Two `orthonav drift` reports over the same windows give the same drift medians, within a
/// fraction of the import's.
fn drift_medians_agree(live: &Value, import: &Value, within: f64, label: &str) {
    assert_eq!(live["windows"], import["windows"]);
    for k in ["horizontal_drift_10s_m", "horizontal_drift_30s_m"] {
        let (a, b) = (
            live[k]["median"].as_f64().unwrap(),
            import[k]["median"].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() <= within * b,
            "{label}{k}: {a} m live, {b} m import"
        );
    }
}
