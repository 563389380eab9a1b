//! Simulator properties: kinematic self-consistency of its IMU with its truth, and determinism.

#[path = "../../tests/common/temp.rs"]
mod temp;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_replay::{LogMessage, Scenario, Stamped, TruthPose, read_all, simulate};
use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data")
}

fn tmp(name: &str) -> temp::TempFile {
    temp::temp_file("sim", name)
}

/// The default scenario's flight, without camera and map (centre pinned near the map's).
fn default_flight_without_camera() -> Scenario {
    let mut s = Scenario::from_toml_file(&data_dir().join("default.toml")).unwrap();
    s.camera.enabled = false;
    s.flight.center_lat_deg = Some(47.02);
    s.flight.center_lon_deg = Some(-99.155);
    s
}

/// Simulates `s` into a temporary log `name`: its messages, the local frame of its origin and
/// its truth samples.
fn simulate_flight(
    s: &Scenario,
    name: &str,
) -> (Vec<LogMessage>, LocalFrame, Vec<Stamped<TruthPose>>) {
    let out = tmp(name);
    simulate(s, &data_dir(), &out, &mut |_| {}).unwrap();
    let (msgs, stop) = read_all(&out).unwrap();
    assert!(stop.is_none());
    let origin = msgs
        .iter()
        .find_map(|m| match m {
            LogMessage::Origin(o) => Some(o.msg),
            _ => None,
        })
        .unwrap();
    let frame = LocalFrame::new(Geodetic::from_degrees(
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    ));
    let truth = msgs
        .iter()
        .filter_map(|m| match m {
            LogMessage::Truth(t) => Some(t.clone()),
            _ => None,
        })
        .collect();
    (msgs, frame, truth)
}

fn exp_so3(v: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::from_scaled_axis(*v).into_inner()
}

fn c_of(q: [f64; 4]) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        .to_rotation_matrix()
        .into_inner()
}

#[test]
fn noise_free_imu_integrates_back_to_the_truth_over_the_default_flight() {
    let s = default_flight_without_camera().noise_free();
    assert!(s.duration_s >= 180.0);
    let (msgs, frame, truth) = simulate_flight(&s, "consistency.mcap");
    let omega = frame.earth_rate_ned();
    let t0 = &truth[0];
    // Reference strapdown integrator at the IMU rate, second order: attitude by the rotation
    // vector of each sample (Earth rate removed), velocity with the mid-interval attitude,
    // gravity and Coriolis at the predicted midpoint, position by the trapezoid.
    let mut c = c_of(t0.msg.q_ned_body);
    let mut v = Vector3::from(t0.msg.vel_ned_m_s);
    let mut r = Vector3::from(t0.msg.pos_ned_m);
    let mut t_prev = t0.t;
    let mut ti = 1;
    let mut max_err: f64 = 0.0;
    let mut final_err = (0.0, 0.0, 0.0);
    for m in &msgs {
        let LogMessage::Imu(imu) = m else { continue };
        let dt = (imu.t - t_prev).as_secs_f64();
        t_prev = imu.t;
        let w = Vector3::from(imu.msg.gyro_rad_s);
        let f = Vector3::from(imu.msg.accel_m_s2);
        let c_mid = exp_so3(&(-omega * dt / 2.0)) * c * exp_so3(&(w * dt / 2.0));
        let f_n = c_mid * f;
        let r_mid = r + v * dt / 2.0;
        let g = frame.gravity_ned(&r_mid);
        let v_half = v + (f_n + g - 2.0 * omega.cross(&v)) * dt / 2.0;
        let v_new = v + (f_n + g - 2.0 * omega.cross(&v_half)) * dt;
        r += (v + v_new) * dt / 2.0;
        v = v_new;
        c = exp_so3(&(-omega * dt)) * c * exp_so3(&(w * dt));
        while ti < truth.len() && truth[ti].t <= imu.t {
            if truth[ti].t == imu.t {
                let e = (r - Vector3::from(truth[ti].msg.pos_ned_m)).norm();
                max_err = max_err.max(e);
                let ev = (v - Vector3::from(truth[ti].msg.vel_ned_m_s)).norm();
                let ca = c_of(truth[ti].msg.q_ned_body);
                let d = ca.transpose() * c;
                // Small-angle attitude error from the skew part (robust to rounding).
                let ea = Vector3::new(
                    d[(2, 1)] - d[(1, 2)],
                    d[(0, 2)] - d[(2, 0)],
                    d[(1, 0)] - d[(0, 1)],
                )
                .norm()
                    / 2.0;
                final_err = (e, ev, ea);
            }
            ti += 1;
        }
    }
    let t_end = t_prev.as_secs_f64();
    assert!(t_end >= 180.0, "flight only {t_end} s");
    assert!(
        max_err < 0.05,
        "position error max {max_err:.4} m over {t_end:.0} s (final: {:.4} m, {:.5} m/s, {:.2e} rad)",
        final_err.0,
        final_err.1,
        final_err.2
    );
    println!(
        "kinematic consistency over {t_end:.0} s: max position error {max_err:.4} m; final \
         {:.4} m, {:.5} m/s, {:.2e} rad",
        final_err.0, final_err.1, final_err.2
    );
}

#[test]
fn same_scenario_and_seed_give_identical_bytes_and_another_seed_does_not() {
    let mut s = default_flight_without_camera();
    s.duration_s = 20.0;
    let (a, b, c) = (tmp("det_a.mcap"), tmp("det_b.mcap"), tmp("det_c.mcap"));
    simulate(&s, &data_dir(), &a, &mut |_| {}).unwrap();
    simulate(&s, &data_dir(), &b, &mut |_| {}).unwrap();
    s.seed += 1;
    simulate(&s, &data_dir(), &c, &mut |_| {}).unwrap();
    let (ba, bb, bc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert!(
        ba == bb,
        "two runs differ ({} vs {} bytes)",
        ba.len(),
        bb.len()
    );
    assert!(ba != bc, "the seed changes nothing");
}

#[test]
fn noisy_imu_has_the_configured_white_noise() {
    // 60 s at 200 Hz; gyro white noise 0.3 °/√h → σ per 5 ms sample = 0.3·π/180/60/√0.005.
    let mut s = default_flight_without_camera();
    s.duration_s = 60.0;
    s.imu.gyro_bias_rw_deg_h_sqrt_h = 0.0;
    s.imu.accel_bias_rw_m_s2_sqrt_s = 0.0;
    let noisy = tmp("noisy.mcap");
    let clean = tmp("clean.mcap");
    simulate(&s, &data_dir(), &noisy, &mut |_| {}).unwrap();
    simulate(&s.noise_free(), &data_dir(), &clean, &mut |_| {}).unwrap();
    let imu = |p: &Path| -> Vec<[f64; 3]> {
        read_all(p)
            .unwrap()
            .0
            .into_iter()
            .filter_map(|m| match m {
                LogMessage::Imu(i) => Some(i.msg.gyro_rad_s),
                _ => None,
            })
            .collect()
    };
    let (a, b) = (imu(&noisy), imu(&clean));
    let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x[0] - y[0]).collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
    let expect = 0.3_f64.to_radians() / 60.0 / 0.005_f64.sqrt();
    assert!(
        (sd / expect - 1.0).abs() < 0.05,
        "gyro noise σ {sd:.3e} rad/s, expected {expect:.3e}"
    );
}

#[test]
fn a_short_default_flight_with_camera_is_deterministic_and_foxglove_valid() {
    use orthonav_replay::mcap_io::schema_text;
    use orthonav_replay::schema_check::check_json;
    let mut s = Scenario::from_toml_file(&data_dir().join("default.toml")).unwrap();
    s.duration_s = 3.0;
    let (a, b) = (tmp("cam_a.mcap"), tmp("cam_b.mcap"));
    simulate(&s, &data_dir(), &a, &mut |_| {}).unwrap();
    simulate(&s, &data_dir(), &b, &mut |_| {}).unwrap();
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(ba == bb, "two runs with camera differ");

    let reader = orthonav_replay::LogReader::open(&a).unwrap();
    let mut frames = 0;
    for raw in reader.raw_messages() {
        let schema = schema_text(&raw.schema_name).unwrap();
        let errors = check_json(schema, &raw.data);
        assert!(
            errors.is_empty(),
            "{} ({}): {errors:?}",
            raw.topic,
            raw.schema_name
        );
        if let LogMessage::CameraImage(f) = LogMessage::decode(&raw).unwrap() {
            assert_eq!(&*raw.schema_name, "foxglove.CompressedImage");
            let img = image::load_from_memory(&f.msg.data).unwrap().to_luma8();
            assert_eq!(img.dimensions(), (360, 288));
            // Real texture, not a blank frame.
            let px: Vec<f64> = img.pixels().map(|p| f64::from(p.0[0])).collect();
            let m = px.iter().sum::<f64>() / px.len() as f64;
            let sd = (px.iter().map(|x| (x - m).powi(2)).sum::<f64>() / px.len() as f64).sqrt();
            assert!(sd > 5.0, "frame contrast σ {sd:.1}");
            frames += 1;
        }
        if raw.topic.as_ref() == "/gps" {
            assert_eq!(&*raw.schema_name, "foxglove.LocationFix");
        }
    }
    assert_eq!(frames, 15, "5 fps × 3 s");
    let info = orthonav_replay::log_info(&a).unwrap();
    let rate = |t: &str| info.topics.iter().find(|x| x.topic == t).map(|x| x.rate_hz);
    for (topic, hz) in [
        ("/imu", 200.0),
        ("/camera/image", 5.0),
        ("/baro", 25.0),
        ("/gps", 5.0),
        ("/truth/pose", 50.0),
    ] {
        let r = rate(topic).unwrap_or(0.0);
        assert!(
            (r - hz).abs() < 1e-6 * hz,
            "{topic}: {r} Hz, configured {hz}"
        );
    }
    assert!(rate("/camera/calibration").is_some() && rate("/origin").is_some());
}

#[test]
fn filter_ins_follows_the_noise_free_default_flight_for_600_s_within_0_1_m() {
    use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState};
    let mut s = default_flight_without_camera().noise_free();
    s.duration_s = 600.0;
    let (msgs, frame, truth) = simulate_flight(&s, "ins_600.mcap");
    let t0 = &truth[0];
    let nominal = NominalState {
        pos_ned_m: Vector3::from(t0.msg.pos_ned_m),
        vel_ned_m_s: Vector3::from(t0.msg.vel_ned_m_s),
        q_ned_body: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            t0.msg.q_ned_body[0],
            t0.msg.q_ned_body[1],
            t0.msg.q_ned_body[2],
            t0.msg.q_ned_body[3],
        )),
        accel_bias_m_s2: Vector3::zeros(),
    };
    let mut nav = Navigator::new(
        frame,
        t0.t,
        InitialState::with_default_sigmas(nominal),
        FilterConfig::default(),
    );
    let mut ti = 1;
    let (mut max_err, mut final_err, mut t_end): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for m in &msgs {
        let LogMessage::Imu(imu) = m else { continue };
        if imu.t <= t0.t {
            continue;
        }
        nav.predict(
            imu.t,
            Vector3::from(imu.msg.gyro_rad_s),
            Vector3::from(imu.msg.accel_m_s2),
        )
        .unwrap();
        while ti < truth.len() && truth[ti].t <= imu.t {
            if truth[ti].t == imu.t {
                final_err =
                    (nav.nominal().pos_ned_m - Vector3::from(truth[ti].msg.pos_ned_m)).norm();
                max_err = max_err.max(final_err);
                t_end = (imu.t - t0.t).as_secs_f64();
            }
            ti += 1;
        }
    }
    assert!(t_end >= 599.0, "compared only up to {t_end} s");
    assert!(
        final_err < 0.1,
        "filter INS-only position error after {t_end:.0} s: {final_err:.4} m (max {max_err:.4} m)"
    );
    println!(
        "filter INS over the noise-free default flight: position error after {t_end:.0} s \
         {final_err:.4} m, max {max_err:.4} m"
    );
}

#[test]
fn a_disabled_camera_renders_no_frames_even_when_its_map_places_the_flight() {
    // No centre given: the camera map is still opened, for the pattern's centre only.
    let mut s = Scenario::from_toml_file(&data_dir().join("default.toml")).unwrap();
    s.duration_s = 3.0;
    s.camera.enabled = false;
    assert!(s.flight.center_lat_deg.is_none() && s.flight.center_east_m.is_none());
    let (msgs, _, truth) = simulate_flight(&s, "camera_disabled.mcap");
    assert!(!truth.is_empty());
    let camera_messages = msgs
        .iter()
        .filter(|m| {
            matches!(
                m,
                LogMessage::CameraImage(_) | LogMessage::CameraCalibration(_)
            )
        })
        .count();
    assert_eq!(camera_messages, 0, "a disabled camera wrote frames");
}

#[test]
fn a_view_off_the_camera_map_is_refused_with_what_to_change() {
    // Centred 630 m beyond the map's east edge (490 570 m): the figure-eight starts 540 m west
    // of its centre, so the first frame already sees past the edge.
    let mut s = Scenario::from_toml_file(&data_dir().join("default.toml")).unwrap();
    s.duration_s = 3.0;
    s.flight.center_east_m = Some(491_200.0);
    let err = simulate(&s, &data_dir(), &tmp("off_map.mcap"), &mut |_| {})
        .expect_err("a view off the map must be refused")
        .to_string();
    assert!(
        err.contains("outside the map") && err.contains("flight.center_east_m"),
        "{err}"
    );
}

#[test]
fn a_simulated_log_says_its_imu_is_tactical_and_its_gps_ellipsoidal() {
    use orthonav_replay::mcap_io::LogReader;
    use orthonav_replay::{AltitudeDatum, ImuClass, LogSource, imu_class};
    let mut s = default_flight_without_camera();
    s.duration_s = 2.0;
    let out = tmp("source.mcap");
    simulate(&s, &data_dir(), &out, &mut |_| {}).unwrap();
    let reader = LogReader::open(&out).unwrap();
    assert_eq!(imu_class(&reader).unwrap(), Some(ImuClass::Tactical));
    let src = LogSource::read(&reader).unwrap().expect("a source record");
    assert_eq!(src.gps_altitude_datum, AltitudeDatum::Wgs84Ellipsoid);
    // A scenario with a MEMS-grade gyro says so.
    s.imu.gyro_bias_deg_h = 50.0;
    let out = tmp("source_mems.mcap");
    simulate(&s, &data_dir(), &out, &mut |_| {}).unwrap();
    let reader = LogReader::open(&out).unwrap();
    assert_eq!(imu_class(&reader).unwrap(), Some(ImuClass::Mems));
    // The committed default flight predates the record: it says nothing.
    let reader = LogReader::open(&data_dir().join("default.mcap")).unwrap();
    assert_eq!(imu_class(&reader).unwrap(), None);
}
