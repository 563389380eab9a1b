//! Run on a companion computer: `orthonav live`.

use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::interrupt::stop_flag;
use crate::live::camera::FrameTimes;
use crate::live::outputs::Autopilot;
use crate::live::{self, LiveOptions};
use clap::Args;
use orthonav_replay::{CameraCalibration, LogOrigin};
use std::path::PathBuf;

/// How long to wait for the camera application's calibration.json (s).
const CALIBRATION_WAIT_S: f64 = 30.0;

/// `orthonav live`.
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// The MAVLink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT,
    /// serial:PORT:BAUD or /dev/PORT:BAUD.
    #[arg(long, visible_alias = "mavlink", default_value = "udpin:0.0.0.0:14550")]
    pub connect: String,
    /// Directory the camera application writes frames into (PNG/JPEG, renamed into place; the
    /// exposure in autopilot boot µs in NAME.json, else read from the name by --frame-times).
    #[arg(long, visible_alias = "frames")]
    pub camera_dir: Option<PathBuf>,
    /// What a frame's file name gives: name = its last digits are the exposure (autopilot boot
    /// µs); trigger-seq = they are the image's sequence number, the exposure taken from the
    /// CAMERA_TRIGGER (seq) or CAMERA_FEEDBACK (img_idx) with that number; trigger-order = the
    /// name says nothing, frames take the trigger messages' times in order of arrival.
    #[arg(long, value_enum, default_value = "name")]
    pub frame_times: FrameTimes,
    /// A frame that appears up to S seconds after IMU samples past its exposure is still fused
    /// at its exposure (through the filter's delayed fusion); older, it is dropped and counted.
    /// Also how long a frame waits for its trigger message. Must be below filter.delay_horizon_s.
    /// Overrides the configuration's live.frame_reorder_window_s (default 0.2).
    #[arg(long, value_name = "S")]
    pub frame_reorder_window: Option<f64>,
    /// The camera's calibration (JSON: width, height, fx, fy, cx, cy, distortion,
    /// mount_body_from_camera, vignetting, gamma); default: calibration.json in the camera dir,
    /// waited for up to 30 s.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The local frame's origin `LAT,LON,ALT[,GROUND_ALT]` (degrees, m above the ellipsoid);
    /// default: the first GPS fix, with `[vision] ground_alt_m`.
    #[arg(long, value_name = "LAT,LON,ALT[,GROUND]")]
    pub origin: Option<String>,
    /// Service configuration (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// GPS aids the filter until S seconds after the first IMU sample.
    #[arg(long, value_name = "S")]
    pub gps_denied_after: Option<f64>,
    /// Where the position goes: ardupilot (GPS_INPUT), px4 (ODOMETRY), px4-vpe
    /// (VISION_POSITION_ESTIMATE).
    #[arg(long, value_enum, default_value = "ardupilot")]
    pub autopilot: Autopilot,
    /// Position messages per second.
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// End after S seconds of autopilot time from the first IMU sample.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// End when nothing arrives for S seconds (counted from the first message).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub idle_exit: f64,
    /// Output folder: inputs.mcap (the recording), report.json, trajectory.csv.
    #[arg(long, default_value = "out/live")]
    pub out: PathBuf,
    /// Do not ask for SCHED_FIFO for the threads between the link and the position sent (by
    /// default asked for, and the report says whether it was granted).
    #[arg(long)]
    pub no_realtime: bool,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn parse_origin(text: &str) -> Result<LogOrigin> {
    let bad = || {
        ServiceError::Usage(format!(
            "--origin expects LAT,LON,ALT[,GROUND_ALT] in degrees and metres, got {text:?}"
        ))
    };
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<Result<_>>()?;
    if !(v.len() == 3 || v.len() == 4) || v.iter().any(|x| !x.is_finite()) {
        return Err(bad());
    }
    if v[0].abs() > 90.0 || v[1].abs() > 180.0 {
        return Err(bad());
    }
    Ok(LogOrigin {
        lat_deg: v[0],
        lon_deg: v[1],
        alt_m: v[2],
        ground_alt_m: v.get(3).copied(),
    })
}

/// `orthonav live`.
pub fn run(a: &LiveArgs) -> Result<()> {
    let stop = stop_flag();
    let mut config = ServiceConfig::load(a.config.as_deref())?;
    if let Some(s) = a.gps_denied_after {
        if !(s.is_finite() && s >= 0.0) {
            return Err(ServiceError::Usage(format!(
                "--gps-denied-after must be ≥ 0 s, got {s}"
            )));
        }
        config.aiding.gps_denied_after_s = Some(s);
    }
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 1000.0) {
        return Err(ServiceError::Usage(format!(
            "--rate-hz must be in (0, 1000], got {}",
            a.rate_hz
        )));
    }
    if a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        return Err(ServiceError::Usage("--duration must be > 0 s".into()));
    }
    if let Some(s) = a.frame_reorder_window {
        config.live.frame_reorder_window_s = s;
        config
            .validate()
            .map_err(|what| ServiceError::Usage(format!("--frame-reorder-window {s}: {what}")))?;
    }
    if !(a.idle_exit.is_finite() && a.idle_exit > 0.0) {
        return Err(ServiceError::Usage("--idle-exit must be > 0 s".into()));
    }
    // The camera application may write its calibration as it starts: wait for it a while.
    let waited = std::time::Instant::now();
    let cal_path = loop {
        let found = a.calibration.clone().or_else(|| {
            a.camera_dir
                .as_ref()
                .map(|d| d.join("calibration.json"))
                .filter(|p| p.is_file())
        });
        if found.is_some()
            || a.camera_dir.is_none()
            || waited.elapsed().as_secs_f64() >= CALIBRATION_WAIT_S
            || stop.load(std::sync::atomic::Ordering::Relaxed)
        {
            break found;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let calibration = match &cal_path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ServiceError::input(p, e))?;
            Some(
                serde_json::from_str::<CameraCalibration>(&text)
                    .map_err(|e| ServiceError::input(p, e))?,
            )
        }
        None => None,
    };
    if a.camera_dir.is_some() && calibration.is_none() {
        return Err(ServiceError::Usage(
            "--camera-dir needs the camera's calibration: --calibration FILE.json or \
             calibration.json in the directory"
                .into(),
        ));
    }
    let origin = a.origin.as_deref().map(parse_origin).transpose()?;
    let opts = LiveOptions {
        connect: a.connect.clone(),
        camera_dir: a.camera_dir.clone(),
        frame_times: a.frame_times,
        calibration,
        origin,
        config,
        out: a.out.clone(),
        autopilot: a.autopilot,
        rate_hz: a.rate_hz,
        duration_s: a.duration,
        idle_exit_s: a.idle_exit,
        link_drop_s: 1.0,
        camera_stall_s: 2.0,
        realtime: !a.no_realtime,
        stop,
    };
    let report = live::run(&opts)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).unwrap_or_default()
        );
    } else {
        let s = &report.service;
        println!("ended: {}", report.ended);
        println!(
            "link: {} messages, {} unknown, {} sequence gaps, {} drops; clock offset {} s, jitter p99 {} ms",
            report.link.messages,
            report.link.unknown,
            report.link.sequence_gaps,
            report.link.link_drops,
            report
                .clock
                .offset_s
                .map_or("-".into(), |o| format!("{o:.6}")),
            report
                .clock
                .jitter_ms_p99
                .map_or("-".into(), |j| format!("{j:.3}")),
        );
        println!(
            "camera: {} frames ({} within the reorder window), {} late; positions sent {}; \
             IMU→position latency p99 {} ms",
            report.camera.frames,
            report.camera.reordered,
            report.camera.late,
            report.output.positions_sent,
            report
                .output
                .imu_to_position_ms_p99
                .map_or("-".into(), |j| format!("{j:.3}")),
        );
        println!(
            "recording {} ({} messages); output digest {}",
            report.recording, report.record.messages, s.output_digest
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_parse_or_are_refused() {
        let o = parse_origin("47.1,-99.2,520.5,510").unwrap();
        assert_eq!(o.ground_alt_m, Some(510.0));
        assert!(parse_origin("47.1,-99.2").is_err());
        assert!(parse_origin("147.1,-99.2,0").is_err());
        assert!(parse_origin("a,b,c").is_err());
    }
}
