//! Import an autopilot log: `orthonav import`.

use crate::error::{Result, ServiceError};
use clap::Args;
use std::path::PathBuf;

/// `orthonav import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// ArduPilot DataFlash (.bin) or PX4 ULog (.ulg).
    pub log: PathBuf,
    /// The MCAP log to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the import report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav import`.
pub fn run(a: &ImportArgs) -> Result<()> {
    let bar = crate::progress::bar(!a.json, 1000, "import");
    let log = orthonav_replay::import::import_file(&a.log, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .map_err(|e| ServiceError::input(&a.log, e))?;
    bar.finish_and_clear();
    crate::analysis::reference::write_imported(&log, &a.output)?;
    let r = &log.report;
    if a.json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
    } else {
        println!(
            "{} → {}: {} IMU ({}), {} GPS, {} baro, {} autopilot estimates",
            log.source,
            a.output.display(),
            log.imu.len(),
            r.primary_imu.as_deref().unwrap_or("?"),
            log.gps.len(),
            log.baro.len(),
            log.autopilot.len()
        );
        for n in &r.notes {
            println!("  note: {n}");
        }
    }
    if let Some(d) = &r.damage {
        return Err(ServiceError::input(
            &a.log,
            format!(
                "damaged at byte {}: {}; every complete record before it was imported into {}",
                d.byte_offset,
                d.reason,
                a.output.display()
            ),
        ));
    }
    Ok(())
}
