//! The service configuration (`--config CFG.toml`): every field optional, every unit in its name.

use crate::error::{Result, ServiceError};
use orthonav_filter::config::FilterConfig;
use orthonav_replay::ImuClass;
use orthonav_replay::mcap_io::LogReader;
use orthonav_vision::map::BandSet;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The process noise of an autopilot's MEMS IMU (`data/mems_autopilot.toml`, built in): the
/// configuration of a log whose source says so, unless `--config` gives another.
pub const MEMS_AUTOPILOT_TOML: &str = include_str!("../data/mems_autopilot.toml");

/// Everything a replay needs besides the log.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Filter noise model, gates and delay horizon.
    pub filter: FilterConfig,
    /// Aiding by GPS and baro, and the start-up alignment.
    pub aiding: AidingConfig,
    /// The vision aiding source.
    pub vision: VisionConfig,
    /// What is written and how often.
    pub output: OutputConfig,
    /// Test and evaluation hooks; all off by default.
    pub faults: FaultConfig,
    /// `orthonav live` only: how the live stream is merged.
    pub live: LiveConfig,
}

/// GPS and baro aiding, and how the filter is started.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AidingConfig {
    /// GPS aids the filter until this many seconds after the log starts; after it GPS is only the
    /// reference of the error figures. `None`: denied right after the start-up alignment.
    pub gps_denied_after_s: Option<f64>,
    /// In-flight alignment: the least time GPS aids the filter after initialisation before it is
    /// denied (s), when no denial time is given.
    pub alignment_s: f64,
    /// The alignment also waits for the heading 1σ to fall below this (rad): heading becomes
    /// observable from GPS positions only through accelerations (a turn).
    pub aligned_yaw_sigma_rad: f64,
    /// The longest alignment (s): GPS is denied then even if the heading has not converged.
    pub max_alignment_s: f64,
    /// IMU averaging time before the first GPS fix for coarse levelling (s).
    pub leveling_s: f64,
    /// Initial 1σ attitude error about north/east (rad).
    pub init_sigma_tilt_rad: f64,
    /// Initial 1σ heading error (rad).
    pub init_sigma_yaw_rad: f64,
    /// Initial 1σ velocity error (m/s).
    pub init_sigma_vel_m_s: f64,
    /// Initial 1σ accelerometer bias (m/s²).
    pub init_sigma_accel_bias_m_s2: f64,
    /// Fuse baro height.
    pub use_baro: bool,
    /// 1σ of one baro sample after offset calibration (m).
    pub baro_sigma_m: f64,
    /// Floor on the GPS horizontal 1σ used in the filter (m).
    pub gps_min_sigma_m: f64,
    /// 1σ per axis of a GPS velocity, when the receiver reports one (m/s).
    pub gps_velocity_sigma_m_s: f64,
    /// GPS fixes rejected in a row before position and velocity are reset to GPS.
    pub gps_reset_after_rejections: u32,
}

impl Default for AidingConfig {
    fn default() -> Self {
        AidingConfig {
            gps_denied_after_s: None,
            alignment_s: 20.0,
            aligned_yaw_sigma_rad: 0.5f64.to_radians(),
            max_alignment_s: 120.0,
            leveling_s: 0.5,
            init_sigma_tilt_rad: 2f64.to_radians(),
            init_sigma_yaw_rad: 10f64.to_radians(),
            init_sigma_vel_m_s: 1.0,
            init_sigma_accel_bias_m_s2: 0.05,
            use_baro: true,
            baro_sigma_m: 1.0,
            gps_min_sigma_m: 0.5,
            gps_velocity_sigma_m_s: 0.3,
            gps_reset_after_rejections: 10,
        }
    }
}

/// The vision aiding source.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VisionConfig {
    /// Use camera frames at all.
    pub enabled: bool,
    /// Navigation map (GeoTIFF). Relative paths are relative to the config file. Default: the
    /// `nav_map` a simulated log's scenario names, else `data/naip_2018.tif`.
    pub map: Option<PathBuf>,
    /// The bands the camera records, as bands of the map (`map_gray` is the same key):
    /// `"luma"` (Rec. 601 of R, G, B as one gray; a visible-light camera), `"nir"` (band 4; a
    /// camera behind a near-infrared long-pass filter), `{ band = N }`, or several matched
    /// together: `"rgb"` (bands 1–3), `"rgbn"` (1–4), `"band2,nir"`. The frames carry them as
    /// their channels, in order.
    #[serde(alias = "map_gray")]
    pub map_bands: BandSet,
    /// The map bands whose structure (gradient orientation) the frames are matched against, in
    /// the same names as `map_bands`; default: every band of the map file (NAIP: R, G, B and
    /// near-infrared), which orients the boundaries that last across years more surely than the
    /// camera's bands alone (`MapIndex::set_structure`). `map_bands` here gives the old
    /// behaviour.
    pub map_structure_bands: Option<BandSet>,
    /// Box-average the map to about this pixel size (m) when it is opened: a whole factor of its
    /// own (see `GeoMap::coarsened`). For maps much finer than the camera's ground resolution,
    /// whose derived rasters would cost memory and matching time; default: the map as it is.
    pub map_pixel_m: Option<f64>,
    /// Memory for the map's derived rasters (MB): a map whose rasters fit is indexed whole
    /// when it is opened, a larger one window by window as frames ask for them
    /// (`LocateConfig::map_cache_mb`).
    pub map_cache_mb: f64,
    /// The folder of prepared levels (`orthonav map prepare -o DIR`) of a map read by window.
    /// Relative paths are relative to the config file. Default: `MAP.levels` beside the map,
    /// when there is one.
    pub prepared_levels: Option<PathBuf>,
    /// Ground elevation above the ellipsoid (m), when the log does not carry it.
    pub ground_alt_m: Option<f64>,
    /// Search window half-size as a multiple of the predicted horizontal 1σ.
    pub search_k_sigma: f64,
    /// Smallest search radius (m).
    pub min_radius_m: f64,
    /// Largest search radius (m).
    pub max_radius_m: f64,
    /// A frame's fix is fused this long after its exposure, at its exposure time (s). In replay
    /// the INS thread waits for it there; in real time a fix not ready by then is dropped late.
    pub fusion_delay_s: f64,
    /// Use every n-th camera frame (1: all).
    pub frame_decimation: u32,
    /// How a fix's covariance comes from its score surface: `"peak-spread"` (how wide the peak
    /// is) or `"peak-spread-over-z"` (that width over the peak's z-score: how well its top is
    /// placed against the surface's noise).
    pub fix_covariance: orthonav_vision::locate::FixCovariance,
    /// Floor on the fix 1σ used in the filter, ground metres: the map's own horizontal
    /// accuracy, which no match can beat (a property of the map, not of the matcher).
    pub min_sigma_m: f64,
    /// Divide the vignetting the camera calibration states out of every frame before matching
    /// (false: match the frames as recorded).
    pub flat_field: bool,
    /// Time over which consecutive fixes share their error (s): successive frames see mostly the
    /// same ground, matched against the same map, so their errors do not average out. The fixes
    /// within `2 ×` this count as one independent fix in the update (not in the gate); 0 treats
    /// every fix as independent.
    pub fix_error_correlation_s: f64,
    /// Frames one fix is matched on, this one included (1: single frames; at most 16): the
    /// earlier ones warped with the filter's pose at their own exposures into one footprint
    /// (`orthonav_vision::sequence`). The first frames of a flight, and any whose sequence
    /// cannot be formed, are matched alone.
    pub sequence_frames: u32,
    /// Camera frames between two frames of a sequence (1: consecutive frames).
    pub sequence_stride: u32,
    /// Longest time from a sequence's oldest frame to its newest (s): older frames are left out.
    pub sequence_max_span_s: f64,
    /// How the frames of a sequence are combined: `"composite"` (one footprint, matched once)
    /// or `"surface-sum"` (each frame matched, the score surfaces averaged).
    pub sequence_mode: orthonav_vision::sequence::SequenceMode,
    /// Fraction of a sequence's span added to `fix_error_correlation_s` for its fix: consecutive
    /// sequence fixes share frames as well as ground (0, the default: as single frames; the
    /// relative motion they share is in the state when `sequence_carry_back`).
    pub sequence_span_correlation: f64,
    /// The measurement model of a sequence fix. `true`: its content is the mean of its frames'
    /// positions, each carried back from the newest exposure by the error dynamics (so the fix
    /// observes the velocity error over the span), and the kept frames take each fused fix's
    /// correction carried back to their exposures. `false`: the fix is the newest frame's
    /// position, the frames' relative motion an independent noise (the first model, kept to
    /// compare with).
    pub sequence_carry_back: bool,
    /// Match each frame alone first, and its sequence only when the frame alone is refused:
    /// a frame that holds structure enough for the trust test is fixed by itself, and only the
    /// frames that do not gain the earlier ones (`false`: every frame with earlier ones kept is
    /// matched as a sequence, the first design).
    pub sequence_when_refused: bool,
    /// Grow each sequence from the frame alone while the trust test refuses it: the newest 1,
    /// 2, 4 … frames up to the `sequence_frames` sent, the first length accepted kept; the trust
    /// test says when the footprint holds structure enough, so the length follows the ground.
    /// Takes the place of `sequence_when_refused` (`false`: the frame alone, then all).
    pub sequence_grow: bool,
    /// Smallest half-width of the score surface the trust test reads (m): a search window
    /// held at `min_radius_m` is scored over this much, so that the trust figures mean what
    /// they meant where the thresholds were set; the fix must still lie in the window
    /// (`LocateConfig::trust_area_m`; 0: the window alone).
    pub trust_area_m: f64,
    /// A window larger than `trust_area_m` reads its "no match" level over the trust area
    /// alone (`true`) or over the whole window (`false`; `LocateConfig::trust_area_fixed`).
    pub trust_area_fixed: bool,
}

impl Default for VisionConfig {
    fn default() -> Self {
        VisionConfig {
            enabled: true,
            map: None,
            map_bands: BandSet::default(),
            map_structure_bands: None,
            map_pixel_m: None,
            map_cache_mb: orthonav_vision::locate::DEFAULT_MAP_CACHE_MB,
            prepared_levels: None,
            ground_alt_m: None,
            search_k_sigma: 4.0,
            min_radius_m: 40.0,
            max_radius_m: 400.0,
            fusion_delay_s: 0.25,
            frame_decimation: 1,
            fix_covariance: orthonav_vision::locate::FixCovariance::PeakSpread,
            min_sigma_m: 1.0,
            flat_field: true,
            fix_error_correlation_s: 0.5,
            sequence_frames: 1,
            sequence_stride: 1,
            sequence_max_span_s: 5.0,
            sequence_mode: orthonav_vision::sequence::SequenceMode::Composite,
            sequence_span_correlation: 0.0,
            sequence_carry_back: true,
            sequence_when_refused: true,
            sequence_grow: false,
            trust_area_m: 0.0,
            trust_area_fixed: true,
        }
    }
}

/// Outputs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// Rate of the published navigation state (Hz); at most the IMU rate.
    pub state_rate_hz: f64,
    /// Write PNG plots.
    pub plots: bool,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            state_rate_hz: 50.0,
            plots: true,
        }
    }
}

/// `orthonav live`: what only a live stream needs (a replay reads none of it).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveConfig {
    /// A frame that appears up to this long after IMU samples past its exposure is still fused
    /// at its exposure, through the delayed fusion (s); older, it is dropped and counted. Also
    /// how long a frame waits for its trigger message. Below `filter.delay_horizon_s`, the
    /// history the delayed fusion keeps. `--frame-reorder-window` overrides it.
    pub frame_reorder_window_s: f64,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            frame_reorder_window_s: 0.2,
        }
    }
}

/// Fault injection for tests and robustness evaluation.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Fraction (0..1) of vision fixes replaced by fixes 50–500 m off.
    pub wrong_fix_fraction: f64,
    /// Camera outage: frames with exposure in `[start, start + duration)` (s) are dropped.
    pub camera_outage_start_s: Option<f64>,
    /// Length of the camera outage (s).
    pub camera_outage_s: f64,
    /// Largest random wall-clock delay added to each vision result (ms): timing must not change
    /// the output.
    pub vision_jitter_max_ms: u64,
    /// Seed of the fault injection.
    pub seed: u64,
}

impl ServiceConfig {
    /// The configuration of `--config`, or the defaults without one.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        match path {
            Some(p) => Self::from_file(p),
            None => Ok(Self::default()),
        }
    }

    /// The configuration of a run over `log`: `--config` when given; else, for a log from an
    /// autopilot's MEMS IMU, [`MEMS_AUTOPILOT_TOML`]; else the defaults. An autopilot log is one
    /// whose `orthonav.source` record (written by `orthonav import`) says `mems`, or a DataFlash
    /// or ULog file read directly.
    pub fn for_log(config: Option<&Path>, log: &Path) -> Result<Self> {
        if let Some(p) = config {
            return Self::from_file(p);
        }
        if log_imu_class(log)? == Some(ImuClass::Mems) {
            tracing::info!(
                "{}: from an autopilot's MEMS IMU: its process noise is data/mems_autopilot.toml's \
                 (--config gives another)",
                log.display()
            );
            return Self::from_toml_str(MEMS_AUTOPILOT_TOML, Path::new("data/mems_autopilot.toml"));
        }
        Ok(Self::default())
    }

    /// Reads a TOML configuration; relative paths in it are resolved against its folder.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ServiceError::input(path, format!("cannot read: {e}")))?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates configuration text; `path` names it in errors, and its folder is
    /// the base of a relative map path. No file access: the entry point of the fuzz target.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let mut cfg: ServiceConfig = toml::from_str(text)
            .map_err(|e| ServiceError::input(path, format!("invalid config: {e}")))?;
        if let Some(map) = &cfg.vision.map
            && map.is_relative()
        {
            let base = path.parent().unwrap_or(Path::new("."));
            cfg.vision.map = Some(base.join(map));
        }
        if let Some(dir) = &cfg.vision.prepared_levels
            && dir.is_relative()
        {
            let base = path.parent().unwrap_or(Path::new("."));
            cfg.vision.prepared_levels = Some(base.join(dir));
        }
        cfg.validate()
            .map_err(|what| ServiceError::input(path, what))?;
        Ok(cfg)
    }

    /// Checks ranges that serde cannot; says which field is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let a = &self.aiding;
        let v = &self.vision;
        let window_s = self.live.frame_reorder_window_s;
        let checks: [(bool, &str); 18] = [
            (
                v.map_pixel_m.is_none_or(|m| m > 0.0 && m.is_finite()),
                "vision.map_pixel_m must be > 0",
            ),
            (
                v.map_cache_mb >= 0.0 && v.map_cache_mb.is_finite(),
                "vision.map_cache_mb must be ≥ 0",
            ),
            (
                a.alignment_s >= 0.0 && a.alignment_s.is_finite(),
                "aiding.alignment_s must be ≥ 0",
            ),
            (
                a.leveling_s > 0.0 && a.leveling_s.is_finite(),
                "aiding.leveling_s must be > 0",
            ),
            (a.baro_sigma_m > 0.0, "aiding.baro_sigma_m must be > 0"),
            (
                v.fix_error_correlation_s >= 0.0 && v.fix_error_correlation_s.is_finite(),
                "vision.fix_error_correlation_s must be ≥ 0",
            ),
            (
                (1..=16).contains(&v.sequence_frames),
                "vision.sequence_frames must be 1 to 16",
            ),
            (
                (1..=16).contains(&v.sequence_stride),
                "vision.sequence_stride must be 1 to 16",
            ),
            (
                v.sequence_max_span_s > 0.0 && v.sequence_max_span_s.is_finite(),
                "vision.sequence_max_span_s must be > 0",
            ),
            (
                (0.0..=1.0).contains(&v.sequence_span_correlation),
                "vision.sequence_span_correlation must be 0 to 1",
            ),
            (
                a.gps_denied_after_s
                    .is_none_or(|s| s >= 0.0 && s.is_finite()),
                "aiding.gps_denied_after_s must be ≥ 0",
            ),
            (
                v.search_k_sigma > 0.0 && v.search_k_sigma.is_finite(),
                "vision.search_k_sigma must be > 0",
            ),
            (
                v.trust_area_m.is_finite() && (0.0..=10_000.0).contains(&v.trust_area_m),
                "vision.trust_area_m must be in [0, 10000]",
            ),
            (
                v.min_radius_m > 0.0 && v.max_radius_m >= v.min_radius_m,
                "vision.min_radius_m must be > 0 and ≤ max_radius_m",
            ),
            (
                v.fusion_delay_s >= 0.0 && v.fusion_delay_s < self.filter.delay_horizon_s,
                "vision.fusion_delay_s must be ≥ 0 and shorter than filter.delay_horizon_s",
            ),
            (
                v.frame_decimation >= 1,
                "vision.frame_decimation must be ≥ 1",
            ),
            (
                self.output.state_rate_hz > 0.0 && self.output.state_rate_hz.is_finite(),
                "output.state_rate_hz must be > 0",
            ),
            (
                window_s.is_finite() && window_s >= 0.0 && window_s < self.filter.delay_horizon_s,
                "live.frame_reorder_window_s must be ≥ 0 and shorter than filter.delay_horizon_s \
                 (the history the delayed fusion keeps)",
            ),
        ];
        for (ok, what) in checks {
            if !ok {
                return Err(what.to_string());
            }
        }
        if !(0.0..=1.0).contains(&self.faults.wrong_fix_fraction) {
            return Err("faults.wrong_fix_fraction must be in 0..=1".into());
        }
        Ok(())
    }
}
/// The kind of IMU a log comes from: a DataFlash or ULog file is an autopilot's; an MCAP log says
/// it in its `orthonav.source` record, if it has one. A file that cannot be opened says nothing
/// here: the command that reads it names the problem.
fn log_imu_class(log: &Path) -> Result<Option<ImuClass>> {
    let ext = log.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ["bin", "ulg"].iter().any(|e| ext.eq_ignore_ascii_case(e)) {
        return Ok(Some(ImuClass::Mems));
    }
    let Ok(reader) = LogReader::open(log) else {
        return Ok(None);
    };
    orthonav_replay::imu_class(&reader).map_err(|e| ServiceError::input(log, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ServiceConfig> {
        ServiceConfig::from_toml_str(text, Path::new("cfg.toml"))
    }

    #[test]
    fn the_reorder_window_is_read_and_bounded_by_the_delay_horizon() {
        assert_eq!(parse("").unwrap().live.frame_reorder_window_s, 0.2);
        let cfg = parse("[live]\nframe_reorder_window_s = 0.0").unwrap();
        assert_eq!(cfg.live.frame_reorder_window_s, 0.0);
        let cfg = parse("[filter]\ndelay_horizon_s = 2.0\n[live]\nframe_reorder_window_s = 1.5");
        assert_eq!(cfg.unwrap().live.frame_reorder_window_s, 1.5);
        // The default horizon is 0.5 s: the window must stay below it.
        for bad in ["-0.1", "0.5", "0.7", "nan", "inf", "-inf"] {
            let err = parse(&format!("[live]\nframe_reorder_window_s = {bad}")).unwrap_err();
            assert_eq!(err.exit_code(), 2, "{bad}");
            let text = err.to_string();
            assert!(
                text.contains("cfg.toml") && text.contains("live.frame_reorder_window_s"),
                "{bad}: {text}"
            );
        }
        // A horizon lowered below the default window refuses it, naming the window.
        let err = parse("[filter]\ndelay_horizon_s = 0.2\n[vision]\nfusion_delay_s = 0.1")
            .unwrap_err()
            .to_string();
        assert!(err.contains("live.frame_reorder_window_s"), "{err}");
        assert!(parse("[live]\nreorder_window_s = 0.1").is_err());
    }
}
