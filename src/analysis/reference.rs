//! Imported autopilot logs: writing them in our schema, and the autopilot's own estimate as a
//! reference (`/autopilot/location`, `foxglove.LocationFix`).

use crate::error::{Result, ServiceError};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_replay::import::ImportedLog;
use orthonav_replay::mcap_io::{LogMessage, LogReader, LogWriter, schema_names, schema_text};
use orthonav_replay::{GpsFix, ImuSample, LogOrigin, Stamped};
use std::path::Path;

/// Topic of the autopilot's own position estimate in imported logs.
pub const AUTOPILOT_TOPIC: &str = "/autopilot/location";

/// Writes an imported log: `/origin`, `/imu`, `/gps`, `/baro` and the autopilot estimate, merged
/// in time order. The writer finishes the file even when a write fails part-way.
pub fn write_imported(log: &ImportedLog, out: &Path) -> Result<()> {
    let werr = |e: orthonav_replay::LogError| {
        ServiceError::output(out, std::io::Error::other(e.to_string()))
    };
    let mut msgs: Vec<LogMessage> =
        Vec::with_capacity(log.imu.len() + log.gps.len() + log.baro.len() + 1);
    let origin = log
        .report
        .estimate_origin
        .as_ref()
        .map(|o| (o.lat_deg, o.lon_deg, o.alt_m))
        .or_else(|| {
            log.gps
                .first()
                .map(|g| (g.msg.lat_deg, g.msg.lon_deg, g.msg.alt_m))
        });
    let t0 = [
        log.imu.first().map(|m| m.t),
        log.gps.first().map(|m| m.t),
        log.baro.first().map(|m| m.t),
    ]
    .into_iter()
    .flatten()
    .min()
    .unwrap_or_default();
    if let Some((lat, lon, alt)) = origin {
        msgs.push(LogMessage::Origin(Stamped::new(
            t0,
            LogOrigin {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
                ground_alt_m: None,
            },
        )));
    }
    msgs.extend(log.imu.iter().cloned().map(LogMessage::Imu));
    msgs.extend(log.gps.iter().cloned().map(LogMessage::Gps));
    msgs.extend(log.baro.iter().cloned().map(LogMessage::Baro));
    msgs.sort_by_key(LogMessage::t);
    let mut w = LogWriter::create(out).map_err(werr)?;
    log.log_source().write(&mut w).map_err(werr)?;
    for m in &msgs {
        w.write(m).map_err(werr)?;
    }
    let schema = schema_text(schema_names::LOCATION_FIX)
        .unwrap_or("")
        .as_bytes();
    for e in &log.autopilot {
        let fix = GpsFix {
            lat_deg: e.msg.lat_deg,
            lon_deg: e.msg.lon_deg,
            alt_m: e.msg.alt_m,
            // The autopilot logs no uncertainty with its estimate: 0 here means unknown.
            sigma_horizontal_m: 0.0,
            sigma_vertical_m: 0.0,
            vel_ned_m_s: e.msg.vel_ned_m_s,
        };
        let json = LogMessage::NavLocation(Stamped::new(e.t, fix))
            .to_json()
            .map_err(|why| ServiceError::output(out, std::io::Error::other(why)))?;
        w.write_raw(
            AUTOPILOT_TOPIC,
            schema_names::LOCATION_FIX,
            schema,
            e.t,
            &json,
        )
        .map_err(werr)?;
    }
    w.finish().map_err(werr)?;
    Ok(())
}

/// The IMU samples and GPS fixes of a log, each in log order.
pub struct ImuAndGps {
    /// IMU samples.
    pub imu: Vec<Stamped<ImuSample>>,
    /// GPS fixes.
    pub gps: Vec<Stamped<GpsFix>>,
}

/// IMU samples of a log: MCAP (ours), DataFlash or ULog.
pub fn load_imu(path: &Path) -> Result<Vec<Stamped<ImuSample>>> {
    Ok(load_imu_and_gps(path)?.imu)
}

/// IMU samples and GPS fixes of a log: MCAP (ours), DataFlash or ULog.
pub fn load_imu_and_gps(path: &Path) -> Result<ImuAndGps> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext == "bin" || ext == "ulg" {
        let log = orthonav_replay::import::import_file(path, &mut |_| {})
            .map_err(|e| ServiceError::input(path, e))?;
        return Ok(ImuAndGps {
            imu: log.imu,
            gps: log.gps,
        });
    }
    let reader = LogReader::open(path).map_err(|e| ServiceError::input(path, e))?;
    let (mut imu, mut gps) = (Vec::new(), Vec::new());
    for m in reader.messages() {
        match m {
            Ok(LogMessage::Imu(s)) => imu.push(s),
            Ok(LogMessage::Gps(g)) => gps.push(g),
            _ => {}
        }
    }
    Ok(ImuAndGps { imu, gps })
}

/// Largest GPS speed (m/s) accepted inside a still stretch: a receiver at rest reports
/// velocities of a few cm/s; any vehicle under way, far more.
pub const MAX_GPS_SPEED_AT_REST_M_S: f64 = 1.0;

/// The vehicle's horizontal speed by its GPS over a span of log time (s), `None` without two
/// fixes in it: the largest reported velocity if the receiver gives one, else the net
/// displacement over the span's duration (fix-to-fix differences would be mostly noise).
pub fn gps_speed_m_s(gps: &[Stamped<GpsFix>], span_s: [f64; 2]) -> Option<f64> {
    let inside: Vec<&Stamped<GpsFix>> = gps
        .iter()
        .filter(|g| (span_s[0]..=span_s[1]).contains(&g.t.as_secs_f64()))
        .collect();
    let [first, .., last] = inside.as_slice() else {
        return None;
    };
    let reported = inside
        .iter()
        .filter_map(|g| g.msg.vel_ned_m_s.map(|v| v[0].hypot(v[1])))
        .filter(|v| v.is_finite())
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    reported.or_else(|| {
        let (a, b) = (&first.msg, &last.msg);
        let frame = LocalFrame::new(Geodetic::from_degrees(a.lat_deg, a.lon_deg, 0.0));
        let p = frame.to_ned(&Geodetic::from_degrees(b.lat_deg, b.lon_deg, 0.0));
        let dt = (last.t - first.t).as_secs_f64();
        (dt > 0.0).then(|| p.x.hypot(p.y) / dt)
    })
}

/// Refuses a log whose GPS shows the vehicle under way during a stretch its IMU calls still
/// (`span_s`, log time): an IMU cannot tell steady straight flight from rest, and a static
/// figure from a moving log would mean nothing.
pub fn check_at_rest(path: &Path, gps: &[Stamped<GpsFix>], span_s: [f64; 2]) -> Result<()> {
    match gps_speed_m_s(gps, span_s) {
        Some(v) if v > MAX_GPS_SPEED_AT_REST_M_S => Err(ServiceError::input(
            path,
            format!(
                "not at rest: its GPS moves at {v:.1} m/s within the still stretch {:.1}–{:.1} s \
                 (an IMU cannot tell steady straight flight from rest); this needs a log \
                 recorded at rest",
                span_s[0], span_s[1]
            ),
        )),
        _ => Ok(()),
    }
}

/// RMS horizontal distance (m) of the autopilot's estimate from the GPS fixes of the log, at the
/// GPS times (estimate interpolated linearly); `None` when the log has no autopilot topic.
pub fn autopilot_vs_gps(path: &Path) -> Result<Option<f64>> {
    let reader = LogReader::open(path).map_err(|e| ServiceError::input(path, e))?;
    let mut est: Vec<(i64, f64, f64)> = Vec::new();
    let mut gps: Vec<(i64, f64, f64, f64)> = Vec::new();
    for m in reader.raw_messages() {
        if &*m.topic == AUTOPILOT_TOPIC {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap_or_default();
            if let (Some(lat), Some(lon)) = (v["latitude"].as_f64(), v["longitude"].as_f64()) {
                est.push((m.log_time.as_nanos(), lat, lon));
            }
        } else if &*m.topic == "/gps"
            && let Ok(LogMessage::Gps(g)) = LogMessage::decode(&m)
        {
            gps.push((g.t.as_nanos(), g.msg.lat_deg, g.msg.lon_deg, g.msg.alt_m));
        }
    }
    if est.len() < 2 || gps.is_empty() {
        return Ok(None);
    }
    let (_, lat0, lon0, alt0) = gps[0];
    let frame = orthonav_filter::earth::LocalFrame::new(Geodetic::from_degrees(lat0, lon0, alt0));
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut j = 0usize;
    for &(t, lat, lon, alt) in &gps {
        while j + 1 < est.len() && est[j + 1].0 < t {
            j += 1;
        }
        if j + 1 >= est.len() || est[j].0 > t {
            continue;
        }
        let (ta, la, lo) = est[j];
        let (tb, lb, lob) = est[j + 1];
        let f = if tb > ta {
            (t - ta) as f64 / (tb - ta) as f64
        } else {
            0.0
        };
        let e = frame.to_ned(&Geodetic::from_degrees(
            la + f * (lb - la),
            lo + f * (lob - lo),
            alt,
        ));
        let g = frame.to_ned(&Geodetic::from_degrees(lat, lon, alt));
        sum += (e.x - g.x).powi(2) + (e.y - g.y).powi(2);
        n += 1;
    }
    Ok((n > 0).then(|| (sum / n as f64).sqrt()))
}

/// Allan deviation curves of the six IMU axes on log-log axes.
pub fn plot_allan(path: &Path, r: &orthonav_replay::allan::NoiseReport) -> Result<()> {
    use plotters::prelude::*;
    let perr = |e: &dyn std::fmt::Display| {
        ServiceError::output(path, std::io::Error::other(e.to_string()))
    };
    crate::report::plot::ensure_font();
    let root = BitMapBackend::new(path, (1200, 550)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(&e))?;
    let (left, right) = root.split_horizontally(600);
    let colors = [
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(31, 119, 180),
    ];
    for (area, axes, title, unit) in [
        (&left, &r.gyro, "Gyroscope Allan deviation", "σ (rad/s)"),
        (
            &right,
            &r.accel,
            "Accelerometer Allan deviation",
            "σ (m/s²)",
        ),
    ] {
        let pts = axes
            .iter()
            .flat_map(|a| a.curve.iter().copied())
            .filter(|p| p.0 > 0.0 && p.1 > 0.0);
        let (mut t0, mut t1, mut s0, mut s1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
        for (t, s) in pts {
            t0 = t0.min(t);
            t1 = t1.max(t);
            s0 = s0.min(s);
            s1 = s1.max(s);
        }
        if !(t0.is_finite() && s0.is_finite() && t1 > t0 && s1 > s0) {
            continue;
        }
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d((t0..t1).log_scale(), (s0 * 0.8..s1 * 1.25).log_scale())
            .map_err(|e| perr(&e))?;
        chart
            .configure_mesh()
            .x_desc("τ (s)")
            .y_desc(unit)
            .x_label_formatter(&|v| format!("{v:.2}"))
            .y_label_formatter(&|v| format!("{v:.1e}"))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| perr(&e))?;
        for (k, a) in axes.iter().enumerate() {
            let c = colors[k];
            chart
                .draw_series(LineSeries::new(
                    a.curve.iter().copied().filter(|p| p.1 > 0.0),
                    c.stroke_width(2),
                ))
                .map_err(|e| perr(&e))?
                .label(["x", "y", "z"][k])
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| perr(&e))?;
    }
    root.present().map_err(|e| perr(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_filter::TimeNs;

    fn fix(t_s: f64, lat_deg: f64, vel: Option<[f64; 3]>) -> Stamped<GpsFix> {
        Stamped::new(
            TimeNs::from_secs_f64(t_s),
            GpsFix {
                lat_deg,
                lon_deg: 10.0,
                alt_m: 0.0,
                sigma_horizontal_m: 1.0,
                sigma_vertical_m: 2.0,
                vel_ned_m_s: vel,
            },
        )
    }

    #[test]
    fn gps_speed_is_the_largest_reported_else_the_net_displacement_over_time() {
        let moving = [
            fix(1.0, 45.0, Some([0.1, 0.0, 0.0])),
            fix(2.0, 45.0, Some([3.0, 4.0, 9.0])),
            fix(9.0, 45.0, Some([0.0, 0.2, 0.0])),
        ];
        assert_eq!(gps_speed_m_s(&moving, [0.0, 10.0]), Some(5.0));
        // Fixes outside the span do not count, and one fix inside gives no speed.
        assert_eq!(gps_speed_m_s(&moving, [5.0, 10.0]), None);
        // Without velocities: 1e-4° of latitude (about 11.1 m) in 10 s.
        let drifting = [fix(0.0, 45.0, None), fix(10.0, 45.0001, None)];
        let v = gps_speed_m_s(&drifting, [0.0, 20.0]).unwrap();
        assert!((v - 1.111).abs() < 0.01, "{v}");
    }
}
