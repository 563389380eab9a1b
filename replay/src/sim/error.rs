//! Why a simulation failed.

use super::trajectory::PlanError;
use crate::mcap_io::LogError;
use crate::scenario::ScenarioError;
use orthonav_filter::TimeNs;
use std::path::PathBuf;

/// Why a simulation failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The flight cannot be planned.
    #[error("flight plan: {0}")]
    Plan(#[from] PlanError),
    /// The camera map could not be read or used.
    #[error("{path}: {reason}")]
    Map {
        /// The map file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A camera frame could not be rendered.
    #[error("camera frame at {t}: {reason}")]
    Render {
        /// Frame stamp.
        t: TimeNs,
        /// Why.
        reason: String,
    },
    /// Writing the log failed.
    #[error(transparent)]
    Log(#[from] LogError),
}
