//! Camera frames: the true camera pose, rendered from the camera-source map, degraded.

use super::World;
use crate::messages::{CameraCalibration, CameraFrame};
use crate::scenario::Scenario;
use rand_chacha::ChaCha20Rng;
use std::path::Path;

/// The camera map and model, ready to render.
pub struct CameraSim {
    calib: CameraCalibration,
}

impl CameraSim {
    /// Open the scenario's camera map.
    pub fn open(scenario: &Scenario, base_dir: &Path) -> Result<CameraSim, super::SimError> {
        let _ = &scenario.camera;
        Err(super::SimError::Map {
            path: base_dir.join(&scenario.camera_map),
            reason: "map reading is not available in this build".into(),
        })
    }

    /// The calibration message.
    pub fn calibration(&self) -> CameraCalibration {
        self.calib.clone()
    }

    /// Geodetic (lat, lon in degrees) of a map point, or of the map centre.
    pub fn center_geodetic_deg(&self, _e: Option<f64>, _n: Option<f64>) -> (f64, f64) {
        (0.0, 0.0)
    }

    /// Geodetic (lat, lon in degrees) of a map point.
    pub fn geodetic_deg_of(&self, _e: f64, _n: f64) -> (f64, f64) {
        (0.0, 0.0)
    }

    /// Render the frame at time `t`.
    pub fn render(&self, _w: &World, _t: f64, _r: &mut ChaCha20Rng) -> Result<CameraFrame, String> {
        Err("not available".into())
    }
}
