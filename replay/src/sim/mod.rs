//! The flight simulator: truth trajectory, IMU, baro, GPS and camera frames over a real map,
//! written as an orthonav log.
//!
//! # IMU model
//! Each IMU sample covers the interval `(t − Δt, t]` ending at its stamp, as a rate-integrating
//! IMU reports it (the sample contract of [`orthonav_filter::mechanization`]):
//! - the coning-compensated attitude increment relative to inertial space, over `Δt`, and
//! - the specific force `f^b = C_bn (a + 2 Ω_n × v − γ(r))` averaged over the interval
//!   (sculling-compensated, in the mid-interval body axes to second order),
//!
//! with `a`, `v`, `r` the truth acceleration, velocity and position in the Earth-fixed
//! [`orthonav_filter::earth::LocalFrame`], `Ω_n` its Earth rate and `γ(r) = frame.gravity_ned(r)` the normal gravity at the
//! true position. Normal gravity already contains the centrifugal acceleration of the Earth's
//! rotation (about the Earth's axis, at the true position), so no separate `Ω × (Ω × r)` term
//! appears. The increments come from the analytic truth by Gauss–Legendre quadrature, so
//! integrating noise-free samples reproduces the truth (see the kinematic-consistency tests).
//!
//! # Determinism
//! All randomness comes from ChaCha20 streams seeded by the scenario's seed (one stream per
//! sensor); no wall clock, no threads; zstd runs single-threaded. Same scenario and seed → the
//! same bytes.

pub mod camera;
mod error;
mod noise;
pub mod trajectory;
mod world;

use crate::mcap_io::{LogMessage, LogWriter};
use crate::messages::*;
use crate::scenario::{Pattern, Scenario};
pub use error::SimError;
use nalgebra::Vector3;
use orthonav_filter::TimeNs;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use std::collections::BTreeMap;
use std::path::Path;
pub use trajectory::{Kinematics, PlanError, Trajectory};
pub use world::{World, ideal_imu, plan_world, truth_pose};

use noise::{gauss, gauss3, rng, streams};

/// What a simulation produced.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimSummary {
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// The local frame's origin.
    pub origin: LogOrigin,
    /// Horizontal extent of the truth track in local north/east (m): min N, min E, max N, max E.
    pub track_extent_ne_m: [f64; 4],
    /// Size of the written log (bytes).
    pub file_bytes: u64,
}

/// Run a scenario and write its log to `out`. `base_dir` resolves the scenario's relative paths
/// (the scenario file's directory). `progress` receives the fraction done, 0 to 1.
pub fn simulate(
    scenario: &Scenario,
    base_dir: &Path,
    out: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<SimSummary, SimError> {
    scenario.validate(&base_dir.join("<scenario>"))?;
    let f = &scenario.flight;
    // The camera map gives the centre (unless the scenario pins it) and the frames.
    let needs_map = scenario.camera.enabled
        || f.center_lat_deg.is_none()
        || f.center_lon_deg.is_none()
        || f.pattern == Pattern::Waypoints;
    let cam = if needs_map {
        Some(camera::CameraSim::open(scenario, base_dir)?)
    } else {
        None
    };
    let center = match (f.center_lat_deg, f.center_lon_deg, &cam) {
        (Some(lat), Some(lon), _) => (lat, lon),
        (_, _, Some(c)) => c.center_geodetic_deg(f.center_east_m, f.center_north_m),
        _ => {
            return Err(SimError::Map {
                path: scenario.camera_map.clone(),
                reason: "no centre: give flight.center_lat_deg/lon_deg or a camera map".into(),
            });
        }
    };
    // Waypoints are in map coordinates: via geodetic into the local frame.
    let origin = Geodetic::from_degrees(center.0, center.1, scenario.ground_alt_m);
    let frame0 = LocalFrame::new(origin);
    let mut waypoints_ne = Vec::new();
    if f.pattern == Pattern::Waypoints
        && let Some(c) = &cam
    {
        for wp in &f.waypoints_en_m {
            let (lat, lon) = c.geodetic_deg_of(wp[0], wp[1]);
            let p = frame0.to_ned(&Geodetic::from_degrees(lat, lon, scenario.ground_alt_m));
            waypoints_ne.push([p.x, p.y]);
        }
    }
    let world = plan_world(scenario, center, &waypoints_ne)?;
    let mut writer = LogWriter::create(out)?;
    writer.write_metadata(
        crate::mcap_io::SCENARIO_METADATA,
        scenario_metadata(scenario, base_dir, out),
    )?;
    crate::source::LogSource::simulated(scenario.imu.gyro_bias_deg_h).write(&mut writer)?;
    // The camera map may have been opened only for the centre or the waypoints: frames only
    // from an enabled camera.
    let frames = cam.as_ref().filter(|_| scenario.camera.enabled);
    let summary = run(scenario, &world, frames, &mut writer, progress)?;
    let stats = writer.finish()?;
    let file_bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    Ok(SimSummary {
        messages: stats.per_topic,
        file_bytes,
        ..summary
    })
}

/// What the log was made for, so that a replay matches against the scenario's own map: its
/// description and `nav_map`, the latter relative to the log's folder when it can be.
fn scenario_metadata(
    scenario: &Scenario,
    base_dir: &Path,
    out: &Path,
) -> std::collections::BTreeMap<String, String> {
    let nav = base_dir.join(&scenario.nav_map);
    let nav = std::fs::canonicalize(&nav)
        .or_else(|_| std::path::absolute(&nav))
        .unwrap_or(nav);
    let log_dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let nav = std::fs::canonicalize(log_dir)
        .ok()
        .and_then(|dir| pathdiff::diff_paths(&nav, dir))
        .unwrap_or(nav);
    [
        ("description", scenario.description.clone()),
        (
            crate::mcap_io::SCENARIO_NAV_MAP,
            nav.to_string_lossy().into_owned(),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

fn run(
    s: &Scenario,
    world: &World,
    cam: Option<&camera::CameraSim>,
    w: &mut LogWriter,
    progress: &mut dyn FnMut(f64),
) -> Result<SimSummary, SimError> {
    let rate = s.imu.rate_hz;
    let dt = 1.0 / rate;
    let dt_ns = (1e9 / rate).round() as i64;
    let n = (s.duration_s * rate).floor() as i64;
    let every = |r: f64| ((rate / r).round() as i64).max(1);
    let (truth_every, baro_every, gps_every, cam_every) = (
        every(s.truth_rate_hz),
        every(s.baro.rate_hz),
        every(s.gps.rate_hz),
        every(s.camera.rate_hz),
    );
    let o = world.frame.origin();
    let origin = LogOrigin {
        lat_deg: o.lat_rad.to_degrees(),
        lon_deg: o.lon_rad.to_degrees(),
        alt_m: o.height_m,
        ground_alt_m: Some(world.ground_alt_m),
    };
    w.write(&LogMessage::Origin(Stamped::new(TimeNs::ZERO, origin)))?;
    if let Some(c) = cam {
        w.write(&LogMessage::CameraCalibration(Stamped::new(
            TimeNs::ZERO,
            c.calibration(),
        )))?;
    }
    w.write(&LogMessage::Truth(Stamped::new(
        TimeNs::ZERO,
        truth_pose(world, 0.0),
    )))?;

    // Sensor error states.
    let deg = std::f64::consts::PI / 180.0;
    let imu = &s.imu;
    let mut r_imu = rng(s.seed, streams::IMU);
    let mut r_baro = rng(s.seed, streams::BARO);
    let mut r_gps = rng(s.seed, streams::GPS);
    let mut r_cam = rng(s.seed, streams::CAMERA);
    let gyro_white = imu.gyro_arw_deg_sqrt_h * deg / 60.0 / dt.sqrt();
    let gyro_rw = imu.gyro_bias_rw_deg_h_sqrt_h * deg / 3600.0 / 60.0 * dt.sqrt();
    let accel_white = imu.accel_vrw_m_s_sqrt_h / 60.0 / dt.sqrt();
    let accel_rw = imu.accel_bias_rw_m_s2_sqrt_s * dt.sqrt();
    let mut gyro_bias = gauss3(&mut r_imu) * (imu.gyro_bias_deg_h * deg / 3600.0);
    let mut accel_bias = gauss3(&mut r_imu) * (imu.accel_bias_mg * 9.806_65e-3);

    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let report_every = (n / 100).max(1);
    for k in 1..=n {
        let t = k as f64 * dt;
        let stamp = TimeNs(k * dt_ns);
        let (gyro, accel) = ideal_imu(world, t - dt, t);
        gyro_bias += gauss3(&mut r_imu) * gyro_rw;
        accel_bias += gauss3(&mut r_imu) * accel_rw;
        let gyro = gyro + gyro_bias + gauss3(&mut r_imu) * gyro_white;
        let accel = accel + accel_bias + gauss3(&mut r_imu) * accel_white;
        w.write(&LogMessage::Imu(Stamped::new(
            stamp,
            ImuSample {
                gyro_rad_s: gyro.into(),
                accel_m_s2: accel.into(),
            },
        )))?;
        if k % truth_every == 0 {
            let tp = truth_pose(world, t);
            for i in 0..2 {
                lo[i] = lo[i].min(tp.pos_ned_m[i]);
                hi[i] = hi[i].max(tp.pos_ned_m[i]);
            }
            w.write(&LogMessage::Truth(Stamped::new(stamp, tp)))?;
        }
        if k % baro_every == 0 {
            let kin = world.trajectory.at(t);
            let h = world.frame.to_geodetic(&kin.pos).height_m;
            w.write(&LogMessage::Baro(Stamped::new(
                stamp,
                BaroSample {
                    pressure_alt_m: h + s.baro.offset_m + s.baro.noise_m * gauss(&mut r_baro),
                },
            )))?;
        }
        if k % gps_every == 0 {
            let kin = world.trajectory.at(t);
            let g = &s.gps;
            let e = Vector3::new(
                g.noise_horizontal_m * gauss(&mut r_gps),
                g.noise_horizontal_m * gauss(&mut r_gps),
                g.noise_vertical_m * gauss(&mut r_gps),
            );
            let p = world.frame.to_geodetic(&(kin.pos + e));
            let v = kin.vel + gauss3(&mut r_gps) * g.noise_velocity_m_s;
            w.write(&LogMessage::Gps(Stamped::new(
                stamp,
                GpsFix {
                    lat_deg: p.lat_rad.to_degrees(),
                    lon_deg: p.lon_rad.to_degrees(),
                    alt_m: p.height_m,
                    sigma_horizontal_m: g.noise_horizontal_m,
                    sigma_vertical_m: g.noise_vertical_m,
                    vel_ned_m_s: Some(v.into()),
                },
            )))?;
        }
        if let Some(c) = cam
            && k % cam_every == 0
        {
            let frame = c
                .render(world, t, &mut r_cam)
                .map_err(|reason| SimError::Render { t: stamp, reason })?;
            w.write(&LogMessage::CameraImage(Stamped::new(stamp, frame)))?;
        }
        if k % report_every == 0 {
            progress(k as f64 / n as f64);
        }
    }
    progress(1.0);
    Ok(SimSummary {
        duration_s: n as f64 * dt,
        messages: BTreeMap::new(),
        origin,
        track_extent_ne_m: [lo[0], lo[1], hi[0], hi[1]],
        file_bytes: 0,
    })
}
