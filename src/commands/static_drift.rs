//! Free-INS drift of a log at rest: `orthonav static-drift`.

use crate::analysis::reference::{ImuAndGps, check_at_rest, load_imu_and_gps};
use crate::analysis::static_drift::{log_latitude, static_drift};
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::report::plot;
use clap::Args;
use plotters::style::RGBColor;
use std::path::PathBuf;

/// `orthonav static-drift`.
#[derive(Debug, Args)]
pub struct StaticDriftArgs {
    /// A log recorded at rest: MCAP, DataFlash (.bin) or ULog (.ulg).
    pub log: PathBuf,
    /// Levelling window at the start of the still stretch (s).
    #[arg(long, default_value_t = 2.0)]
    pub level_s: f64,
    /// Latitude (degrees) for gravity and the Earth rate when the log has neither an origin nor
    /// GPS fixes.
    #[arg(long, default_value_t = 45.0)]
    pub lat_deg: f64,
    /// Service configuration (TOML); only its filter section is used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder for the plot and report.
    #[arg(long, default_value = "out/static-drift")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav static-drift`.
pub fn run(a: &StaticDriftArgs) -> Result<()> {
    if !(a.level_s.is_finite() && a.level_s > 0.0) {
        return Err(ServiceError::Usage("--level-s must be > 0 s".into()));
    }
    if !(a.lat_deg.is_finite() && a.lat_deg.abs() <= 90.0) {
        return Err(ServiceError::Usage("--lat-deg must be within ±90°".into()));
    }
    let cfg = ServiceConfig::for_log(a.config.as_deref(), &a.log)?;
    let ImuAndGps { imu, gps } = load_imu_and_gps(&a.log)?;
    let first_fix = gps.iter().map(|g| g.msg.lat_deg).find(|l| l.is_finite());
    let (lat_deg, lat_source) = match (log_latitude(&a.log), first_fix) {
        (Some(lat), _) => (lat, "log origin"),
        (None, Some(lat)) => (lat, "GPS"),
        (None, None) => (a.lat_deg, "--lat-deg"),
    };
    let (mut report, curves) = static_drift(&imu, a.level_s, lat_deg, cfg.filter)
        .map_err(|what| ServiceError::input(&a.log, what))?;
    check_at_rest(&a.log, &gps, report.still_span_s)?;
    report.log = a.log.display().to_string();
    report.lat_source = lat_source;
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    let p = a.out.join("static_drift.json");
    let text = serde_json::to_string_pretty(&report).unwrap_or_default();
    std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
    let colors = [RGBColor(214, 39, 40), RGBColor(31, 119, 180)];
    let series: Vec<plot::Series<'_>> = report
        .runs
        .iter()
        .zip(&curves)
        .zip(colors)
        .map(|((r, c), color)| plot::Series {
            label: r.start,
            points: c,
            color,
        })
        .collect();
    plot::error_plot(
        &a.out.join("static_drift.png"),
        &plot::ErrorPlot {
            title: "Free-INS drift at rest",
            y_label: "horizontal distance from the start (m)",
            series: &series,
            fixes: None,
            mark: None,
        },
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
        return Ok(());
    }
    let fmt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.2} m"));
    println!("log          {}", report.log);
    println!(
        "IMU          {} samples at {:.1} Hz after {:.1} s of levelling, still from {:.1} to {:.1} s; \
         latitude {:.3}° ({})",
        report.imu_samples,
        report.imu_rate_hz,
        report.level_s,
        report.still_span_s[0],
        report.still_span_s[1],
        report.lat_deg,
        report.lat_source
    );
    for r in &report.runs {
        let cells: Vec<String> = r
            .drift
            .iter()
            .map(|d| format!("{:.0} s: {}", d.after_s, fmt(d.horizontal_m)))
            .collect();
        println!(
            "{:<20} horizontal {}; end ({:.1} s): {}",
            r.start,
            cells.join(", "),
            r.at_end.after_s,
            fmt(r.at_end.horizontal_m)
        );
    }
    println!("report and plot in {}", a.out.display());
    Ok(())
}
