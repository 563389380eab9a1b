//! Importers of real autopilot logs: ArduPilot DataFlash (`.bin`) and PX4 ULog (`.ulg`).
//!
//! Both importers return the same in-memory [`ImportedLog`]: the primary IMU, the 3-D GPS fixes,
//! barometric altitude, attitude, magnetometer and the autopilot's own position estimate, in the
//! project's units and frames (SI, radians, body FRD, NED), plus an [`ImportReport`] that says what
//! was found, at what rate, what was dropped and where the file was damaged.
//!
//! Time base: every stamp is the autopilot's own boot clock (ArduPilot `TimeUS`/`TimeMS`, PX4
//! ULog `timestamp`, both microseconds or milliseconds since power-on) converted to integer
//! nanoseconds, unshifted. All topics of one log share that clock, so no alignment is needed
//! between them; GPS time (week and time of week, or UTC) is kept per fix in
//! [`ImportedLog::gps_info`].
//!
//! Damage: a truncated or corrupt file never fails the import when at least its header is valid;
//! every complete record before the damage is imported, the parser resynchronises after corrupt
//! bytes where the format allows it, and the first damage is reported with its byte offset in
//! [`ImportReport::damage`].

pub mod dataflash;
pub mod geoid;
pub mod log;
pub mod ulog;

pub use dataflash::import_dataflash;
pub use log::{
    AttitudeSample, AutopilotEstimate, Damage, EstimateOrigin, GpsInfo, ImportError, ImportReport,
    ImportedLog, MagSample, MessageStats,
};
pub use ulog::import_ulog;

use std::path::Path;

/// Import a `.bin` / `.ulg` file, chosen by its magic bytes (then by extension); `progress` gets
/// the fraction of the file parsed, in `[0, 1]`.
pub fn import_file(path: &Path, progress: &mut dyn FnMut(f64)) -> Result<ImportedLog, ImportError> {
    let bytes = std::fs::read(path).map_err(|source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    if bytes.starts_with(ulog::MAGIC) {
        ulog::import_ulog_with_progress(&bytes, progress)
    } else if bytes.starts_with(&dataflash::HEADER) {
        dataflash::import_dataflash_with_progress(&bytes, progress)
    } else {
        match ext.as_deref() {
            Some("ulg") => ulog::import_ulog_with_progress(&bytes, progress),
            Some("bin") => dataflash::import_dataflash_with_progress(&bytes, progress),
            _ => Err(ImportError::UnknownFormat {
                path: path.to_path_buf(),
            }),
        }
    }
}
