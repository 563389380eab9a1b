//! One decoder per ULog topic (IMU, GPS, baro, global and local position, attitude,
//! magnetometer), each adding what it finds to [`Collected`].

use super::framing::Sub;
use super::layout::Data;
use crate::import::log::{
    AttitudeSample, AutopilotEstimate, GeoPoint, GpsInfo, GpsRecord, MagSample,
};
use crate::messages::{BaroSample, GpsFix, ImuSample, Stamped};
use orthonav_filter::TimeNs;
use std::collections::BTreeMap;

/// Which topic a sensor's samples came from (rank: lower is preferred) and its instance;
/// ordered so that the first key of a map is the sensor the importer keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct SourceKey {
    /// Preference of the topic among those carrying the same quantity.
    pub(super) rank: u8,
    /// The topic instance (`multi_id`).
    pub(super) instance: u8,
}

/// GPS topics by preference: `vehicle_gps_position` before `sensor_gps`.
const GPS_RANK_VEHICLE: u8 = 0;
const GPS_RANK_SENSOR: u8 = 1;
/// Magnetometer topics by preference.
const MAG_RANK_VEHICLE: u8 = 0;
const MAG_RANK_SENSOR: u8 = 1;
const MAG_RANK_COMBINED: u8 = 2;
/// Baro instance key of altitudes carried in old `sensor_combined` (after `vehicle_air_data`).
const BARO_COMBINED: u8 = 255;

/// One `vehicle_local_position` sample with a global reference.
#[derive(Debug, Clone, Copy)]
pub(super) struct LocalPosition {
    pub(super) t: TimeNs,
    /// NED position about `reference` (m).
    pub(super) pos_ned_m: [f64; 3],
    /// NED velocity (m/s), if logged.
    pub(super) vel_ned_m_s: Option<[f64; 3]>,
    /// `ref_lat`, `ref_lon`, `ref_alt` (AMSL).
    pub(super) reference: GeoPoint,
}

/// One `vehicle_global_position` sample: the estimate with its AMSL altitude, and the
/// ellipsoidal height where the topic carries it.
#[derive(Debug, Clone)]
pub(super) struct GlobalPosition {
    pub(super) est: Stamped<AutopilotEstimate>,
    pub(super) alt_ellipsoid_m: Option<f64>,
}

/// Per-topic samples before the importer picks and cleans.
#[derive(Default)]
pub(super) struct Collected {
    pub(super) imu_combined: Vec<Stamped<ImuSample>>,
    pub(super) imu_vehicle: BTreeMap<u8, Vec<Stamped<ImuSample>>>,
    pub(super) gps: BTreeMap<SourceKey, Vec<GpsRecord>>,
    pub(super) baro: BTreeMap<u8, Vec<Stamped<BaroSample>>>,
    pub(super) global: Vec<GlobalPosition>,
    pub(super) local: Vec<LocalPosition>,
    pub(super) attitude: Vec<Stamped<AttitudeSample>>,
    pub(super) mag: BTreeMap<SourceKey, Vec<Stamped<MagSample>>>,
    /// Total data lost in logger dropouts (ms).
    pub(super) dropout_ms: u64,
    /// Number of logger dropouts.
    pub(super) dropouts: u64,
}

/// Decode one data message stamped `t` of a topic the importer uses.
pub(super) fn collect(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    match sub.topic.as_str() {
        "sensor_combined" => sensor_combined(d, t, c),
        "vehicle_imu" => vehicle_imu(sub, d, t, c),
        "vehicle_gps_position" => gps(sub, d, t, GPS_RANK_VEHICLE, c),
        "sensor_gps" => gps(sub, d, t, GPS_RANK_SENSOR, c),
        "vehicle_air_data" => air_data(sub, d, t, c),
        "vehicle_global_position" => global_position(sub, d, t, c),
        "vehicle_local_position" => local_position(sub, d, t, c),
        "vehicle_attitude" => attitude(sub, d, t, c),
        "vehicle_magnetometer" => vehicle_magnetometer(sub, d, t, c),
        "sensor_mag" => sensor_mag(sub, d, t, c),
        _ => {}
    }
}

/// Push `m` onto `v` unless its stamp repeats the last one's (samples repeated at a faster
/// topic's rate).
fn push_once<T>(v: &mut Vec<Stamped<T>>, t: TimeNs, m: T) {
    if v.last().is_none_or(|l| l.t != t) {
        v.push(Stamped::new(t, m));
    }
}

/// `sensor_combined`: gyro and accelerometer; on PX4 ≤ 1.7 also baro and magnetometer.
fn sensor_combined(d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    let (Some(g), Some(a)) = (d.arr3("gyro_rad"), d.arr3("accelerometer_m_s2")) else {
        return;
    };
    // PX4 marks a missing accelerometer sample with i32::MAX as relative stamp.
    if d.get("accelerometer_timestamp_relative") == Some(i32::MAX as f64) {
        return;
    }
    c.imu_combined.push(Stamped::new(
        t,
        ImuSample {
            gyro_rad_s: g,
            accel_m_s2: a,
        },
    ));
    // Older PX4 (≤ 1.7) also carried baro and magnetometer in sensor_combined, repeated
    // at the IMU rate with a relative stamp to their own sample: keep each sample once.
    let rel = |name: &str| {
        d.get(name)
            .filter(|&r| r != i32::MAX as f64)
            .map(|r| TimeNs(t.0.saturating_add((r as i64).saturating_mul(1000))))
    };
    if let (Some(alt), Some(tb)) = (d.get("baro_alt_meter"), rel("baro_timestamp_relative")) {
        push_once(
            c.baro.entry(BARO_COMBINED).or_default(),
            tb,
            BaroSample {
                pressure_alt_m: alt,
            },
        );
    }
    if let (Some(m), Some(tm)) = (
        d.arr3("magnetometer_ga"),
        rel("magnetometer_timestamp_relative"),
    ) {
        let key = SourceKey {
            rank: MAG_RANK_COMBINED,
            instance: 0,
        };
        push_once(
            c.mag.entry(key).or_default(),
            tm,
            MagSample {
                field_body_gauss: m,
            },
        );
    }
}

/// `vehicle_imu`: delta angle and delta velocity over their `dt` (µs), as mean rates.
fn vehicle_imu(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    let (Some(da), Some(dv), Some(dta), Some(dtv)) = (
        d.arr3("delta_angle"),
        d.arr3("delta_velocity"),
        d.get("delta_angle_dt"),
        d.get("delta_velocity_dt"),
    ) else {
        return;
    };
    if dta <= 0.0 || dtv <= 0.0 {
        return;
    }
    let ts = d.stamp("timestamp_sample").unwrap_or(t);
    c.imu_vehicle
        .entry(sub.multi_id)
        .or_default()
        .push(Stamped::new(
            ts,
            ImuSample {
                gyro_rad_s: da.map(|x| x / (dta * 1e-6)),
                accel_m_s2: dv.map(|x| x / (dtv * 1e-6)),
            },
        ));
}

/// `vehicle_gps_position` / `sensor_gps`: position (1e-7° or degree fields), velocity, status;
/// 1σ from `eph/√2` per axis and `epv`.
fn gps(sub: &Sub, d: &Data<'_>, t: TimeNs, rank: u8, c: &mut Collected) {
    let lat = d
        .get("latitude_deg")
        .or_else(|| d.get("lat").map(|v| v * 1e-7));
    let lon = d
        .get("longitude_deg")
        .or_else(|| d.get("lon").map(|v| v * 1e-7));
    let alt = d
        .get("altitude_msl_m")
        .or_else(|| d.get("alt").map(|v| v * 1e-3));
    let (Some(lat), Some(lon), Some(alt)) = (lat, lon, alt) else {
        return;
    };
    let alt_ellipsoid = d
        .get("altitude_ellipsoid_m")
        .or_else(|| d.get("alt_ellipsoid").map(|v| v * 1e-3));
    let eph = d.get("eph").unwrap_or(f64::NAN);
    let epv = d.get("epv").unwrap_or(f64::NAN);
    let vel = if d.has("vel_ned_valid") && d.get("vel_ned_valid") == Some(0.0) {
        None
    } else {
        d.xyz("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")
    };
    let info = GpsInfo {
        fix_type: d.get("fix_type").unwrap_or(0.0).clamp(0.0, 255.0) as u8,
        num_sats: d.get("satellites_used").map(|v| v.clamp(0.0, 255.0) as u8),
        hdop: d.get("hdop"),
        gps_week: None,
        gps_time_of_week_ms: None,
        utc_us: d.u64_field("time_utc_usec").filter(|&u| u > 0),
    };
    let key = SourceKey {
        rank,
        instance: sub.multi_id,
    };
    c.gps.entry(key).or_default().push(GpsRecord {
        fix: Stamped::new(
            t,
            GpsFix {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
                sigma_horizontal_m: eph / std::f64::consts::SQRT_2,
                sigma_vertical_m: epv,
                vel_ned_m_s: vel,
            },
        ),
        info,
        undulation_m: alt_ellipsoid.and_then(|h| undulation(h, alt)),
    });
}

/// The geoid undulation a log implies by an ellipsoidal height `h` and an AMSL altitude of the
/// same point; `None` when `h` is unset (0, as drivers without it log) or outside the geoid's
/// range on Earth (−107 … +86 m in EGM96).
pub(super) fn undulation(h: f64, alt_msl: f64) -> Option<f64> {
    let n = h - alt_msl;
    (h != 0.0 && n.is_finite() && n.abs() < 120.0).then_some(n)
}

/// `vehicle_air_data`: barometric altitude (m).
fn air_data(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if let Some(a) = d.get("baro_alt_meter") {
        c.baro
            .entry(sub.multi_id)
            .or_default()
            .push(Stamped::new(t, BaroSample { pressure_alt_m: a }));
    }
}

/// `vehicle_global_position` instance 0: the autopilot's estimate.
fn global_position(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if sub.multi_id != 0 {
        return;
    }
    let (Some(lat), Some(lon), Some(alt)) = (d.get("lat"), d.get("lon"), d.get("alt")) else {
        return;
    };
    c.global.push(GlobalPosition {
        est: Stamped::new(
            t,
            AutopilotEstimate {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
                vel_ned_m_s: d.xyz("vel_n", "vel_e", "vel_d"),
                q_ned_body: None,
            },
        ),
        alt_ellipsoid_m: d.get("alt_ellipsoid"),
    });
}

/// `vehicle_local_position` instance 0, only with a global reference (`xy_global`, `z_global`).
fn local_position(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if sub.multi_id != 0 || d.get("xy_global") != Some(1.0) || d.get("z_global") != Some(1.0) {
        return;
    }
    let (Some(p), Some(rla), Some(rlo), Some(ral)) = (
        d.xyz("x", "y", "z"),
        d.get("ref_lat"),
        d.get("ref_lon"),
        d.get("ref_alt"),
    ) else {
        return;
    };
    c.local.push(LocalPosition {
        t,
        pos_ned_m: p,
        vel_ned_m_s: d.xyz("vx", "vy", "vz"),
        reference: GeoPoint {
            lat_deg: rla,
            lon_deg: rlo,
            alt_m: ral,
        },
    });
}

/// `vehicle_attitude` instance 0: `q`, already `[w, x, y, z]` FRD → NED.
fn attitude(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if sub.multi_id != 0 {
        return;
    }
    if let Some(q) = d.arr4("q") {
        c.attitude
            .push(Stamped::new(t, AttitudeSample { q_ned_body: q }));
    }
}

/// `vehicle_magnetometer`: `magnetometer_ga` (gauss).
fn vehicle_magnetometer(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if let Some(m) = d.arr3("magnetometer_ga") {
        push_mag(sub, t, MAG_RANK_VEHICLE, m, c);
    }
}

/// `sensor_mag`: `x`, `y`, `z` (gauss).
fn sensor_mag(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    if let Some(m) = d.xyz("x", "y", "z") {
        push_mag(sub, t, MAG_RANK_SENSOR, m, c);
    }
}

/// Add a magnetometer sample under its topic's preference and instance.
fn push_mag(sub: &Sub, t: TimeNs, rank: u8, m: [f64; 3], c: &mut Collected) {
    let key = SourceKey {
        rank,
        instance: sub.multi_id,
    };
    c.mag.entry(key).or_default().push(Stamped::new(
        t,
        MagSample {
            field_body_gauss: m,
        },
    ));
}
