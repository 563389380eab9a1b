//! JSON bodies of the log topics: Foxglove's field layout where a well-known schema exists, our
//! payload structs (plus a Foxglove `timestamp`) otherwise.

use super::message::{LogMessage, schema_names, topics};
use super::reader::RawMessage;
use crate::messages::*;
use base64::Engine;
use base64::engine::general_purpose::STANDARD as B64;
use orthonav_filter::TimeNs;
use serde::{Deserialize, Serialize};

/// Foxglove `time`: seconds and nanoseconds since the log epoch.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub(crate) struct FoxTime {
    pub sec: u32,
    pub nsec: u32,
}

impl FoxTime {
    fn from_t(t: TimeNs) -> Result<Self, String> {
        let ns = t.as_nanos();
        if ns < 0 {
            return Err(format!("negative stamp {ns} ns (log times are unsigned)"));
        }
        let sec = u32::try_from(ns / 1_000_000_000)
            .map_err(|_| format!("stamp {ns} ns beyond the 32-bit seconds of foxglove time"))?;
        Ok(FoxTime {
            sec,
            nsec: (ns % 1_000_000_000) as u32,
        })
    }

    fn to_t(self) -> TimeNs {
        TimeNs(i64::from(self.sec) * 1_000_000_000 + i64::from(self.nsec))
    }
}

/// A frame's exposure: its own `timestamp` when that is earlier than its log time (a frame that
/// reached a live run after later IMU samples is recorded where it was consumed), else the log
/// time (in every log orthonav writes otherwise the two are equal).
fn exposure(timestamp: FoxTime, log_time: TimeNs) -> TimeNs {
    timestamp.to_t().min(log_time)
}

/// Frame ids written into Foxglove messages.
const CAMERA_FRAME_ID: &str = "camera";
const GPS_FRAME_ID: &str = "gps";
const NAV_FRAME_ID: &str = "body";

#[derive(Serialize)]
struct Ours<'a, T: Serialize> {
    timestamp: FoxTime,
    #[serde(flatten)]
    msg: &'a T,
}

#[derive(Serialize, Deserialize)]
struct LocationFixWire {
    timestamp: FoxTime,
    #[serde(default)]
    frame_id: String,
    latitude: f64,
    longitude: f64,
    altitude: f64,
    #[serde(default)]
    position_covariance: Vec<f64>,
    #[serde(default)]
    position_covariance_type: u8,
    /// Ours: receiver velocity, NED (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    vel_ned_m_s: Option<[f64; 3]>,
}

#[derive(Serialize, Deserialize)]
struct CompressedImageWire {
    timestamp: FoxTime,
    #[serde(default)]
    frame_id: String,
    data: String,
    format: String,
    /// Ours: image width (px).
    #[serde(default)]
    width: u32,
    /// Ours: image height (px).
    #[serde(default)]
    height: u32,
}

#[derive(Serialize, Deserialize)]
struct RawImageWire {
    timestamp: FoxTime,
    #[serde(default)]
    frame_id: String,
    width: u32,
    height: u32,
    encoding: String,
    step: u32,
    data: String,
}

#[derive(Serialize, Deserialize)]
#[allow(non_snake_case)]
struct CameraCalibrationWire {
    timestamp: FoxTime,
    #[serde(default)]
    frame_id: String,
    width: u32,
    height: u32,
    #[serde(default)]
    distortion_model: String,
    #[serde(default)]
    D: Vec<f64>,
    K: Vec<f64>,
    #[serde(default)]
    R: Vec<f64>,
    #[serde(default)]
    P: Vec<f64>,
    /// Ours: camera → body FRD rotation, quaternion `[w, x, y, z]`.
    #[serde(default = "nadir_mount_quat")]
    mount_body_from_camera: [f64; 4],
    /// Ours: vignetting `v` of the falloff `1 − v·r²` (absent: none).
    #[serde(default)]
    vignetting: f64,
    /// Ours: encoding gamma of the frames (absent: linear).
    #[serde(default = "linear_gamma")]
    gamma: f64,
}

fn linear_gamma() -> f64 {
    1.0
}

/// The default nadir mount (camera x = body y, camera y = −body x, camera z = body z):
/// a rotation of +90° about the body z axis.
pub(crate) fn nadir_mount_quat() -> [f64; 4] {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    [h, 0.0, 0.0, h]
}

fn location_fix(t: TimeNs, frame_id: &str, f: &GpsFix) -> Result<LocationFixWire, String> {
    let h2 = f.sigma_horizontal_m * f.sigma_horizontal_m;
    let v2 = f.sigma_vertical_m * f.sigma_vertical_m;
    Ok(LocationFixWire {
        timestamp: FoxTime::from_t(t)?,
        frame_id: frame_id.to_string(),
        latitude: f.lat_deg,
        longitude: f.lon_deg,
        altitude: f.alt_m,
        position_covariance: vec![h2, 0.0, 0.0, 0.0, h2, 0.0, 0.0, 0.0, v2],
        position_covariance_type: 2,
        vel_ned_m_s: f.vel_ned_m_s,
    })
}

fn to_vec<T: Serialize>(v: &T) -> Result<Vec<u8>, String> {
    serde_json::to_vec(v).map_err(|e| e.to_string())
}

fn ours<T: Serialize>(t: TimeNs, msg: &T) -> Result<Vec<u8>, String> {
    to_vec(&Ours {
        timestamp: FoxTime::from_t(t)?,
        msg,
    })
}

/// Encode a message body. Non-finite numbers are refused (JSON has none; they would read back as
/// `null` and break the message).
pub(crate) fn encode(m: &LogMessage) -> Result<Vec<u8>, String> {
    let bytes = match m {
        LogMessage::Imu(s) => ours(s.t, &s.msg)?,
        LogMessage::Baro(s) => ours(s.t, &s.msg)?,
        LogMessage::Truth(s) => ours(s.t, &s.msg)?,
        LogMessage::Origin(s) => ours(s.t, &s.msg)?,
        LogMessage::NavState(s) => ours(s.t, &s.msg)?,
        LogMessage::NavFix(s) => ours(s.t, &s.msg)?,
        LogMessage::Gps(s) => to_vec(&location_fix(s.t, GPS_FRAME_ID, &s.msg)?)?,
        LogMessage::NavLocation(s) => to_vec(&location_fix(s.t, NAV_FRAME_ID, &s.msg)?)?,
        LogMessage::CameraImage(s) => {
            let f = &s.msg;
            let timestamp = FoxTime::from_t(s.t)?;
            match f.format {
                ImageFormat::Mono8 => {
                    let need = f.width as usize * f.height as usize;
                    if f.data.len() != need {
                        return Err(format!(
                            "mono8 frame {}x{} needs {need} bytes, has {}",
                            f.width,
                            f.height,
                            f.data.len()
                        ));
                    }
                    to_vec(&RawImageWire {
                        timestamp,
                        frame_id: CAMERA_FRAME_ID.into(),
                        width: f.width,
                        height: f.height,
                        encoding: "mono8".into(),
                        step: f.width,
                        data: B64.encode(&f.data),
                    })?
                }
                ImageFormat::Jpeg | ImageFormat::Png => to_vec(&CompressedImageWire {
                    timestamp,
                    frame_id: CAMERA_FRAME_ID.into(),
                    data: B64.encode(&f.data),
                    format: if f.format == ImageFormat::Jpeg {
                        "jpeg".into()
                    } else {
                        "png".into()
                    },
                    width: f.width,
                    height: f.height,
                })?,
            }
        }
        LogMessage::CameraCalibration(s) => {
            let c = &s.msg;
            to_vec(&CameraCalibrationWire {
                timestamp: FoxTime::from_t(s.t)?,
                frame_id: CAMERA_FRAME_ID.into(),
                width: c.width,
                height: c.height,
                distortion_model: if c.distortion.is_empty() {
                    String::new()
                } else {
                    "plumb_bob".into()
                },
                D: c.distortion.clone(),
                K: vec![c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
                R: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P: vec![
                    c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
                ],
                mount_body_from_camera: c.mount_body_from_camera,
                vignetting: c.vignetting,
                gamma: c.gamma,
            })?
        }
        LogMessage::Other { data, .. } => data.clone(),
    };
    // serde_json writes NaN and ±inf as `null`, which would not read back: refuse them here.
    if !all_finite(m) {
        return Err("non-finite number in the message".into());
    }
    Ok(bytes)
}

fn all_finite(m: &LogMessage) -> bool {
    let ok = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
    match m {
        LogMessage::Imu(s) => ok(&s.msg.gyro_rad_s) && ok(&s.msg.accel_m_s2),
        LogMessage::Baro(s) => s.msg.pressure_alt_m.is_finite(),
        LogMessage::Gps(s) | LogMessage::NavLocation(s) => {
            let f = &s.msg;
            ok(&[
                f.lat_deg,
                f.lon_deg,
                f.alt_m,
                f.sigma_horizontal_m,
                f.sigma_vertical_m,
            ]) && f.vel_ned_m_s.is_none_or(|v| ok(&v))
        }
        LogMessage::Truth(s) => {
            let p = &s.msg;
            ok(&[p.lat_deg, p.lon_deg, p.alt_m])
                && ok(&p.pos_ned_m)
                && ok(&p.vel_ned_m_s)
                && ok(&p.q_ned_body)
        }
        LogMessage::Origin(s) => {
            let o = &s.msg;
            ok(&[o.lat_deg, o.lon_deg, o.alt_m]) && o.ground_alt_m.is_none_or(f64::is_finite)
        }
        LogMessage::NavState(s) => {
            let n = &s.msg;
            ok(&[n.lat_deg, n.lon_deg, n.alt_m])
                && ok(&n.pos_ned_m)
                && ok(&n.vel_ned_m_s)
                && ok(&n.q_ned_body)
                && ok(&n.accel_bias_m_s2)
                && ok(&n.sigma_pos_ned_m)
                && ok(&n.sigma_vel_ned_m_s)
                && ok(&n.sigma_att_rad)
        }
        LogMessage::NavFix(s) => {
            let f = &s.msg;
            let pair = |p: &Option<[f64; 2]>| p.as_ref().is_none_or(|v| ok(v));
            let one = |x: Option<f64>| x.is_none_or(f64::is_finite);
            pair(&f.north_east_m)
                && pair(&f.sigma_north_east_m)
                && pair(&f.innovation_m)
                && one(f.test_ratio)
                && one(f.score)
        }
        LogMessage::CameraCalibration(s) => {
            let c = &s.msg;
            ok(&[c.fx, c.fy, c.cx, c.cy, c.vignetting, c.gamma])
                && ok(&c.distortion)
                && ok(&c.mount_body_from_camera)
        }
        LogMessage::CameraImage(_) | LogMessage::Other { .. } => true,
    }
}

fn de<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| e.to_string())
}

fn gps_from_wire(w: LocationFixWire) -> GpsFix {
    let cov = &w.position_covariance;
    let get = |i: usize| cov.get(i).copied().unwrap_or(0.0).max(0.0);
    GpsFix {
        lat_deg: w.latitude,
        lon_deg: w.longitude,
        alt_m: w.altitude,
        sigma_horizontal_m: get(0).max(get(4)).sqrt(),
        sigma_vertical_m: get(8).sqrt(),
        vel_ned_m_s: w.vel_ned_m_s,
    }
}

fn b64(s: &str) -> Result<Vec<u8>, String> {
    B64.decode(s)
        .map_err(|e| format!("image data is not base64: {e}"))
}

/// Decode a message body by topic (and schema, for the image topic).
pub(crate) fn decode(
    topic: &str,
    schema_name: &str,
    t: TimeNs,
    data: &[u8],
) -> Result<LogMessage, String> {
    Ok(match topic {
        topics::IMU => LogMessage::Imu(Stamped::new(t, de(data)?)),
        topics::BARO => LogMessage::Baro(Stamped::new(t, de(data)?)),
        topics::TRUTH_POSE => LogMessage::Truth(Stamped::new(t, de(data)?)),
        topics::ORIGIN => LogMessage::Origin(Stamped::new(t, de(data)?)),
        topics::NAV_STATE => LogMessage::NavState(Stamped::new(t, de(data)?)),
        topics::NAV_FIX => LogMessage::NavFix(Stamped::new(t, de(data)?)),
        topics::GPS => LogMessage::Gps(Stamped::new(t, gps_from_wire(de(data)?))),
        topics::NAV_LOCATION => LogMessage::NavLocation(Stamped::new(t, gps_from_wire(de(data)?))),
        topics::CAMERA_IMAGE if schema_name == schema_names::RAW_IMAGE => {
            let w: RawImageWire = de(data)?;
            if w.encoding != "mono8" && w.encoding != "8UC1" {
                return Err(format!(
                    "raw image encoding {:?} (expected mono8)",
                    w.encoding
                ));
            }
            let bytes = b64(&w.data)?;
            let (wd, ht, step) = (w.width as usize, w.height as usize, w.step as usize);
            if step < wd || bytes.len() < step.saturating_mul(ht) {
                return Err(format!(
                    "raw image {}x{} step {} has {} bytes",
                    w.width,
                    w.height,
                    w.step,
                    bytes.len()
                ));
            }
            let mut rows = Vec::with_capacity(wd * ht);
            for r in bytes.chunks(step.max(1)).take(ht) {
                rows.extend_from_slice(r.get(..wd).unwrap_or(r));
            }
            LogMessage::CameraImage(Stamped::new(
                exposure(w.timestamp, t),
                CameraFrame {
                    format: ImageFormat::Mono8,
                    width: w.width,
                    height: w.height,
                    data: rows,
                },
            ))
        }
        topics::CAMERA_IMAGE => {
            let w: CompressedImageWire = de(data)?;
            let format = match w.format.to_ascii_lowercase().as_str() {
                "jpeg" | "jpg" => ImageFormat::Jpeg,
                "png" => ImageFormat::Png,
                other => return Err(format!("image format {other:?} (expected jpeg or png)")),
            };
            LogMessage::CameraImage(Stamped::new(
                exposure(w.timestamp, t),
                CameraFrame {
                    format,
                    width: w.width,
                    height: w.height,
                    data: b64(&w.data)?,
                },
            ))
        }
        topics::CAMERA_CALIBRATION => {
            let w: CameraCalibrationWire = de(data)?;
            let k = |i: usize| w.K.get(i).copied();
            let (Some(fx), Some(cx), Some(fy), Some(cy)) = (k(0), k(2), k(4), k(5)) else {
                return Err(format!("K has {} elements, expected 9", w.K.len()));
            };
            LogMessage::CameraCalibration(Stamped::new(
                t,
                CameraCalibration {
                    width: w.width,
                    height: w.height,
                    fx,
                    fy,
                    cx,
                    cy,
                    distortion: w.D,
                    mount_body_from_camera: w.mount_body_from_camera,
                    vignetting: w.vignetting,
                    gamma: w.gamma,
                },
            ))
        }
        _ => LogMessage::Other {
            topic: topic.to_string(),
            schema_name: schema_name.to_string(),
            t,
            data: data.to_vec(),
        },
    })
}

impl LogMessage {
    /// Encode the body as JSON (what [`super::LogWriter::write`] stores).
    pub fn to_json(&self) -> Result<Vec<u8>, String> {
        encode(self)
    }

    /// Decode a raw message by its topic and schema; unknown topics become [`LogMessage::Other`].
    pub fn decode(raw: &RawMessage) -> Result<LogMessage, String> {
        decode(&raw.topic, &raw.schema_name, raw.log_time, &raw.data)
    }
}
