//! One decoder per DataFlash record type (IMU, GPS, baro, magnetometer, attitude, EKF, origin,
//! receiver accuracy, messages), each adding what it finds to [`Collected`].

use super::format::Rec;
use crate::import::log::{
    AttitudeSample, GeoPoint, GpsInfo, GpsRecord, MagSample, quat_from_euler,
};
use crate::messages::{BaroSample, GpsFix, ImuSample, Stamped};
use orthonav_filter::TimeNs;
use std::collections::BTreeMap;

/// The receiver's own accuracy estimate (`GPA` or `UBX3`).
#[derive(Debug, Clone, Copy)]
pub(super) struct ReceiverAccuracy {
    pub(super) t: TimeNs,
    /// Horizontal accuracy (m, radial).
    pub(super) horizontal_m: f64,
    /// Vertical accuracy (m).
    pub(super) vertical_m: f64,
}

/// One EKF1 row: NED position from the EKF origin, NED velocity and attitude.
#[derive(Debug, Clone, Copy)]
pub(super) struct EkfRow {
    pub(super) t: TimeNs,
    pub(super) pos_ned_m: [f64; 3],
    pub(super) vel_ned_m_s: [f64; 3],
    pub(super) q_ned_body: [f64; 4],
}

/// Everything the decoders found, per sensor instance, before the importer picks and cleans.
#[derive(Default)]
pub(super) struct Collected {
    pub(super) imu: BTreeMap<u8, Vec<Stamped<ImuSample>>>,
    /// Display name of each IMU instance (`IMU`, `IMU2`, `IMU[1]` …).
    pub(super) imu_names: BTreeMap<u8, String>,
    pub(super) gps: BTreeMap<u8, Vec<GpsRecord>>,
    pub(super) baro: BTreeMap<u8, Vec<Stamped<BaroSample>>>,
    pub(super) mag: BTreeMap<u8, Vec<Stamped<MagSample>>>,
    pub(super) att: Vec<Stamped<AttitudeSample>>,
    pub(super) ekf: Vec<EkfRow>,
    /// Name of the record type the EKF rows come from (`EKF1`, `NKF1`, `XKF1`).
    pub(super) ekf_name: String,
    /// The EKF origin from `ORGN`.
    pub(super) orgn: Option<GeoPoint>,
    /// The home position from `CMD` #0.
    pub(super) home: Option<GeoPoint>,
    /// Receiver accuracy per GPS instance.
    pub(super) acc: BTreeMap<u8, Vec<ReceiverAccuracy>>,
    /// Firmware / vehicle strings from `MSG`.
    pub(super) firmware: Vec<String>,
}

/// The sensor record kinds the importer uses, recognised by their base name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Imu,
    Gps,
    Baro,
    Mag,
    Att,
    Ekf1,
}

/// Split "IMU2" into ("IMU", 1); "IMU" → ("IMU", 0).
fn base_and_instance(name: &str) -> (&str, u8) {
    let digits = name
        .bytes()
        .rev()
        .take_while(|b| b.is_ascii_digit())
        .count();
    let (base, num) = name.split_at(name.len() - digits);
    match num.parse::<u8>() {
        Ok(k) if k >= 1 => (base, k - 1),
        _ => (name, 0),
    }
}

/// Which kind of sensor record a record is, and its instance.
fn classify(rec: &Rec<'_>) -> Option<(Kind, u8)> {
    let name = rec.fmt.name.as_str();
    let (base, mut inst) = base_and_instance(name);
    let kind = match base {
        "IMU" => Kind::Imu,
        "GPS" => Kind::Gps,
        "BARO" | "BAR" => Kind::Baro,
        "MAG" => Kind::Mag,
        "ATT" => Kind::Att,
        "EKF" | "NKF" | "XKF" if (name.ends_with('1') || name == "EKF1") => {
            inst = 0;
            Kind::Ekf1
        }
        _ => return None,
    };
    // Newer logs carry the instance (or EKF core) in a field.
    for key in ["I", "C"] {
        if let Some(v) = rec.get_int(key)
            && let Ok(v) = u8::try_from(v)
        {
            inst = v;
        }
    }
    Some((kind, inst))
}

/// Decode one record stamped `time` (its boot-clock stamp, if it has one) into `c`.
pub(super) fn collect(rec: &Rec<'_>, time: Option<TimeNs>, c: &mut Collected) {
    match rec.fmt.name.as_str() {
        "MSG" => return msg(rec, c),
        "ORGN" => return orgn(rec, c),
        "CMD" => return cmd_home(rec, c),
        "GPA" => return receiver_accuracy(rec, time, "I", ["HAcc", "VAcc"], c),
        "UBX3" => return receiver_accuracy(rec, time, "Instance", ["hAcc", "vAcc"], c),
        _ => {}
    }
    let Some((kind, inst)) = classify(rec) else {
        return;
    };
    let Some(time) = time else { return };
    match kind {
        Kind::Imu => imu(rec, time, inst, c),
        Kind::Gps => gps(rec, time, inst, c),
        Kind::Baro => baro(rec, time, inst, c),
        Kind::Mag => mag(rec, time, inst, c),
        Kind::Att => att(rec, time, c),
        Kind::Ekf1 => ekf1(rec, time, inst, c),
    }
}

/// `MSG`: keep the first few strings that name the firmware or the vehicle.
fn msg(rec: &Rec<'_>, c: &mut Collected) {
    if let Some(m) = rec.get_text("Message") {
        let l = m.to_ascii_lowercase();
        if (l.contains("copter")
            || l.contains("plane")
            || l.contains("rover")
            || l.contains("sub")
            || l.contains("ardu")
            || l.contains("frame"))
            && c.firmware.len() < 8
        {
            c.firmware.push(m);
        }
    }
}

/// A record's `Lat`, `Lng`, `Alt` fields.
fn geo_point(rec: &Rec<'_>) -> Option<GeoPoint> {
    Some(GeoPoint {
        lat_deg: lat_lon(rec, "Lat")?,
        lon_deg: lat_lon(rec, "Lng")?,
        alt_m: rec.get("Alt")?,
    })
}

/// `ORGN` type 0: the EKF origin (first one kept).
fn orgn(rec: &Rec<'_>, c: &mut Collected) {
    if rec.get_int("Type") == Some(0)
        && c.orgn.is_none()
        && let Some(p) = geo_point(rec)
    {
        c.orgn = Some(p);
    }
}

/// `CMD` #0: the home position (first non-zero one kept).
fn cmd_home(rec: &Rec<'_>, c: &mut Collected) {
    if rec.get_int("CNum") == Some(0)
        && c.home.is_none()
        && let Some(p) = geo_point(rec)
        && (p.lat_deg != 0.0 || p.lon_deg != 0.0)
    {
        c.home = Some(p);
    }
}

/// `GPA` / `UBX3`: the receiver's accuracy, per receiver instance (field `instance_label`).
fn receiver_accuracy(
    rec: &Rec<'_>,
    time: Option<TimeNs>,
    instance_label: &str,
    [h_label, v_label]: [&str; 2],
    c: &mut Collected,
) {
    let inst = rec
        .get_int(instance_label)
        .and_then(|v| u8::try_from(v).ok())
        .unwrap_or(0);
    if let (Some(t), Some(h), Some(v)) = (time, rec.get(h_label), rec.get(v_label)) {
        c.acc.entry(inst).or_default().push(ReceiverAccuracy {
            t,
            horizontal_m: h,
            vertical_m: v,
        });
    }
}

/// `IMU`, `IMU2` …: rates (rad/s) and specific force (m/s²), already body FRD.
fn imu(rec: &Rec<'_>, time: TimeNs, inst: u8, c: &mut Collected) {
    let g = ["GyrX", "GyrY", "GyrZ"].map(|k| rec.get(k));
    let a = ["AccX", "AccY", "AccZ"].map(|k| rec.get(k));
    let ([Some(gx), Some(gy), Some(gz)], [Some(ax), Some(ay), Some(az)]) = (g, a) else {
        return;
    };
    let f = rec.fmt;
    c.imu_names.entry(inst).or_insert_with(|| {
        if f.field("I").is_some() {
            format!("{}[{inst}]", f.name)
        } else {
            f.name.clone()
        }
    });
    c.imu.entry(inst).or_default().push(Stamped::new(
        time,
        ImuSample {
            gyro_rad_s: [gx, gy, gz],
            accel_m_s2: [ax, ay, az],
        },
    ));
}

/// `GPS`, `GPS2` …: position, ground velocity and receiver status; the 1σ is set later.
fn gps(rec: &Rec<'_>, time: TimeNs, inst: u8, c: &mut Collected) {
    let status = rec.get_int("Status").unwrap_or(0).clamp(0, 255) as u8;
    let Some(p) = geo_point(rec) else {
        return;
    };
    let vel = match (rec.get("Spd"), rec.get("GCrs"), rec.get("VZ")) {
        (Some(s), Some(crs), Some(vz)) => {
            let crs = crs.to_radians();
            Some([s * crs.cos(), s * crs.sin(), vz])
        }
        _ => None,
    };
    let info = GpsInfo {
        fix_type: status,
        num_sats: rec.get_int("NSats").and_then(|v| u8::try_from(v).ok()),
        hdop: rec.get("HDop"),
        gps_week: rec
            .get_int("GWk")
            .or_else(|| rec.get_int("Week"))
            .and_then(|v| u16::try_from(v).ok()),
        gps_time_of_week_ms: rec
            .get_int("GMS")
            .or_else(|| {
                if rec.fmt.field("TimeUS").is_none() {
                    rec.get_int("TimeMS")
                } else {
                    None
                }
            })
            .and_then(|v| u32::try_from(v).ok()),
        utc_us: None,
    };
    c.gps.entry(inst).or_default().push(GpsRecord {
        fix: Stamped::new(
            time,
            GpsFix {
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                alt_m: p.alt_m,
                sigma_horizontal_m: f64::NAN,
                sigma_vertical_m: f64::NAN,
                vel_ned_m_s: vel,
            },
        ),
        info,
        undulation_m: None,
    });
}

/// `BARO`, `BAR2` …: altitude relative to the baro's reference (m, up).
fn baro(rec: &Rec<'_>, time: TimeNs, inst: u8, c: &mut Collected) {
    if let Some(a) = rec.get("Alt") {
        c.baro
            .entry(inst)
            .or_default()
            .push(Stamped::new(time, BaroSample { pressure_alt_m: a }));
    }
}

/// `MAG`, `MAG2` …: milligauss → gauss.
fn mag(rec: &Rec<'_>, time: TimeNs, inst: u8, c: &mut Collected) {
    if let [Some(x), Some(y), Some(z)] = ["MagX", "MagY", "MagZ"].map(|k| rec.get(k)) {
        c.mag.entry(inst).or_default().push(Stamped::new(
            time,
            MagSample {
                field_body_gauss: [x * 1e-3, y * 1e-3, z * 1e-3],
            },
        ));
    }
}

/// `ATT`: roll, pitch, yaw (degrees) → quaternion body → NED.
fn att(rec: &Rec<'_>, time: TimeNs, c: &mut Collected) {
    if let (Some(r), Some(p), Some(y)) = (rec.get("Roll"), rec.get("Pitch"), rec.get("Yaw")) {
        c.att.push(Stamped::new(
            time,
            AttitudeSample {
                q_ned_body: quat_from_euler(r.to_radians(), p.to_radians(), y.to_radians()),
            },
        ));
    }
}

/// `EKF1` / `NKF1` / `XKF1` of core 0: NED position about the EKF origin, velocity, attitude.
/// Only the first of these record types found is used.
fn ekf1(rec: &Rec<'_>, time: TimeNs, inst: u8, c: &mut Collected) {
    if inst != 0 {
        return;
    }
    let name = &rec.fmt.name;
    if c.ekf_name.is_empty() {
        c.ekf_name = name.clone();
    }
    if *name != c.ekf_name {
        return;
    }
    let p = ["PN", "PE", "PD"].map(|k| rec.get(k));
    let v = ["VN", "VE", "VD"].map(|k| rec.get(k));
    let a = ["Roll", "Pitch", "Yaw"].map(|k| rec.get(k));
    if let (
        [Some(pn), Some(pe), Some(pd)],
        [Some(vn), Some(ve), Some(vd)],
        [Some(r), Some(pi), Some(y)],
    ) = (p, v, a)
    {
        c.ekf.push(EkfRow {
            t: time,
            pos_ned_m: [pn, pe, pd],
            vel_ned_m_s: [vn, ve, vd],
            q_ned_body: quat_from_euler(r.to_radians(), pi.to_radians(), y.to_radians()),
        });
    }
}

/// Latitude/longitude field in degrees: `L` fields are 1e-7° by their character; integer fields
/// use their `MULT` (1e-7) or, without `FMTU`, the 1e-7° convention; float fields are degrees.
fn lat_lon(rec: &Rec<'_>, label: &str) -> Option<f64> {
    let i = rec.fmt.field(label)?;
    let c = *rec.fmt.chars.get(i)?;
    match c {
        b'i' if rec.fmt.mult_ids.is_none() => rec.raw(i).map(|v| v * 1e-7),
        _ => rec.si(i),
    }
}
