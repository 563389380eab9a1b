//! The payload types of every log topic, each in SI units named in its fields.
//!
//! Every message travels in one envelope, [`Stamped`], whose stamp is the message's time of
//! validity on the log clock (for a camera frame: the middle of the exposure). Frames: body axes
//! are FRD (forward-right-down); positions are WGS84 geodetic at the edges and local NED inside the
//! service; attitudes are unit quaternions rotating body vectors into NED (`[w, x, y, z]`).

use orthonav_filter::TimeNs;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// One message and its time of validity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stamped<T> {
    /// Time of validity on the log clock.
    pub t: TimeNs,
    /// The payload.
    pub msg: T,
}

impl<T> Stamped<T> {
    /// Wrap `msg` with its time of validity `t`.
    pub fn new(t: TimeNs, msg: T) -> Self {
        Stamped { t, msg }
    }
}

/// One strapdown IMU sample (topic `/imu`): mean rates over the sample interval, body FRD axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Angular rate of the body relative to inertial space (rad/s), body FRD.
    pub gyro_rad_s: [f64; 3],
    /// Specific force (m/s²), body FRD: reads about −9.8 on z at rest, level.
    pub accel_m_s2: [f64; 3],
}

/// A barometric altitude sample (topic `/baro`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaroSample {
    /// Pressure altitude (m), up positive, on the same datum as the GPS ellipsoidal height plus
    /// the sensor's offset.
    pub pressure_alt_m: f64,
}

/// A GNSS position fix (topic `/gps`, written as `foxglove.LocationFix`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GpsFix {
    /// WGS84 latitude (degrees).
    pub lat_deg: f64,
    /// WGS84 longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m); imported logs that carry only an altitude above mean
    /// sea level are converted ([`crate::import::geoid`]), and say how in [`crate::LogSource`].
    pub alt_m: f64,
    /// 1σ horizontal position uncertainty, per axis (m).
    pub sigma_horizontal_m: f64,
    /// 1σ vertical position uncertainty (m).
    pub sigma_vertical_m: f64,
    /// Velocity in NED (m/s), if the receiver reports it.
    pub vel_ned_m_s: Option<[f64; 3]>,
}

/// Image encodings a camera frame may carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// JPEG-compressed (`foxglove.CompressedImage`, format `jpeg`).
    Jpeg,
    /// PNG-compressed (`foxglove.CompressedImage`, format `png`).
    Png,
    /// Raw 8-bit mono rows (`foxglove.RawImage`, encoding `mono8`).
    Mono8,
}

/// One camera frame (topic `/camera/image`); the envelope's stamp is the exposure time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFrame {
    /// Encoding of `data`.
    pub format: ImageFormat,
    /// Width (px); needed for `Mono8`, informative otherwise.
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Encoded image bytes.
    pub data: Vec<u8>,
}

/// Pinhole intrinsics of the camera (topic `/camera/calibration`, `foxglove.CameraCalibration`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Radial distortion coefficients `[k1, k2]` of the plumb-bob model (empty: none).
    pub distortion: Vec<f64>,
    /// Camera mount: rotation from camera axes (x right, y down, z optical axis) to body FRD,
    /// as a quaternion `[w, x, y, z]`. Nadir with image top towards body forward by default.
    pub mount_body_from_camera: [f64; 4],
    /// Vignetting: share of light lost at the image corners, model `1 − v·r²` (r = 1 at the
    /// corners; 0: none, as in logs that do not say).
    pub vignetting: f64,
    /// Encoding gamma of the frames' values (`value = linear^gamma`; 1: linear).
    pub gamma: f64,
}

impl CameraCalibration {
    /// The camera model the locator takes: the first two plumb-bob terms as `k1, k2`, the rest
    /// (tangential, higher order) left out.
    pub fn intrinsics(&self) -> orthonav_vision::camera::Intrinsics {
        orthonav_vision::camera::Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            k1: self.distortion.first().copied().unwrap_or(0.0),
            k2: self.distortion.get(1).copied().unwrap_or(0.0),
            vignetting: self.vignetting,
            gamma: self.gamma,
        }
    }
}

/// Simulated ground truth (topic `/truth/pose`, only in simulated logs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthPose {
    /// WGS84 latitude (degrees).
    pub lat_deg: f64,
    /// WGS84 longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub alt_m: f64,
    /// Position in the log's local NED frame (m), see [`LogOrigin`].
    pub pos_ned_m: [f64; 3],
    /// Velocity relative to the Earth in local NED (m/s).
    pub vel_ned_m_s: [f64; 3],
    /// Attitude: body FRD → local NED, quaternion `[w, x, y, z]`.
    pub q_ned_body: [f64; 4],
}

/// The reference point of a log's local NED frame (topic `/origin`, written once).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogOrigin {
    /// WGS84 latitude (degrees).
    pub lat_deg: f64,
    /// WGS84 longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub alt_m: f64,
    /// Ground elevation above the ellipsoid under the flight (m), for flat-ground scenarios.
    pub ground_alt_m: Option<f64>,
}

/// The navigation estimate (topic `/nav/state`; also written as `foxglove.LocationFix` on
/// `/nav/location`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavState {
    /// WGS84 latitude (degrees).
    pub lat_deg: f64,
    /// WGS84 longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub alt_m: f64,
    /// Position in local NED (m).
    pub pos_ned_m: [f64; 3],
    /// Velocity in local NED (m/s).
    pub vel_ned_m_s: [f64; 3],
    /// Attitude body FRD → NED, quaternion `[w, x, y, z]`.
    pub q_ned_body: [f64; 4],
    /// Accelerometer bias estimate (m/s², body FRD).
    pub accel_bias_m_s2: [f64; 3],
    /// 1σ of the position error state, north/east/down (m).
    pub sigma_pos_ned_m: [f64; 3],
    /// 1σ of the velocity error state (m/s).
    pub sigma_vel_ned_m_s: [f64; 3],
    /// 1σ of the attitude error state, about N/E/D (rad).
    pub sigma_att_rad: [f64; 3],
}

/// One vision position fix and what the filter made of it (topic `/nav/fix`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixEvent {
    /// Exposure time of the frame the fix came from.
    pub exposure: TimeNs,
    /// Whether the matcher produced a fix (false: refused, see `reason`).
    pub matched: bool,
    /// Whether the filter fused it (matched and inside the gate).
    pub fused: bool,
    /// Why it was refused or rejected, if it was. The service's own reasons are static text, so
    /// that deciding a fix allocates nothing on the INS thread; the matcher's come owned.
    pub reason: Option<Cow<'static, str>>,
    /// Fix position, local north/east (m); `None` when the matcher gave none.
    pub north_east_m: Option<[f64; 2]>,
    /// 1σ of the fix, north/east (m).
    pub sigma_north_east_m: Option<[f64; 2]>,
    /// Innovation north/east (m), when the filter evaluated the fix.
    pub innovation_m: Option<[f64; 2]>,
    /// Test ratio `innov² / (gate² · innov_var)` (largest over axes); > 1 is rejected.
    pub test_ratio: Option<f64>,
    /// Matcher score of the peak.
    pub score: Option<f64>,
}

impl FixEvent {
    /// A frame with no fix (yet): not matched, not fused, nothing measured.
    pub fn unmatched(exposure: TimeNs, reason: Option<Cow<'static, str>>) -> Self {
        FixEvent {
            exposure,
            matched: false,
            fused: false,
            reason,
            north_east_m: None,
            sigma_north_east_m: None,
            innovation_m: None,
            test_ratio: None,
            score: None,
        }
    }
}
