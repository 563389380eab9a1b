//! GPS-denied drift windows of a log with GPS: `orthonav drift`.

use crate::analysis::drift::{Rms, Spread, drift};
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::pipeline::load_log;
use crate::report::plot;
use clap::Args;
use std::path::PathBuf;

/// `orthonav drift`.
#[derive(Debug, Args)]
pub struct DriftArgs {
    /// An MCAP log with IMU and GPS (e.g. from `orthonav import`).
    pub log: PathBuf,
    /// Length of each GPS-denied window (s).
    #[arg(long, default_value_t = 30.0)]
    pub deny_for: f64,
    /// Spacing of window starts (s).
    #[arg(long, default_value_t = 20.0)]
    pub every: f64,
    /// Service configuration (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder for the plot and report.
    #[arg(long, default_value = "out/drift")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav drift`.
pub fn run(a: &DriftArgs) -> Result<()> {
    if !(a.deny_for.is_finite() && a.deny_for > 0.0 && a.every.is_finite() && a.every > 0.0) {
        return Err(ServiceError::Usage(
            "--deny-for and --every must be > 0 s".into(),
        ));
    }
    let cfg = ServiceConfig::for_log(a.config.as_deref(), &a.log)?;
    let log = load_log(&a.log)?;
    let (mut report, curves) = drift(&cfg, &log, a.deny_for, a.every).map_err(|e| match e {
        ServiceError::Usage(what) => ServiceError::input(&a.log, what),
        other => other,
    })?;
    report.log = a.log.display().to_string();
    report.autopilot_vs_gps_m =
        crate::analysis::reference::autopilot_vs_gps(&a.log)?.map(|rms| Rms { rms });
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    let p = a.out.join("drift.json");
    let text = serde_json::to_string_pretty(&report).unwrap_or_default();
    std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
    let palette = crate::report::plot::SERIES_COLORS;
    let labels: Vec<String> = report
        .per_window
        .iter()
        .map(|w| format!("from {:.0} s", w.start_s))
        .collect();
    let series: Vec<plot::Series<'_>> = curves
        .iter()
        .zip(&labels)
        .enumerate()
        .map(|(i, (c, l))| plot::Series {
            label: l,
            points: c,
            color: palette[i % palette.len()],
        })
        .collect();
    plot::error_plot(
        &a.out.join("drift.png"),
        &plot::ErrorPlot {
            title: "GPS-denied drift per window (against GPS)",
            y_label: "horizontal error (m)",
            series: &series,
            fixes: None,
            mark: None,
        },
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        println!("log                 {}", report.log);
        println!(
            "windows             {} × {:.0} s",
            report.windows, report.deny_for_s
        );
        let d = |x: &Spread| {
            format!(
                "median {:.2} m  p95 {:.2} m  max {:.2} m",
                x.median, x.p95, x.max
            )
        };
        // The marks inside the windows; the window's end has its own line.
        if report.deny_for_s > 10.0 {
            println!("drift at 10 s       {}", d(&report.horizontal_drift_10s_m));
        }
        if report.deny_for_s > 30.0 {
            println!("drift at 30 s       {}", d(&report.horizontal_drift_30s_m));
        }
        println!(
            "drift at end ({:.0} s) {}",
            report.deny_for_s,
            d(&report.horizontal_drift_m)
        );
        println!(
            "aided vs GPS        rms {:.2} m",
            report.aided_horizontal_error_m.rms
        );
        if let Some(r) = report.autopilot_vs_gps_m {
            println!("autopilot vs GPS    rms {:.2} m", r.rms);
        }
        println!("outputs             {}", a.out.display());
    }
    Ok(())
}
