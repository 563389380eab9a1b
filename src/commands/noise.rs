//! IMU noise of a static log: `orthonav noise`.

use crate::error::{Result, ServiceError};
use clap::Args;
use std::path::PathBuf;

/// `orthonav noise`.
#[derive(Debug, Args)]
pub struct NoiseArgs {
    /// A static log: MCAP, DataFlash (.bin) or ULog (.ulg).
    pub log: PathBuf,
    /// Output folder for the Allan-deviation plot and report.
    #[arg(long, default_value = "out/noise")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav noise`.
pub fn run(a: &NoiseArgs) -> Result<()> {
    let log = crate::analysis::reference::load_imu_and_gps(&a.log)?;
    let report = orthonav_replay::allan::imu_noise_report(&log.imu)
        .map_err(|e| ServiceError::input(&a.log, e))?;
    crate::analysis::reference::check_at_rest(
        &a.log,
        &log.gps,
        [report.segment_s.0, report.segment_s.1],
    )?;
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    crate::analysis::reference::plot_allan(&a.out.join("allan.png"), &report)?;
    let p = a.out.join("noise.json");
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&report).unwrap_or_default() + "\n",
    )
    .map_err(|e| ServiceError::output(&p, e))?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        println!(
            "{} samples, {:.1} s at {:.1} Hz",
            report.samples, report.duration_s, report.sample_rate_hz
        );
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            let g = &report.gyro[i];
            let acc = &report.accel[i];
            println!(
                "gyro {ax}:  white {:.3e} rad/s/√Hz ({:.3} °/√h), bias instability {:.3e} rad/s at τ {:.1} s",
                g.noise_density,
                report.gyro_arw_deg_per_sqrt_h[i],
                g.bias_instability,
                g.bias_instability_tau_s
            );
            println!(
                "accel {ax}: white {:.3e} m/s²/√Hz ({:.0} µg/√Hz), bias instability {:.3e} m/s² at τ {:.1} s",
                acc.noise_density,
                report.accel_vrw_ug_per_sqrt_hz[i],
                acc.bias_instability,
                acc.bias_instability_tau_s
            );
        }
        println!("outputs {}", a.out.display());
    }
    Ok(())
}
