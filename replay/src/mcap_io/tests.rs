use super::*;
use crate::messages::*;
use crate::schema_check::check_json;
use orthonav_filter::TimeNs;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Compare two message lists, reporting only the first difference (the lists are long).
fn same(a: &[LogMessage], b: &[LogMessage]) -> Result<(), String> {
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        return Err(format!("first difference at {i}: {:?} vs {:?}", a[i], b[i]));
    }
    if a.len() != b.len() {
        return Err(format!("lengths {} vs {}", a.len(), b.len()));
    }
    Ok(())
}

/// A scratch file in a folder of its own, removed with the folder when dropped.
struct Scratch {
    path: PathBuf,
    _dir: tempfile::TempDir,
}

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.path
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.path
    }
}

fn tmp(name: &str) -> Scratch {
    let dir = tempfile::Builder::new()
        .prefix("orthonav-mcap-")
        .tempdir()
        .unwrap();
    Scratch {
        path: dir.path().join(name),
        _dir: dir,
    }
}

/// One message of every type, with awkward values (negative zero, tiny, large).
fn one_of_each(t0: i64) -> Vec<LogMessage> {
    let t = |k: i64| TimeNs(t0 + k * 1_000_003);
    vec![
        LogMessage::Origin(Stamped::new(
            t(0),
            LogOrigin {
                lat_deg: 47.03,
                lon_deg: -99.19,
                alt_m: 1100.5,
                ground_alt_m: Some(500.25),
            },
        )),
        LogMessage::CameraCalibration(Stamped::new(
            t(1),
            CameraCalibration {
                width: 360,
                height: 288,
                fx: 472.8,
                fy: 518.1,
                cx: 179.5,
                cy: 143.5,
                distortion: vec![-0.01, 0.002],
                mount_body_from_camera: wire::nadir_mount_quat(),
                vignetting: 0.2,
                gamma: 0.9,
            },
        )),
        LogMessage::Imu(Stamped::new(
            t(2),
            ImuSample {
                gyro_rad_s: [1e-7, -0.0, 0.123_456_789_012_345_67],
                accel_m_s2: [0.1, -0.2, -9.806_65],
            },
        )),
        LogMessage::Baro(Stamped::new(
            t(3),
            BaroSample {
                pressure_alt_m: 1101.25,
            },
        )),
        LogMessage::Gps(Stamped::new(
            t(4),
            GpsFix {
                lat_deg: 47.031_234_567_89,
                lon_deg: -99.191_234_567_89,
                alt_m: 1100.0,
                sigma_horizontal_m: 1.5,
                sigma_vertical_m: 3.0,
                vel_ned_m_s: Some([25.0, -1.0, 0.1]),
            },
        )),
        LogMessage::Gps(Stamped::new(
            t(5),
            GpsFix {
                lat_deg: 47.0,
                lon_deg: -99.0,
                alt_m: 1.0,
                sigma_horizontal_m: 0.3,
                sigma_vertical_m: 0.7,
                vel_ned_m_s: None,
            },
        )),
        LogMessage::Truth(Stamped::new(
            t(6),
            TruthPose {
                lat_deg: 47.0,
                lon_deg: -99.2,
                alt_m: 1100.0,
                pos_ned_m: [1.0, 2.0, -600.0],
                vel_ned_m_s: [25.0, 0.0, 0.0],
                q_ned_body: [0.5, 0.5, -0.5, 0.5],
            },
        )),
        LogMessage::CameraImage(Stamped::new(
            t(7),
            CameraFrame {
                format: ImageFormat::Jpeg,
                width: 360,
                height: 288,
                data: (0..=255u8).cycle().take(1000).collect(),
            },
        )),
        LogMessage::CameraImage(Stamped::new(
            t(8),
            CameraFrame {
                format: ImageFormat::Mono8,
                width: 4,
                height: 3,
                data: (0..12u8).collect(),
            },
        )),
        LogMessage::NavState(Stamped::new(
            t(9),
            NavState {
                lat_deg: 47.0,
                lon_deg: -99.2,
                alt_m: 1100.0,
                pos_ned_m: [1.0, 2.0, 3.0],
                vel_ned_m_s: [4.0, 5.0, 6.0],
                q_ned_body: [1.0, 0.0, 0.0, 0.0],
                accel_bias_m_s2: [1e-3, -2e-3, 3e-3],
                sigma_pos_ned_m: [1.0, 1.0, 2.0],
                sigma_vel_ned_m_s: [0.1, 0.1, 0.2],
                sigma_att_rad: [1e-3, 1e-3, 5e-3],
            },
        )),
        LogMessage::NavLocation(Stamped::new(
            t(10),
            GpsFix {
                lat_deg: 47.0,
                lon_deg: -99.2,
                alt_m: 1100.0,
                sigma_horizontal_m: 2.0,
                sigma_vertical_m: 4.0,
                vel_ned_m_s: None,
            },
        )),
        LogMessage::NavFix(Stamped::new(
            t(11),
            FixEvent {
                exposure: t(10),
                matched: true,
                fused: false,
                reason: Some("outside the gate".into()),
                north_east_m: Some([10.0, -20.0]),
                sigma_north_east_m: Some([3.0, 3.0]),
                innovation_m: Some([12.0, 1.0]),
                test_ratio: Some(2.5),
                score: Some(0.41),
            },
        )),
        LogMessage::Other {
            topic: "/custom".into(),
            schema_name: String::new(),
            t: t(12),
            data: br#"{"x":1}"#.to_vec(),
        },
    ]
}

#[test]
fn every_message_type_round_trips_exactly() {
    let path = tmp("roundtrip.mcap");
    let msgs = one_of_each(1_000_000_000);
    let mut w = LogWriter::create(&path).unwrap();
    for m in &msgs {
        w.write(m).unwrap();
    }
    let stats = w.finish().unwrap();
    assert_eq!(stats.messages, msgs.len() as u64);
    let reader = LogReader::open(&path).unwrap();
    assert!(reader.has_summary());
    let (back, stop) = read_all(&path).unwrap();
    assert_eq!(stop, None);
    assert_eq!(back, msgs);
}

#[test]
fn messages_written_out_of_order_come_back_in_log_time_order_with_stable_ties() {
    let path = tmp("order.mcap");
    // Small chunks so that the order spans several chunks with overlapping time ranges.
    let mut w = LogWriter::create_with(
        &path,
        WriterOptions {
            chunk_size_bytes: 512,
            zstd_level: 3,
        },
    )
    .unwrap();
    let mut written = Vec::new();
    for i in 0..400i64 {
        // A scrambled but deterministic order, with many equal stamps.
        let t = TimeNs(((i * 7919) % 101) * 1000);
        let m = LogMessage::Baro(Stamped::new(
            t,
            BaroSample {
                pressure_alt_m: i as f64,
            },
        ));
        w.write(&m).unwrap();
        written.push(m);
    }
    w.finish().unwrap();
    let mut expected = written.clone();
    expected.sort_by_key(|m| m.t()); // stable: ties keep write order
    let (back, stop) = read_all(&path).unwrap();
    assert_eq!(stop, None);
    same(&back, &expected).expect("indexed read");

    // The same through the scanning path (summary stripped).
    let bytes = std::fs::read(&path).unwrap();
    let r = LogReader::from_bytes(&path, bytes[..bytes.len() - 30].to_vec()).unwrap();
    assert!(!r.has_summary());
    let scanned: Vec<_> = r.messages().map(|m| m.unwrap()).collect();
    same(&scanned, &expected).expect("scanned read");
}

#[test]
fn a_frame_written_where_it_was_consumed_reads_back_there_stamped_at_its_exposure() {
    let path = tmp("late_frame.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    let imu = |ms: i64| {
        LogMessage::Imu(Stamped::new(
            TimeNs(ms * 1_000_000),
            ImuSample {
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, 0.0, -9.8],
            },
        ))
    };
    let frame = |ms: i64| {
        LogMessage::CameraImage(Stamped::new(
            TimeNs(ms * 1_000_000),
            CameraFrame {
                format: ImageFormat::Png,
                width: 2,
                height: 1,
                data: vec![1, 2, 3],
            },
        ))
    };
    // Exposed at 3 ms, consumed after the IMU sample at 10 ms: written at 10 ms.
    w.write(&imu(5)).unwrap();
    w.write(&imu(10)).unwrap();
    w.write_at(&frame(3), TimeNs(10_000_000)).unwrap();
    w.write(&imu(15)).unwrap();
    // A log time before the stamp is not allowed to move a message earlier.
    w.write_at(&frame(20), TimeNs(0)).unwrap();
    w.finish().unwrap();
    let (back, stop) = read_all(&path).unwrap();
    assert_eq!(stop, None);
    assert_eq!(back, vec![imu(5), imu(10), frame(3), imu(15), frame(20)]);
}

#[test]
fn a_log_cut_inside_a_chunk_yields_every_complete_message_before_the_cut() {
    let path = tmp("cut.mcap");
    // Default 1 MiB chunks: several zstd blocks (128 KiB) per chunk, so a cut chunk has a
    // readable prefix.
    let mut w = LogWriter::create(&path).unwrap();
    let n = 30_000;
    let mut written = Vec::new();
    for i in 0..n {
        let m = LogMessage::Imu(Stamped::new(
            TimeNs(i * 5_000_000),
            ImuSample {
                gyro_rad_s: [i as f64 * 1e-6, 0.0, 0.0],
                accel_m_s2: [0.0, 0.0, -9.8 + (i % 17) as f64 * 1e-3],
            },
        ));
        w.write(&m).unwrap();
        written.push(m);
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let full = bytes.len();
    // Cut in the middle of the chunk that holds the middle of the file, and at other places.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mid_chunk = summary
        .chunk_indexes
        .iter()
        .find(|c| c.chunk_start_offset + c.chunk_length > full as u64 / 2)
        .unwrap();
    let in_chunk = (mid_chunk.chunk_start_offset + mid_chunk.chunk_length / 2) as usize;
    let mut best_partial = 0usize;
    // Only the summary damaged: every message is still there, and the data section is whole.
    let r = LogReader::from_bytes(&path, bytes[..full - 1].to_vec()).unwrap();
    assert!(!r.has_summary());
    let mut it = r.messages();
    assert_eq!(it.by_ref().count(), written.len());
    assert_eq!(it.stop(), None);
    for cut in [full / 8, in_chunk, full * 3 / 4 + 7] {
        let r = LogReader::from_bytes(&path, bytes[..cut].to_vec()).unwrap();
        let mut it = r.messages();
        let got: Vec<_> = it.by_ref().map(|m| m.unwrap()).collect();
        let stop = it.stop().cloned().expect("a cut must be reported");
        assert!(stop.offset as usize <= cut, "stop {stop} beyond cut {cut}");
        assert!(!got.is_empty(), "cut at {cut}: nothing read");
        if let Err(e) = same(&got, &written[..got.len().min(written.len())]) {
            panic!("cut at {cut}: not a prefix ({stop}): {e}");
        }
        best_partial = best_partial.max(got.len());
        if cut == in_chunk {
            // Messages of the cut chunk's readable prefix are returned too, not only whole chunks.
            assert_eq!(stop.offset, mid_chunk.chunk_start_offset, "{stop}");
            let whole_chunks_before = written
                .iter()
                .filter(|m| (m.t().as_nanos() as u64) < mid_chunk.message_start_time)
                .count();
            assert!(
                got.len() > whole_chunks_before,
                "cut at {cut}: {} messages, {} in whole chunks ({stop})",
                got.len(),
                whole_chunks_before
            );
        }
    }
    assert!(best_partial > n as usize / 2);
    // Garbage and tiny files never panic.
    assert!(LogReader::from_bytes(&path, b"not mcap".to_vec()).is_err());
    for cut in [8usize, 9, 20, 100, 1000] {
        let r = LogReader::from_bytes(&path, bytes[..cut].to_vec()).unwrap();
        let mut it = r.messages();
        let _ = it.by_ref().count();
        assert!(it.stop().is_some());
    }
}

#[test]
fn a_writer_dropped_on_an_error_path_leaves_a_finished_indexed_log() {
    let path = tmp("dropped.mcap");
    let run = || -> Result<(), String> {
        let mut w = LogWriter::create(&path).map_err(|e| e.to_string())?;
        for m in one_of_each(0) {
            w.write(&m).map_err(|e| e.to_string())?;
        }
        Err("the producer failed".into())
    };
    assert!(run().is_err());
    let r = LogReader::open(&path).unwrap();
    assert!(r.has_summary(), "summary written on drop");
    let (msgs, stop) = read_all(&path).unwrap();
    assert_eq!(stop, None);
    assert_eq!(msgs.len(), one_of_each(0).len());
}

#[test]
fn bad_messages_are_refused_not_written() {
    let path = tmp("bad.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    let nan = LogMessage::Baro(Stamped::new(
        TimeNs(1),
        BaroSample {
            pressure_alt_m: f64::NAN,
        },
    ));
    assert!(matches!(w.write(&nan), Err(LogError::Encode { .. })));
    let neg = LogMessage::Baro(Stamped::new(
        TimeNs(-1),
        BaroSample {
            pressure_alt_m: 1.0,
        },
    ));
    assert!(matches!(w.write(&neg), Err(LogError::Encode { .. })));
    w.finish().unwrap();
    assert!(read_all(&path).unwrap().0.is_empty());
}

#[test]
fn written_json_validates_against_the_embedded_schemas() {
    let mut checked = 0;
    for m in one_of_each(123_456_789_000) {
        if matches!(m, LogMessage::Other { .. }) {
            continue;
        }
        let schema = schema_text(m.schema_name()).expect("embedded schema");
        let body = m.to_json().unwrap();
        let errors = check_json(schema, &body);
        assert!(
            errors.is_empty(),
            "{} ({}): {errors:?}",
            m.topic(),
            m.schema_name()
        );
        checked += 1;
    }
    assert_eq!(checked, 12);
    // The schemas carry the Foxglove titles the viewer keys on.
    for name in [
        schema_names::LOCATION_FIX,
        schema_names::COMPRESSED_IMAGE,
        schema_names::RAW_IMAGE,
        schema_names::CAMERA_CALIBRATION,
    ] {
        let v: serde_json::Value = serde_json::from_str(schema_text(name).unwrap()).unwrap();
        assert_eq!(v["title"], name);
    }
}

/// A small finished log of several chunks (every message type), built once for the proptest.
fn small_indexed_log() -> &'static [u8] {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| {
        let path = tmp("small-indexed.mcap");
        let mut w = LogWriter::create_with(
            &path,
            WriterOptions {
                chunk_size_bytes: 700,
                zstd_level: 3,
            },
        )
        .unwrap();
        for k in 0..4 {
            for m in one_of_each(k * 50_000_000) {
                w.write(&m).unwrap();
            }
        }
        w.finish().unwrap();
        std::fs::read(&path).unwrap()
    })
}

/// Reads everything a reader offers, as the replay and `orthonav info` do.
fn drain(bytes: Vec<u8>) {
    if let Ok(r) = LogReader::from_bytes(Path::new("prop.mcap"), bytes) {
        let _ = (r.has_topic(topics::CAMERA_IMAGE), r.message_count());
        let mut it = r.messages();
        let mut last = None;
        for m in it.by_ref().flatten() {
            // An image's stamp is its exposure, which may precede its log time (a late frame).
            if matches!(m, LogMessage::CameraImage(_)) {
                continue;
            }
            assert!(last.is_none_or(|t| t <= m.t()), "out of log-time order");
            last = Some(m.t());
        }
        let _ = it.stop().map(|s| s.to_string());
    }
}

use proptest::prelude::*;
use std::path::Path;

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, .. ProptestConfig::default() })]

    /// The CI stand-in of the `mcap_log` fuzz target: arbitrary bytes after the magic, and the
    /// small indexed log cut and with bytes changed anywhere (records, chunk indexes, summary,
    /// footer) are read without a panic, in log-time order.
    #[test]
    fn arbitrary_and_damaged_logs_never_panic(
        tail in proptest::collection::vec(any::<u8>(), 0..1024),
        cut in 0usize..1 << 16,
        flips in proptest::collection::vec((0usize..1 << 16, 1u8..=255), 0..6),
    ) {
        let mut garbage = b"\x89MCAP0\r\n".to_vec();
        garbage.extend_from_slice(&tail);
        drain(garbage);
        let mut log = small_indexed_log().to_vec();
        for (at, x) in flips {
            let n = log.len();
            log[at % n] ^= x;
        }
        drain(log.clone());
        log.truncate(cut % (log.len() + 1));
        drain(log);
    }
}

/// A record with a string length far beyond the record (here a schema name of 4026531840 bytes
/// in a 20-byte record) is a stop with a reason, not an allocation of the declared size.
#[test]
fn a_string_length_beyond_its_record_stops_the_scan_without_allocating_it() {
    let record = |opcode: u8, body: &[u8]| {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    };
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.extend(record(mcap::records::op::HEADER, &[0; 8]));
    let mut schema = 1u16.to_le_bytes().to_vec();
    schema.extend_from_slice(&0xF000_0000u32.to_le_bytes());
    schema.extend_from_slice(b"orthonav.ImuSample");
    bytes.extend(record(mcap::records::op::SCHEMA, &schema));
    bytes.extend(record(mcap::records::op::DATA_END, &[0; 4]));
    let r = LogReader::from_bytes(Path::new("long-string.mcap"), bytes).unwrap();
    let mut it = r.messages();
    assert_eq!(it.by_ref().count(), 0);
    let stop = it.stop().expect("the bad record stops the scan");
    assert!(stop.reason.contains("length field"), "{stop}");

    // The input the fuzz target found (the same fault inside a damaged simulated log).
    let found =
        include_bytes!("../../../fuzz/corpus/mcap_log/regression-oom-schema-name-length.mcap");
    drain(found.to_vec());
}

#[test]
fn a_calibration_without_vignetting_reads_as_none() {
    // A plain foxglove.CameraCalibration, as other tools write it: no mount, no vignetting.
    let json = br#"{"timestamp":{"sec":0,"nsec":1},"frame_id":"camera","width":360,"height":288,
        "K":[472.8,0,180,0,518.1,144,0,0,1]}"#;
    let m = wire::decode(
        topics::CAMERA_CALIBRATION,
        "foxglove.CameraCalibration",
        TimeNs(1),
        json,
    )
    .unwrap();
    let LogMessage::CameraCalibration(c) = m else {
        panic!("decoded as {m:?}");
    };
    assert_eq!((c.msg.vignetting, c.msg.gamma), (0.0, 1.0));
    assert_eq!(c.msg.mount_body_from_camera, wire::nadir_mount_quat());
}

#[test]
fn a_metadata_record_is_read_back_from_the_summary_and_by_scanning() {
    let path = tmp("metadata.mcap");
    let entries: BTreeMap<String, String> = [("nav_map", "maps/2018.tif"), ("description", "ü")]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let mut w = LogWriter::create(&path).unwrap();
    w.write_metadata(SCENARIO_METADATA, entries.clone())
        .unwrap();
    for m in one_of_each(1_000_000_000) {
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
    let r = LogReader::open(&path).unwrap();
    assert!(r.has_summary());
    assert_eq!(
        r.metadata(SCENARIO_METADATA).unwrap(),
        Some(entries.clone())
    );
    assert_eq!(r.metadata("another").unwrap(), None);
    // Summary cut off: the record is found by scanning the data section.
    let bytes = std::fs::read(&path).unwrap();
    let cut = LogReader::from_bytes(&path, bytes[..bytes.len() - 30].to_vec()).unwrap();
    assert!(!cut.has_summary());
    assert_eq!(cut.metadata(SCENARIO_METADATA).unwrap(), Some(entries));
    // A log without the record has none.
    let plain = tmp("no_metadata.mcap");
    let mut w = LogWriter::create(&plain).unwrap();
    w.write(&one_of_each(0)[0]).unwrap();
    w.finish().unwrap();
    let r = LogReader::open(&plain).unwrap();
    assert_eq!(r.metadata(SCENARIO_METADATA).unwrap(), None);
}

#[test]
fn a_metadata_index_that_points_elsewhere_is_an_error_not_a_panic() {
    let path = tmp("metadata_bad.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    w.write_metadata("m", BTreeMap::from([("k".to_string(), "v".to_string())]))
        .unwrap();
    w.write(&one_of_each(0)[0]).unwrap();
    w.finish().unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    // Overwrite the metadata record's opcode (right after the 8-byte magic and the header
    // record) with a message opcode: the index now points at something else.
    let header_len = 9 + u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    let at = 8 + header_len;
    assert_eq!(bytes[at], mcap::records::op::METADATA);
    bytes[at] = mcap::records::op::MESSAGE;
    std::fs::write(&path, bytes).unwrap();
    let r = LogReader::open(&path).unwrap();
    assert!(r.has_summary());
    let err = r.metadata("m").unwrap_err().to_string();
    assert!(err.contains("metadata record \"m\""), "{err}");
}

#[test]
fn a_metadata_map_with_a_key_and_no_value_is_skipped_not_read_past_its_end() {
    // Magic, a header record, then a metadata record whose map holds a key and no value,
    // followed by a length the crate would reserve 4 GiB for (found by the mcap_log fuzz target).
    let mut log = Vec::from(&b"\x89MCAP0\r\n"[..]);
    let record = |op: u8, body: &[u8], out: &mut Vec<u8>| {
        out.push(op);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
    };
    let mut header = Vec::new();
    for s in ["", "test"] {
        header.extend_from_slice(&(s.len() as u32).to_le_bytes());
        header.extend_from_slice(s.as_bytes());
    }
    record(mcap::records::op::HEADER, &header, &mut log);
    let mut meta = Vec::new();
    meta.extend_from_slice(&1u32.to_le_bytes());
    meta.extend_from_slice(b"m");
    meta.extend_from_slice(&5u32.to_le_bytes()); // the map: 5 bytes, one string
    meta.extend_from_slice(&1u32.to_le_bytes());
    meta.extend_from_slice(b"k");
    meta.extend_from_slice(&u32::MAX.to_le_bytes());
    let refused = super::lengths::check(mcap::records::op::METADATA, &meta).unwrap_err();
    assert!(refused.contains("key without a value"), "{refused}");
    record(mcap::records::op::METADATA, &meta, &mut log);
    let r = LogReader::from_bytes(Path::new("odd_map.mcap"), log).unwrap();
    assert_eq!(r.metadata("m").unwrap(), None);
}
