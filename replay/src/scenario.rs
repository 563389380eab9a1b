//! The simulation scenario (TOML): where and how the aircraft flies, and what its sensors are.
//!
//! Every field carries its unit in its name or doc. Paths are relative to the scenario file's
//! directory. Sensor defaults follow the datasheets cited at each default.

use orthonav_vision::map::BandSet;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A complete scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Free text shown by tools.
    #[serde(default)]
    pub description: String,
    /// Seed of every random stream (sensor noise, biases, photometric changes).
    #[serde(default)]
    pub seed: u64,
    /// Length of the simulated flight (s).
    pub duration_s: f64,
    /// GeoTIFF the camera sees (should be a different year than `nav_map`).
    pub camera_map: PathBuf,
    /// GeoTIFF the navigation service matches against. Not read by the simulator: recorded in
    /// the log (metadata `orthonav.scenario`), where `orthonav replay` finds it.
    pub nav_map: PathBuf,
    /// Flat ground elevation above the WGS84 ellipsoid (m).
    pub ground_alt_m: f64,
    /// The flight path.
    pub flight: Flight,
    /// IMU error model.
    #[serde(default)]
    pub imu: ImuModel,
    /// Barometer error model.
    #[serde(default)]
    pub baro: BaroModel,
    /// GNSS error model.
    #[serde(default)]
    pub gps: GpsModel,
    /// Camera model and image degradations.
    #[serde(default)]
    pub camera: CameraModel,
    /// Rate of `/truth/pose` (Hz); must divide the IMU rate.
    #[serde(default = "d_truth_rate")]
    pub truth_rate_hz: f64,
}

fn d_truth_rate() -> f64 {
    50.0
}

/// The flight: a pattern at constant ground speed and height, coordinated turns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flight {
    /// Pattern shape.
    pub pattern: Pattern,
    /// Pattern centre, east in the camera map's CRS (m); default: the map centre.
    #[serde(default)]
    pub center_east_m: Option<f64>,
    /// Pattern centre, north in the camera map's CRS (m); default: the map centre.
    #[serde(default)]
    pub center_north_m: Option<f64>,
    /// Pattern centre as WGS84 latitude (deg); overrides the map centre (needed when the camera
    /// is disabled and no map is read).
    #[serde(default)]
    pub center_lat_deg: Option<f64>,
    /// Pattern centre as WGS84 longitude (deg), with `center_lat_deg`.
    #[serde(default)]
    pub center_lon_deg: Option<f64>,
    /// Length of the straight legs (m) of racetrack / lawnmower / figure-eight.
    #[serde(default = "d_leg")]
    pub leg_length_m: f64,
    /// Orientation (deg, clockwise from true north): the first leg of racetrack / lawnmower; the
    /// line through both lobes of the figure-eight.
    #[serde(default = "d_heading")]
    pub heading_deg: f64,
    /// Lawnmower: number of legs.
    #[serde(default = "d_legs")]
    pub lawnmower_legs: u32,
    /// Waypoints (east, north) in the camera map's CRS (m), for `pattern = "waypoints"`; flown
    /// in order, fly-by, the last one then the first again if the duration asks for more.
    #[serde(default)]
    pub waypoints_en_m: Vec<[f64; 2]>,
    /// Ground speed (m/s), constant.
    pub ground_speed_m_s: f64,
    /// Height above the flat ground (m), constant.
    pub height_agl_m: f64,
    /// Bank-angle limit of the coordinated turns (deg).
    #[serde(default = "d_bank")]
    pub max_bank_deg: f64,
    /// Turn-rate limit (deg/s); the turn rate is the smaller of this and the bank limit's.
    #[serde(default = "d_turn_rate")]
    pub max_turn_rate_deg_s: f64,
    /// Time to roll into or out of a turn (s): the turn rate follows a raised-cosine ramp, so
    /// acceleration and body rates are continuous.
    #[serde(default = "d_ramp")]
    pub turn_ramp_s: f64,
}

fn d_leg() -> f64 {
    1000.0
}
fn d_heading() -> f64 {
    90.0
}
fn d_legs() -> u32 {
    4
}
fn d_bank() -> f64 {
    20.0
}
fn d_turn_rate() -> f64 {
    10.0
}
fn d_ramp() -> f64 {
    3.0
}

/// Flight patterns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// Two straight legs joined by right-hand 180° turns, repeated.
    Racetrack,
    /// Parallel legs with alternating 180° turns (right, left, …), a leg apart by two radii.
    Lawnmower,
    /// Two legs crossing at the centre, joined by a right and then a left turn: both directions.
    FigureEight,
    /// The listed waypoints.
    Waypoints,
}

/// IMU error model. Defaults: Analog Devices ADIS16488A datasheet (Rev. D), tactical-grade MEMS:
/// gyro angular random walk 0.3 °/√h, in-run bias stability 5.1 °/h; accelerometer velocity
/// random walk 0.029 m/s/√h, in-run bias stability 0.1 mg; turn-on bias repeatability ±0.2 °/s
/// (gyro) and ±16 mg (accel).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuModel {
    /// Sample rate (Hz). Each sample is the mean rate over the interval ending at its stamp.
    pub rate_hz: f64,
    /// Gyro white-noise density (deg/√h, angular random walk).
    pub gyro_arw_deg_sqrt_h: f64,
    /// Gyro bias random walk (deg/h/√h): drives the in-run bias wander.
    pub gyro_bias_rw_deg_h_sqrt_h: f64,
    /// Gyro constant bias 1σ per axis (deg/h). Default: the *residual after start-up calibration*
    /// (static alignment), of the order of the in-run stability 5.1 °/h — not the raw ±0.2 °/s
    /// turn-on bias, which the service removes before flight (DESIGN.md modelling notes).
    pub gyro_bias_deg_h: f64,
    /// Accelerometer white-noise density (m/s/√h, velocity random walk).
    pub accel_vrw_m_s_sqrt_h: f64,
    /// Accelerometer bias random walk (m/s²/√s).
    pub accel_bias_rw_m_s2_sqrt_s: f64,
    /// Accelerometer turn-on bias 1σ per axis (mg): the filter estimates it (states 10–12).
    pub accel_bias_mg: f64,
}

impl Default for ImuModel {
    fn default() -> Self {
        ImuModel {
            rate_hz: 200.0,
            gyro_arw_deg_sqrt_h: 0.3,
            // A bias random walk giving ≈ 5 °/h drift over an hour of flight.
            gyro_bias_rw_deg_h_sqrt_h: 5.0,
            gyro_bias_deg_h: 5.1,
            accel_vrw_m_s_sqrt_h: 0.029,
            // ≈ 0.1 mg wander over ~100 s: 1e-3 m/s² / √100 s.
            accel_bias_rw_m_s2_sqrt_s: 1.0e-4,
            // Turn-on bias repeatability is ±16 mg worst case; 1σ a third of that after
            // the factory calibration's temperature compensation, here 2 mg.
            accel_bias_mg: 2.0,
        }
    }
}

/// Barometer model. Defaults: TE Connectivity MS5611-01BA03 datasheet — resolution 0.012 mbar
/// (≈ 10 cm) at OSR 4096, so 0.3 m 1σ noise with airflow; absolute accuracy ±1.5 mbar (≈ 12 m)
/// shows as a constant offset, here a typical 5 m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaroModel {
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// White noise 1σ (m).
    pub noise_m: f64,
    /// Constant offset (m) added to the true ellipsoidal height.
    pub offset_m: f64,
}

impl Default for BaroModel {
    fn default() -> Self {
        BaroModel {
            rate_hz: 25.0,
            noise_m: 0.3,
            offset_m: 5.0,
        }
    }
}

/// GNSS model. Defaults: u-blox NEO-M8N datasheet — 5 Hz navigation rate (up to 10 Hz),
/// horizontal accuracy 2.5 m CEP (≈ 1.5 m 1σ per axis), vertical about twice that.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsModel {
    /// Fix rate (Hz).
    pub rate_hz: f64,
    /// Horizontal noise 1σ per axis (m).
    pub noise_horizontal_m: f64,
    /// Vertical noise 1σ (m).
    pub noise_vertical_m: f64,
    /// Velocity noise 1σ per axis (m/s).
    pub noise_velocity_m_s: f64,
}

impl Default for GpsModel {
    fn default() -> Self {
        GpsModel {
            rate_hz: 5.0,
            noise_horizontal_m: 1.5,
            noise_vertical_m: 3.0,
            noise_velocity_m_s: 0.1,
        }
    }
}

/// Camera model: the thesis camera (360×288, fx 472.8, fy 518.1 px), nadir, with photometric
/// changes that make the rendered frames differ from the map beyond the change of year.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraModel {
    /// Whether to render frames at all (false: a log with no `/camera/image`).
    pub enabled: bool,
    /// Frame rate (Hz); must divide the IMU rate.
    pub rate_hz: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px); default the image centre.
    pub cx: Option<f64>,
    /// Principal point y (px); default the image centre.
    pub cy: Option<f64>,
    /// Mount: camera → body FRD quaternion `[w, x, y, z]`; default nadir, image top forward.
    pub mount_body_from_camera: Option<[f64; 4]>,
    /// Photometric gain (multiplies intensities).
    pub gain: f64,
    /// Gamma (output = input^gamma on [0, 1]).
    pub gamma: f64,
    /// Additive Gaussian noise 1σ (grey levels of 255).
    pub noise_sigma: f64,
    /// Gaussian blur 1σ (px); 0 = none.
    pub blur_sigma_px: f64,
    /// Vignetting: relative brightness loss at the image corners (0 = none, 0.3 = 30 %), as
    /// `1 − v·r²`. Stated with `gamma` in `/camera/calibration`, as a calibrated camera's
    /// flat field would be, so the service can divide it out.
    pub vignetting: f64,
    /// Frame-to-frame random gain change 1σ (relative), e.g. auto-exposure hunting.
    pub gain_jitter: f64,
    /// JPEG quality (1–100).
    pub jpeg_quality: u8,
    /// The bands the camera records, as bands of the camera map (`band` is the same key):
    /// `"luma"` (a visible-light gray camera, the default), `"nir"` (behind a near-infrared
    /// long-pass filter; NAIP band 4), or several: `"rgb"`, `"rgbn"`, `"band2,nir"` (at most
    /// four). One band is written as a gray JPEG, three as a colour JPEG, two or four as a PNG,
    /// the bands as its channels in order. The navigation map must be opened in the same
    /// (`vision.map_bands`).
    #[serde(alias = "band")]
    pub bands: BandSet,
}

impl Default for CameraModel {
    fn default() -> Self {
        CameraModel {
            enabled: true,
            rate_hz: 5.0,
            width: 360,
            height: 288,
            fx: 472.8,
            fy: 518.1,
            cx: None,
            cy: None,
            mount_body_from_camera: None,
            gain: 1.1,
            gamma: 0.9,
            noise_sigma: 2.0,
            blur_sigma_px: 0.5,
            vignetting: 0.2,
            gain_jitter: 0.03,
            jpeg_quality: 80,
            bands: BandSet::default(),
        }
    }
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The scenario file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// Not valid TOML or not the scenario's fields.
    #[error("{path}: {reason}")]
    Parse {
        /// The scenario file.
        path: PathBuf,
        /// The parser's message, with line and column.
        reason: String,
    },
    /// A value out of its range.
    #[error("{path}: {field}: {reason}")]
    Invalid {
        /// The scenario file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is expected.
        reason: String,
    },
}

impl Scenario {
    /// Read and validate a scenario file.
    pub fn from_toml_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parse and validate scenario text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        s.validate(path)?;
        Ok(s)
    }

    /// Check ranges; errors name the field.
    pub fn validate(&self, path: &Path) -> Result<(), ScenarioError> {
        let bad = |field: &str, reason: String| {
            Err(ScenarioError::Invalid {
                path: path.to_path_buf(),
                field: field.into(),
                reason,
            })
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let f = &self.flight;
        if !pos(self.duration_s) || self.duration_s > 24.0 * 3600.0 {
            return bad(
                "duration_s",
                format!("{} (expected 0 < s ≤ 86400)", self.duration_s),
            );
        }
        if !self.ground_alt_m.is_finite() {
            return bad("ground_alt_m", "not finite".into());
        }
        if !pos(f.ground_speed_m_s) || f.ground_speed_m_s > 150.0 {
            return bad(
                "flight.ground_speed_m_s",
                format!("{} (expected 0 < v ≤ 150)", f.ground_speed_m_s),
            );
        }
        if !pos(f.height_agl_m) {
            return bad(
                "flight.height_agl_m",
                format!("{} (expected > 0)", f.height_agl_m),
            );
        }
        if !pos(f.max_bank_deg) || f.max_bank_deg >= 60.0 {
            return bad(
                "flight.max_bank_deg",
                format!("{} (expected 0 < deg < 60)", f.max_bank_deg),
            );
        }
        if !pos(f.max_turn_rate_deg_s) {
            return bad("flight.max_turn_rate_deg_s", "expected > 0".into());
        }
        if !pos(f.turn_ramp_s) {
            return bad("flight.turn_ramp_s", "expected > 0".into());
        }
        if !pos(f.leg_length_m) || !f.heading_deg.is_finite() {
            return bad(
                "flight.leg_length_m",
                "expected > 0 (and a finite heading)".into(),
            );
        }
        if f.pattern == Pattern::Waypoints && f.waypoints_en_m.len() < 2 {
            return bad("flight.waypoints_en_m", "at least two waypoints".into());
        }
        let rate_divides = |r: f64| {
            pos(r) && {
                let k = self.imu.rate_hz / r;
                (k - k.round()).abs() < 1e-9 && k >= 1.0
            }
        };
        if !pos(self.imu.rate_hz) || self.imu.rate_hz > 2000.0 {
            return bad(
                "imu.rate_hz",
                format!("{} (expected 0 < Hz ≤ 2000)", self.imu.rate_hz),
            );
        }
        for (field, r) in [
            ("truth_rate_hz", self.truth_rate_hz),
            ("baro.rate_hz", self.baro.rate_hz),
            ("gps.rate_hz", self.gps.rate_hz),
            ("camera.rate_hz", self.camera.rate_hz),
        ] {
            if !rate_divides(r) {
                return bad(
                    field,
                    format!("{r} Hz must divide the IMU rate {}", self.imu.rate_hz),
                );
            }
        }
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
            return bad("camera.width/height", "expected 1..=4096 px".into());
        }
        if !pos(c.fx) || !pos(c.fy) {
            return bad("camera.fx/fy", "expected > 0".into());
        }
        if !(1..=100).contains(&c.jpeg_quality) {
            return bad("camera.jpeg_quality", "expected 1..=100".into());
        }
        if c.bands.0.is_empty() || c.bands.0.len() > 4 {
            return bad(
                "camera.bands",
                format!("{} bands (expected 1 to 4)", c.bands.0.len()),
            );
        }
        if !pos(c.gain) || !pos(c.gamma) || !(0.0..1.0).contains(&c.vignetting) {
            return bad(
                "camera.gain/gamma/vignetting",
                "gain, gamma > 0; 0 ≤ vignetting < 1".into(),
            );
        }
        for (field, x) in [
            ("camera.noise_sigma", c.noise_sigma),
            ("camera.blur_sigma_px", c.blur_sigma_px),
            ("camera.gain_jitter", c.gain_jitter),
            ("imu.gyro_arw_deg_sqrt_h", self.imu.gyro_arw_deg_sqrt_h),
            (
                "imu.gyro_bias_rw_deg_h_sqrt_h",
                self.imu.gyro_bias_rw_deg_h_sqrt_h,
            ),
            ("imu.gyro_bias_deg_h", self.imu.gyro_bias_deg_h),
            ("imu.accel_vrw_m_s_sqrt_h", self.imu.accel_vrw_m_s_sqrt_h),
            (
                "imu.accel_bias_rw_m_s2_sqrt_s",
                self.imu.accel_bias_rw_m_s2_sqrt_s,
            ),
            ("imu.accel_bias_mg", self.imu.accel_bias_mg),
            ("baro.noise_m", self.baro.noise_m),
            ("gps.noise_horizontal_m", self.gps.noise_horizontal_m),
            ("gps.noise_vertical_m", self.gps.noise_vertical_m),
            ("gps.noise_velocity_m_s", self.gps.noise_velocity_m_s),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return bad(field, format!("{x} (expected ≥ 0)"));
            }
        }
        if !self.baro.offset_m.is_finite() {
            return bad("baro.offset_m", "not finite".into());
        }
        Ok(())
    }

    /// A copy with every sensor error switched off (noise, biases, offsets): for consistency tests.
    pub fn noise_free(&self) -> Scenario {
        let mut s = self.clone();
        s.imu = ImuModel {
            gyro_arw_deg_sqrt_h: 0.0,
            gyro_bias_rw_deg_h_sqrt_h: 0.0,
            gyro_bias_deg_h: 0.0,
            accel_vrw_m_s_sqrt_h: 0.0,
            accel_bias_rw_m_s2_sqrt_s: 0.0,
            accel_bias_mg: 0.0,
            ..s.imu
        };
        s.baro.noise_m = 0.0;
        s.baro.offset_m = 0.0;
        s.gps.noise_horizontal_m = 0.0;
        s.gps.noise_vertical_m = 0.0;
        s.gps.noise_velocity_m_s = 0.0;
        s
    }
}
