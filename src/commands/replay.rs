//! Replay a log through the service: `orthonav replay`.

use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::interrupt::stop_flag;
use crate::pipeline::{self, DEFAULT_LOG, ReplayOptions};
use crate::service::Pacing;
use clap::Args;
use std::path::PathBuf;

/// `orthonav replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP log (default: the embedded default flight, data/default.mcap).
    pub log: Option<PathBuf>,
    /// Service configuration (TOML); defaults for every field.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// GPS aids the filter until S seconds after the log start (default: right after the
    /// start-up alignment).
    #[arg(long, value_name = "S")]
    pub gps_denied_after: Option<f64>,
    /// Output folder for nav.mcap, trajectory.csv, report.json and the plots.
    #[arg(long, default_value = "out/replay")]
    pub out: PathBuf,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Pace the log against the wall clock; fixes that miss their fusion time are dropped late.
    #[arg(long)]
    pub realtime: bool,
    /// Speed factor of the real-time pacing.
    #[arg(long, default_value_t = 1.0, requires = "realtime")]
    pub speed: f64,
    /// Replay only the first S seconds of the log.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Without vision fixes (INS + baro only).
    #[arg(long)]
    pub no_vision: bool,
    /// Fault injection: replace this fraction of vision fixes by fixes 50–500 m off.
    #[arg(long, value_name = "FRACTION")]
    pub inject_wrong_fixes: Option<f64>,
    /// Fault injection: a camera outage of LEN seconds from START seconds (`START,LEN`).
    #[arg(long, value_name = "START,LEN")]
    pub camera_outage: Option<String>,
    /// Largest random delay added to each vision answer (ms); timing must not change the output.
    #[arg(long, hide = true, default_value_t = 0)]
    pub vision_jitter_ms: u64,
}

fn parse_outage(text: &str) -> Result<(f64, f64)> {
    let bad = || {
        ServiceError::Usage(format!(
            "--camera-outage expects START,LEN in seconds, got {text:?}"
        ))
    };
    let (a, b) = text.split_once(',').ok_or_else(bad)?;
    let start: f64 = a.trim().parse().map_err(|_| bad())?;
    let len: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(start.is_finite() && len.is_finite() && start >= 0.0 && len >= 0.0) {
        return Err(bad());
    }
    Ok((start, len))
}

/// `orthonav replay`.
pub fn run(a: &ReplayArgs) -> Result<()> {
    let log = a.log.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_LOG));
    let mut config = ServiceConfig::for_log(a.config.as_deref(), &log)?;
    if let Some(s) = a.gps_denied_after {
        if !(s.is_finite() && s >= 0.0) {
            return Err(ServiceError::Usage(format!(
                "--gps-denied-after must be ≥ 0 s, got {s}"
            )));
        }
        config.aiding.gps_denied_after_s = Some(s);
    }
    if a.no_vision {
        config.vision.enabled = false;
    }
    if let Some(f) = a.inject_wrong_fixes {
        if !(0.0..=1.0).contains(&f) {
            return Err(ServiceError::Usage(format!(
                "--inject-wrong-fixes must be in 0..=1, got {f}"
            )));
        }
        config.faults.wrong_fix_fraction = f;
    }
    if let Some(o) = &a.camera_outage {
        let (start, len) = parse_outage(o)?;
        config.faults.camera_outage_start_s = Some(start);
        config.faults.camera_outage_s = len;
    }
    config.faults.vision_jitter_max_ms = a.vision_jitter_ms;
    if !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(ServiceError::Usage(format!(
            "--speed must be > 0, got {}",
            a.speed
        )));
    }
    if a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        return Err(ServiceError::Usage("--duration must be > 0 s".into()));
    }
    let opts = ReplayOptions {
        log,
        config,
        out: Some(a.out.clone()),
        pacing: if a.realtime {
            Pacing::RealTime
        } else {
            Pacing::Replay
        },
        speed: a.speed,
        duration_s: a.duration,
        stop: stop_flag(),
        progress: !a.json,
    };
    let report = pipeline::run(&opts)?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        let h = &report.horizontal_error_m;
        let io = &report.ins_only.horizontal_error_m;
        println!("log            {}", report.log);
        let denied = match report.gps_denied_after_s {
            Some(t) => format!("GPS denied from {t:.1} s"),
            None => "GPS not denied before the log's end: no errors after denial".into(),
        };
        println!(
            "duration       {:.1} s, {denied} (errors against {})",
            report.duration_s, report.reference
        );
        println!(
            "horizontal     rms {:.2} m  p95 {:.2} m  max {:.2} m  final {:.2} m",
            h.rms, h.p95, h.max, h.final_m
        );
        println!(
            "INS only       rms {:.2} m  p95 {:.2} m  max {:.2} m  final {:.2} m",
            io.rms, io.p95, io.max, io.final_m
        );
        let f = &report.fixes;
        if report.nav_map.is_none() {
            println!("fixes          none: vision off, or no camera frames in the log");
        } else {
            println!(
                "fixes          {} frames read: {} fused, {} refused by the matcher, \
                 {} rejected by the gate, {} late, {} skipped (before initialisation / \
                 decimation / outage), {} undecided at the log's end",
                f.frames_read,
                f.accepted,
                f.refused_by_matcher,
                f.rejected_by_gate,
                f.dropped_late,
                f.skipped,
                f.undecided_at_end
            );
        }
        let n = &report.nees;
        println!(
            "NEES (3 DOF)   mean {:.2}, {:.1} % inside 95 % bound (north-east {:.2}, {:.1} %; down {:.2}, {:.1} %)",
            n.mean,
            100.0 * n.frac_within_95,
            n.horizontal.mean,
            100.0 * n.horizontal.frac_within_95,
            n.vertical.mean,
            100.0 * n.vertical.frac_within_95
        );
        println!(
            "wall           {:.2} s ({:.0}× real time)",
            report.wall_s, report.realtime_factor
        );
        println!("digest         {}", report.output_digest);
        println!("outputs        {}", a.out.display());
        if let Some(s) = &report.stopped {
            println!("INCOMPLETE     {s}");
        }
    }
    if let Some(s) = &report.stopped {
        return Err(ServiceError::input(
            &opts.log,
            format!(
                "replay incomplete: {s}; outputs of the part processed are in {}",
                a.out.display()
            ),
        ));
    }
    Ok(())
}
