//! Analyses of recorded autopilot logs against their own GPS: GPS-denied drift windows, free-INS
//! drift at rest, and the log's IMU and GPS as a reference pair.

pub mod drift;
pub mod reference;
pub mod static_drift;
