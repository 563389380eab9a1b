//! The INS thread: fixed-rate mechanization and prediction on every IMU sample, GPS and baro
//! aiding, vision requests at exposure times and fusion of their fixes at a deterministic point.

use super::vision::{VisionLink, VisionOutcome, VisionRequest};
use super::{Input, Output, Pacing};
use crate::config::ServiceConfig;
use crate::report::metrics::{Decimated, ErrorStats, NeesAccumulator, RunningError};
use crossbeam_channel::Sender;
use nalgebra::{Matrix2, Matrix3, Rotation3, SMatrix, UnitQuaternion, Vector2, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::state::{ATT, BA, NominalState, POS, VEL};
use orthonav_filter::{InitialState, Navigator, TimeNs, coarse_level};
use orthonav_replay::{
    CameraCalibration, CameraFrame, FixEvent, GpsFix, LogOrigin, NavState, Stamped, TruthPose,
};
use orthonav_vision::camera::{CameraPose, Intrinsics};
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::SearchWindow;
use serde::Serialize;
use std::borrow::Cow;
use std::collections::VecDeque;

/// Counters of everything the INS thread saw, accepted or refused.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counters {
    /// IMU samples integrated.
    pub imu_steps: u64,
    /// IMU samples refused: NaN, infinite or out of range.
    pub imu_invalid: u64,
    /// IMU samples refused because their stamp did not advance.
    pub imu_out_of_order: u64,
    /// IMU gaps longer than the configured maximum (propagated with covariance growth, flagged).
    pub imu_gaps: u64,
    /// GPS fixes fused (before denial).
    pub gps_fused: u64,
    /// GPS fixes rejected by the gate.
    pub gps_rejected: u64,
    /// Resets of position and velocity to GPS after too many rejections in a row.
    pub gps_resets: u64,
    /// GPS or baro samples refused as invalid (NaN, out of range, stamp going backwards).
    pub aiding_invalid: u64,
    /// Baro samples fused.
    pub baro_fused: u64,
    /// Baro samples rejected by the gate.
    pub baro_rejected: u64,
    /// Camera frames seen after initialisation.
    pub frames: u64,
    /// Fixes fused.
    pub fixes_accepted: u64,
    /// Frames the matcher refused (reason in `/nav/fix`).
    pub fixes_refused: u64,
    /// Fixes the filter's gate rejected.
    pub fixes_gated: u64,
    /// Fixes not ready at their fusion time (real-time mode only).
    pub fixes_dropped_late: u64,
    /// Frames skipped before initialisation, by decimation, or in an injected outage.
    pub frames_skipped: u64,
    /// Wrong fixes injected (fault injection).
    pub wrong_fixes_injected: u64,
    /// Injected wrong fixes that the filter fused.
    pub wrong_fixes_fused: u64,
}

/// One epoch of the error time series (for plots and the report).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ErrorSample {
    /// Log time (s).
    pub t_s: f64,
    /// Horizontal error of the aided estimate (m).
    pub horizontal_m: f64,
    /// Vertical error of the aided estimate (m).
    pub vertical_m: f64,
    /// 3σ horizontal bound of the aided estimate (m): 3·sqrt(σN² + σE²).
    pub bound_3sigma_m: f64,
    /// Horizontal error of the INS-only run (m).
    pub ins_only_horizontal_m: f64,
    /// Whether GPS was denied at this epoch (the report's figures use only these).
    pub gps_denied: bool,
    /// Vertical error of the INS-only run (m).
    pub ins_only_vertical_m: f64,
}

/// One published epoch of the tracks: aided estimate, INS-only, reference (local north/east, m).
pub type TrackPoint = ([f64; 2], [f64; 2], Option<[f64; 2]>);

/// What the INS thread hands back at the end of the run.
#[derive(Debug, Clone, Default)]
pub struct InsSummary {
    /// Counters.
    pub counters: Counters,
    /// Error series against the reference, from initialisation on (decimated on long runs).
    pub errors: Decimated<ErrorSample>,
    /// Exact running statistics after denial: aided horizontal, aided vertical, INS-only
    /// horizontal, INS-only vertical; and the aided horizontal error while GPS aided.
    pub running: [RunningError; 5],
    /// Whether the reference is simulated truth (else GPS).
    pub reference_is_truth: bool,
    /// Position NEES (3 DOF) after denial.
    pub nees: NeesAccumulator,
    /// Its horizontal (north, east; 2 DOF) and vertical (1 DOF) parts: the vertical error after
    /// denial is mostly the baro datum's, one draw per flight, so the two are read apart.
    pub nees_horizontal: NeesAccumulator,
    /// Vertical position NEES (1 DOF) after denial.
    pub nees_vertical: NeesAccumulator,
    /// Log time of GPS denial (s), if it happened.
    pub gps_denied_at_s: Option<f64>,
    /// First and last IMU stamps.
    pub time_range: Option<(TimeNs, TimeNs)>,
    /// Exposure times of fused fixes, and of refused/rejected ones (s), and fix positions.
    pub fix_marks: Decimated<(f64, bool, [f64; 2])>,
    /// Local frame origin used.
    pub origin: Option<LogOrigin>,
    /// Track of the aided estimate, INS-only and reference, local north/east (m), at the state rate.
    pub tracks: Decimated<TrackPoint>,
    /// Why the run could not start navigating, if it never did.
    pub not_started: Option<String>,
}

impl InsSummary {
    fn stats(&self, which: usize, denied: bool, f: impl Fn(&ErrorSample) -> f64) -> ErrorStats {
        let sample: Vec<f64> = self
            .errors
            .iter()
            .filter(|e| e.gps_denied == denied)
            .map(f)
            .collect();
        self.running[which].stats(&sample)
    }
    /// Horizontal error statistics of the aided run while GPS was denied.
    pub fn horizontal(&self) -> ErrorStats {
        self.stats(0, true, |e| e.horizontal_m)
    }
    /// Vertical error statistics of the aided run while GPS was denied.
    pub fn vertical(&self) -> ErrorStats {
        self.stats(1, true, |e| e.vertical_m)
    }
    /// Horizontal error statistics of the INS-only run while GPS was denied.
    pub fn ins_only_horizontal(&self) -> ErrorStats {
        self.stats(2, true, |e| e.ins_only_horizontal_m)
    }
    /// Vertical error statistics of the INS-only run while GPS was denied.
    pub fn ins_only_vertical(&self) -> ErrorStats {
        self.stats(3, true, |e| e.ins_only_vertical_m)
    }
    /// Horizontal error statistics while GPS aided the filter.
    pub fn aided_horizontal(&self) -> ErrorStats {
        self.stats(4, false, |e| e.horizontal_m)
    }
}

/// The geometry the vision side needs to turn the estimate into a camera pose on the map.
#[derive(Debug, Clone)]
pub struct MapGeometry {
    /// The navigation map's CRS.
    pub crs: Crs,
    /// Ground elevation above the ellipsoid (m) under the flight (flat ground).
    pub ground_alt_m: Option<f64>,
}

struct PendingFix {
    id: u64,
    exposure: TimeNs,
    due: TimeNs,
    height_m: f64,
    /// How an attitude error at the exposure moves the fix (m/rad).
    att_m_per_rad: SMatrix<f64, 2, 3>,
}

/// `∂fix/∂δθ` of a camera fix: the matcher projects the frame with the estimated attitude, so a
/// true attitude `Exp(δθ)·R̂` moves the ground point seen along the optical axis `d̂` (local NED)
/// and with it the fix: `z − p = h·(d/d_D − d̂/d̂_D)` horizontally, linearised at `δθ = 0`.
pub fn camera_fix_attitude_jacobian(
    optical_axis_ned: &Vector3<f64>,
    height_agl_m: f64,
) -> SMatrix<f64, 2, 3> {
    let d = optical_axis_ned;
    let dz = d.z;
    if dz.abs() < 1e-3 {
        return SMatrix::zeros();
    }
    let jf = nalgebra::Matrix2x3::new(
        1.0 / dz,
        0.0,
        -d.x / (dz * dz),
        0.0,
        1.0 / dz,
        -d.y / (dz * dz),
    );
    -(jf * d.cross_matrix()) * height_agl_m
}

/// How many camera fixes share the error of one exposed at `t`, the last fused one at `last`:
/// consecutive frames see mostly the same ground against the same map, so their errors are
/// correlated over `correlation_s`. For an exponentially correlated error sampled every `Δt ≪ τ`,
/// the samples over a long span carry the information of one independent sample per `2τ`, so
/// each counts as `Δt / 2τ` of one (at least one whole after a gap).
fn shared_error_count(last: Option<TimeNs>, t: TimeNs, correlation_s: f64) -> f64 {
    match last {
        Some(l) if correlation_s > 0.0 => {
            let dt_s = (t - l).as_secs_f64().max(1e-3);
            (2.0 * correlation_s / dt_s).max(1.0)
        }
        _ => 1.0,
    }
}

/// The baro datum: the offset from baro altitude to GPS height, averaged while GPS aids the
/// filter, and the uncertainty of that average. Once GPS is denied every baro height carries the
/// same offset error, which no number of baro samples averages down, so it is added to the
/// reported vertical variance instead of being hidden in the filter's.
#[derive(Debug, Clone, Copy, Default)]
struct BaroDatum {
    sum_m: f64,
    sum_sq_m2: f64,
    n: u32,
    /// Distinct GPS fixes behind the pairs (several baro samples pair with one fix).
    gps_fixes: u32,
    last_gps: Option<TimeNs>,
}

impl BaroDatum {
    fn add(&mut self, gps_t: TimeNs, gps_minus_baro_m: f64) {
        self.sum_m += gps_minus_baro_m;
        self.sum_sq_m2 += gps_minus_baro_m * gps_minus_baro_m;
        self.n += 1;
        if self.last_gps != Some(gps_t) {
            self.last_gps = Some(gps_t);
            self.gps_fixes += 1;
        }
    }

    fn offset_m(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum_m / f64::from(self.n))
    }

    /// Variance of the offset (m²): the pairs' scatter over the number of independent GPS fixes.
    fn variance_m2(&self) -> f64 {
        if self.n < 2 {
            return 0.0;
        }
        let n = f64::from(self.n);
        let mean = self.sum_m / n;
        let scatter = (self.sum_sq_m2 / n - mean * mean).max(0.0) * n / (n - 1.0);
        scatter / f64::from(self.gps_fixes.max(1))
    }
}

struct Aligned {
    nav: Navigator,
    ins_only: Navigator,
    frame: LocalFrame,
    denied_at: TimeNs,
    /// Start of the in-flight alignment.
    aligned_from: TimeNs,
}

/// The INS loop. Single-threaded and deterministic: [`NavLoop::handle`] consumes the log's messages
/// in order; vision goes through a [`VisionLink`].
pub struct NavLoop {
    cfg: ServiceConfig,
    pacing: Pacing,
    geometry: Option<MapGeometry>,
    out: Option<Sender<Output>>,
    origin: Option<LogOrigin>,
    intrinsics: Option<(Intrinsics, Rotation3<f64>)>,
    state: Option<Aligned>,
    last_imu: Option<TimeNs>,
    first_imu: Option<TimeNs>,
    level_sum: Vector3<f64>,
    level_n: u32,
    level_start: Option<TimeNs>,
    first_gps: Option<Stamped<GpsFix>>,
    last_gps_t: Option<TimeNs>,
    last_baro_t: Option<TimeNs>,
    baro_datum: BaroDatum,
    /// Exposure of the last fused camera fix: fixes closer together share their error.
    last_fused_fix: Option<TimeNs>,
    last_gps_alt: Option<(TimeNs, f64)>,
    waiting_frames: VecDeque<(u64, Stamped<CameraFrame>)>,
    pending: VecDeque<PendingFix>,
    next_frame_id: u64,
    frame_counter: u64,
    /// Frames in a row the matcher refused or the gate rejected: the search window doubles with
    /// each (up to `max_radius_m`), so a filter that lost the map finds it again.
    misses_in_a_row: u32,
    /// GPS fixes in a row rejected by the gate.
    gps_rejects_in_a_row: u32,
    /// GPS and baro messages stamped after the filter's time (real logs: between IMU samples).
    early_aiding: VecDeque<Input>,
    next_publish: TimeNs,
    publish_period: TimeNs,
    reference: VecDeque<(TimeNs, Geodetic)>,
    summary: InsSummary,
}

/// A navigator restarted at its own time with position (and velocity) from GPS, keeping its
/// attitude and accelerometer bias, with the given 1σ (position per axis, velocity, tilt, yaw).
fn reset_to_gps(
    nav: &Navigator,
    pos: Vector3<f64>,
    vel: Option<Vector3<f64>>,
    sigmas: ([f64; 3], f64, f64, f64),
) -> Navigator {
    let (sp, sv, tilt, yaw) = sigmas;
    let p = nav.covariance();
    let sd = |i: usize| p[(i, i)].max(0.0).sqrt();
    let n = nav.nominal();
    let nominal = NominalState {
        pos_ned_m: pos,
        vel_ned_m_s: vel.unwrap_or(n.vel_ned_m_s),
        ..*n
    };
    let init = InitialState {
        nominal,
        sigma_pos_ned_m: sp,
        sigma_vel_ned_m_s: [sv; 3],
        sigma_att_rad: [
            sd(ATT.start).max(tilt),
            sd(ATT.start + 1).max(tilt),
            sd(ATT.start + 2).max(yaw),
        ],
        sigma_accel_bias_m_s2: [sd(BA.start), sd(BA.start + 1), sd(BA.start + 2)],
    };
    Navigator::new(*nav.frame(), nav.time(), init, *nav.config())
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A reproducible pseudo-random number in [0, 1) from a seed and an index (SplitMix64).
fn unit_hash(seed: u64, index: u64) -> f64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

impl NavLoop {
    /// A loop publishing to `out` (`None`: summary only); `geometry` is `None` when there is no
    /// map (no vision aiding).
    pub fn new(
        cfg: ServiceConfig,
        pacing: Pacing,
        geometry: Option<MapGeometry>,
        out: Option<Sender<Output>>,
    ) -> Self {
        let period = TimeNs::from_secs_f64(1.0 / cfg.output.state_rate_hz);
        NavLoop {
            cfg,
            pacing,
            geometry,
            out,
            origin: None,
            intrinsics: None,
            state: None,
            last_imu: None,
            first_imu: None,
            level_sum: Vector3::zeros(),
            level_n: 0,
            level_start: None,
            first_gps: None,
            last_gps_t: None,
            last_baro_t: None,
            baro_datum: BaroDatum::default(),
            last_fused_fix: None,
            last_gps_alt: None,
            waiting_frames: VecDeque::new(),
            pending: VecDeque::new(),
            next_frame_id: 0,
            frame_counter: 0,
            misses_in_a_row: 0,
            gps_rejects_in_a_row: 0,
            early_aiding: VecDeque::new(),
            next_publish: TimeNs::ZERO,
            publish_period: period,
            reference: VecDeque::new(),
            summary: InsSummary {
                nees: NeesAccumulator::new(3),
                nees_horizontal: NeesAccumulator::new(2),
                nees_vertical: NeesAccumulator::new(1),
                ..Default::default()
            },
        }
    }

    /// Reserves room in the summary's series for a run of `imu_steps` IMU steps, `reference`
    /// reference samples (truth or GPS) and `frames` camera frames, so that a real-time loop does
    /// not grow them on the INS thread (`orthonav bench-loop` calls it before a lap starts).
    pub fn reserve_series(&mut self, imu_steps: usize, reference: usize, frames: usize) {
        self.summary.tracks.reserve(imu_steps);
        self.summary.errors.reserve(reference);
        self.summary.fix_marks.reserve(frames);
        self.reference.reserve(reference.min(1024));
    }

    /// Consumes one log message. Returns `false` when the output side has gone away.
    pub fn handle(&mut self, input: Input, vision: &mut dyn VisionLink) -> bool {
        match input {
            Input::Origin(o) => {
                if self.origin.is_none() {
                    self.origin = Some(o);
                }
            }
            Input::Calibration(c) => self.set_calibration(&c),
            Input::Imu(m) => return self.imu(m, vision),
            // Aiding stamped after the filter's time waits for the IMU step that reaches it.
            Input::Baro(_) | Input::Gps(_) if self.is_ahead(&input) => {
                self.early_aiding.push_back(input)
            }
            Input::Baro(m) => self.baro(m.t, m.msg.pressure_alt_m),
            Input::Gps(m) => self.gps(m),
            Input::Frame(m) => self.frame(m),
            Input::Truth(m) => self.truth(m),
        }
        true
    }

    fn set_calibration(&mut self, c: &CameraCalibration) {
        let mut intr = c.intrinsics();
        if !self.cfg.vision.flat_field {
            intr.vignetting = 0.0;
        }
        if let Err(e) = intr.validate() {
            // Without a calibration the frames are skipped (counted in `frames_skipped`).
            tracing::warn!("/camera/calibration refused: {e}");
            self.intrinsics = None;
            return;
        }
        tracing::info!(
            "camera {}×{} px, fx {:.1} fy {:.1} px; vignetting {} (gamma {}){}",
            intr.width,
            intr.height,
            intr.fx,
            intr.fy,
            c.vignetting,
            c.gamma,
            match (c.vignetting == 0.0, self.cfg.vision.flat_field) {
                (true, _) => "",
                (false, true) => ", divided out before matching",
                (false, false) => ", not divided out (vision.flat_field = false)",
            }
        );
        let [w, x, y, z] = c.mount_body_from_camera;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        self.intrinsics = Some((intr, q.to_rotation_matrix()));
    }

    fn imu(&mut self, m: Stamped<orthonav_replay::ImuSample>, vision: &mut dyn VisionLink) -> bool {
        let s = m.msg;
        let plausible = finite3(&s.gyro_rad_s)
            && finite3(&s.accel_m_s2)
            && s.gyro_rad_s.iter().all(|w| w.abs() < 50.0)
            && s.accel_m_s2.iter().all(|a| a.abs() < 2000.0);
        if !plausible {
            self.summary.counters.imu_invalid += 1;
            return true;
        }
        if let Some(last) = self.last_imu
            && m.t <= last
        {
            self.summary.counters.imu_out_of_order += 1;
            return true;
        }
        self.first_imu.get_or_insert(m.t);
        self.last_imu = Some(m.t);
        let gyro = Vector3::from(s.gyro_rad_s);
        let accel = Vector3::from(s.accel_m_s2);
        if self.state.is_none() {
            // Coarse levelling: average the specific force over the last `leveling_s`.
            let window = TimeNs::from_secs_f64(self.cfg.aiding.leveling_s);
            match self.level_start {
                Some(t0) if m.t - t0 <= window => {}
                _ => {
                    self.level_start = Some(m.t);
                    self.level_sum = Vector3::zeros();
                    self.level_n = 0;
                }
            }
            self.level_sum += accel;
            self.level_n += 1;
            return true;
        }
        self.fuse_due_fixes(m.t, vision);
        let Some(st) = self.state.as_mut() else {
            return true;
        };
        match st.nav.predict(m.t, gyro, accel) {
            Ok(()) => self.summary.counters.imu_steps += 1,
            Err(e) => {
                tracing::warn!("IMU sample at {}: {e}", m.t);
                self.summary.counters.imu_gaps += 1;
            }
        }
        let _ = st.ins_only.predict(m.t, gyro, accel);
        self.apply_early_aiding();
        self.check_alignment(m.t);
        self.dispatch_frames(m.t, vision);
        self.evaluate_reference();
        if m.t >= self.next_publish {
            self.next_publish = m.t + self.publish_period;
            return self.publish(m.t);
        }
        true
    }

    fn nav_state(
        frame: &LocalFrame,
        n: &NominalState,
        p: &orthonav_filter::state::Covariance,
    ) -> NavState {
        let g = frame.to_geodetic(&n.pos_ned_m);
        let q = n.q_ned_body.quaternion();
        let sd = |i: usize| p[(i, i)].max(0.0).sqrt();
        NavState {
            lat_deg: g.lat_rad.to_degrees(),
            lon_deg: g.lon_rad.to_degrees(),
            alt_m: g.height_m,
            pos_ned_m: n.pos_ned_m.into(),
            vel_ned_m_s: n.vel_ned_m_s.into(),
            q_ned_body: [q.w, q.i, q.j, q.k],
            accel_bias_m_s2: n.accel_bias_m_s2.into(),
            sigma_pos_ned_m: [sd(POS.start), sd(POS.start + 1), sd(POS.start + 2)],
            sigma_vel_ned_m_s: [sd(VEL.start), sd(VEL.start + 1), sd(VEL.start + 2)],
            sigma_att_rad: [sd(6), sd(7), sd(8)],
        }
    }

    /// The covariance the service reports: the filter's, plus the baro datum's variance on the
    /// vertical once GPS is denied and the baro is the only height reference.
    fn reported_covariance(&self, st: &Aligned, t: TimeNs) -> orthonav_filter::state::Covariance {
        let mut p = *st.nav.covariance();
        if self.cfg.aiding.use_baro && t >= st.denied_at {
            p[(POS.start + 2, POS.start + 2)] += self.baro_datum.variance_m2();
        }
        p
    }

    fn publish(&mut self, t: TimeNs) -> bool {
        let Some(st) = self.state.as_ref() else {
            return true;
        };
        let cov = self.reported_covariance(st, t);
        let state = Self::nav_state(&st.frame, st.nav.nominal(), &cov);
        let ins = st.ins_only.nominal().pos_ned_m;
        let reference = self.reference.back().map(|(_, g)| {
            let p = st.frame.to_ned(g);
            [p.x, p.y]
        });
        self.summary.tracks.push((
            [state.pos_ned_m[0], state.pos_ned_m[1]],
            [ins.x, ins.y],
            reference,
        ));
        self.send(Output::State(Stamped::new(t, state)))
    }

    /// Without an explicit denial time, GPS is denied once the in-flight alignment is done: at
    /// least `alignment_s` of GPS aiding and a heading 1σ below `aligned_yaw_sigma_rad` (heading
    /// is observable from position aiding only through accelerations, i.e. after a turn), or
    /// `max_alignment_s` at the latest.
    fn check_alignment(&mut self, t: TimeNs) {
        let a = &self.cfg.aiding;
        let Some(st) = self.state.as_mut() else {
            return;
        };
        if a.gps_denied_after_s.is_some() || st.denied_at != TimeNs(i64::MAX) {
            return;
        }
        let aided_s = (t - st.aligned_from).as_secs_f64();
        let yaw_sigma = st.nav.covariance()[(ATT.start + 2, ATT.start + 2)]
            .max(0.0)
            .sqrt();
        if (aided_s >= a.alignment_s && yaw_sigma <= a.aligned_yaw_sigma_rad)
            || aided_s >= a.max_alignment_s
        {
            st.denied_at = t;
            self.summary.gps_denied_at_s = Some(t.as_secs_f64());
            tracing::info!(
                "aligned after {aided_s:.1} s of GPS aiding (heading 1σ {:.2}°): GPS denied from {t}",
                yaw_sigma.to_degrees()
            );
        }
    }

    /// Whether an aiding message is stamped after the filter's current time.
    fn is_ahead(&self, input: &Input) -> bool {
        match (self.state.as_ref(), input.stamp()) {
            (Some(st), Some(t)) => t > st.nav.time(),
            _ => false,
        }
    }

    /// Applies the waiting aiding messages the filter has reached, in their order.
    fn apply_early_aiding(&mut self) {
        let Some(now) = self.state.as_ref().map(|s| s.nav.time()) else {
            return;
        };
        while self
            .early_aiding
            .front()
            .is_some_and(|i| i.stamp().is_some_and(|t| t <= now))
        {
            match self.early_aiding.pop_front() {
                Some(Input::Baro(m)) => self.baro(m.t, m.msg.pressure_alt_m),
                Some(Input::Gps(m)) => self.gps(m),
                _ => {}
            }
        }
    }

    fn send(&self, m: Output) -> bool {
        self.out.as_ref().is_none_or(|o| o.send(m).is_ok())
    }

    fn gps(&mut self, m: Stamped<GpsFix>) {
        let g = m.msg;
        let valid = g.lat_deg.is_finite()
            && g.lon_deg.is_finite()
            && g.alt_m.is_finite()
            && g.lat_deg.abs() <= 90.0
            && g.lon_deg.abs() <= 180.0
            && g.alt_m.abs() < 100_000.0
            && g.sigma_horizontal_m.is_finite()
            && g.sigma_vertical_m.is_finite();
        if !valid || self.last_gps_t.is_some_and(|t| m.t <= t) {
            self.summary.counters.aiding_invalid += 1;
            return;
        }
        self.last_gps_t = Some(m.t);
        let geo = Geodetic::from_degrees(g.lat_deg, g.lon_deg, g.alt_m);
        if !self.summary.reference_is_truth {
            self.reference.push_back((m.t, geo));
        }
        self.last_gps_alt = Some((m.t, g.alt_m));
        if self.state.is_none() {
            self.try_initialise(m);
            return;
        }
        let Some(st) = self.state.as_mut() else {
            return;
        };
        if m.t >= st.denied_at {
            return;
        }
        let pos = st.frame.to_ned(&geo);
        let sh = g.sigma_horizontal_m.max(self.cfg.aiding.gps_min_sigma_m);
        let sv = g.sigma_vertical_m.max(self.cfg.aiding.gps_min_sigma_m);
        let cov = Matrix3::from_diagonal(&Vector3::new(sh * sh, sh * sh, sv * sv));
        let vel = g.vel_ned_m_s.filter(finite3).map(Vector3::from);
        match st.nav.fuse_position(m.t, pos, cov) {
            Ok(r) if r.accepted => {
                self.summary.counters.gps_fused += 1;
                self.gps_rejects_in_a_row = 0;
            }
            Ok(_) => {
                self.summary.counters.gps_rejected += 1;
                self.gps_rejects_in_a_row += 1;
            }
            Err(e) => tracing::warn!("GPS fix at {}: {e}", m.t),
        }
        let _ = st.ins_only.fuse_position(m.t, pos, cov);
        let a = &self.cfg.aiding;
        if self.gps_rejects_in_a_row >= a.gps_reset_after_rejections {
            // The estimate has left GPS for good: reset position (and velocity) to GPS, as EKF2
            // does after its rejection timeout, and count it.
            tracing::warn!(
                "{} GPS fixes rejected in a row: position reset to GPS at {}",
                self.gps_rejects_in_a_row,
                m.t
            );
            let sigmas = (
                [sh, sh, sv],
                a.init_sigma_vel_m_s,
                a.init_sigma_tilt_rad,
                a.init_sigma_yaw_rad,
            );
            st.nav = reset_to_gps(&st.nav, pos, vel, sigmas);
            st.ins_only = reset_to_gps(&st.ins_only, pos, vel, sigmas);
            self.gps_rejects_in_a_row = 0;
            self.summary.counters.gps_resets += 1;
            return;
        }
        if let Some(v) = g.vel_ned_m_s.filter(finite3) {
            let sv = self.cfg.aiding.gps_velocity_sigma_m_s;
            let cov = Matrix3::identity() * (sv * sv);
            let _ = st.nav.fuse_velocity(m.t, Vector3::from(v), cov);
            let _ = st.ins_only.fuse_velocity(m.t, Vector3::from(v), cov);
        }
    }

    fn try_initialise(&mut self, m: Stamped<GpsFix>) {
        let Some(t_imu) = self.last_imu else { return };
        if self.level_n == 0 {
            return;
        }
        let Some(first) = self.first_gps.clone() else {
            self.first_gps = Some(m);
            return;
        };
        let dt = (m.t - first.t).as_secs_f64();
        if dt < 1.0 && m.msg.vel_ned_m_s.is_none() {
            return;
        }
        let origin = *self.origin.get_or_insert(LogOrigin {
            lat_deg: first.msg.lat_deg,
            lon_deg: first.msg.lon_deg,
            alt_m: first.msg.alt_m,
            ground_alt_m: None,
        });
        self.summary.origin = Some(origin);
        let frame = LocalFrame::new(Geodetic::from_degrees(
            origin.lat_deg,
            origin.lon_deg,
            origin.alt_m,
        ));
        let p1 = frame.to_ned(&Geodetic::from_degrees(
            first.msg.lat_deg,
            first.msg.lon_deg,
            first.msg.alt_m,
        ));
        let p2 = frame.to_ned(&Geodetic::from_degrees(
            m.msg.lat_deg,
            m.msg.lon_deg,
            m.msg.alt_m,
        ));
        let vel = match m.msg.vel_ned_m_s {
            Some(v) if finite3(&v) => Vector3::from(v),
            _ => (p2 - p1) / dt,
        };
        let mean_accel = self.level_sum / f64::from(self.level_n);
        let (roll, pitch) = coarse_level(mean_accel);
        let speed_h = vel.x.hypot(vel.y);
        let a = &self.cfg.aiding;
        let (yaw, sigma_yaw) = if speed_h > 3.0 {
            (vel.y.atan2(vel.x), a.init_sigma_yaw_rad)
        } else {
            (0.0, std::f64::consts::FRAC_PI_2)
        };
        let sh = m.msg.sigma_horizontal_m.max(a.gps_min_sigma_m);
        let sv = m.msg.sigma_vertical_m.max(a.gps_min_sigma_m);
        let nominal = NominalState {
            pos_ned_m: p2,
            vel_ned_m_s: vel,
            q_ned_body: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            accel_bias_m_s2: Vector3::zeros(),
        };
        let init = InitialState {
            nominal,
            sigma_pos_ned_m: [sh, sh, sv],
            sigma_vel_ned_m_s: [a.init_sigma_vel_m_s; 3],
            sigma_att_rad: [a.init_sigma_tilt_rad, a.init_sigma_tilt_rad, sigma_yaw],
            sigma_accel_bias_m_s2: [a.init_sigma_accel_bias_m_s2; 3],
        };
        let t0 = t_imu;
        // An explicit denial time is kept; otherwise GPS is denied when the alignment is done
        // (see `check_alignment`), and until then the planned time is "never".
        let denied_at = match a.gps_denied_after_s {
            Some(s) => self.first_imu.unwrap_or(t0) + TimeNs::from_secs_f64(s),
            None => TimeNs(i64::MAX),
        };
        tracing::info!(
            "initialised at {t0}: roll {:.2}° pitch {:.2}° yaw {:.1}° speed {:.1} m/s",
            roll.to_degrees(),
            pitch.to_degrees(),
            yaw.to_degrees(),
            vel.norm()
        );
        let nav = Navigator::new(frame, t0, init, self.cfg.filter);
        let ins_only = Navigator::new(frame, t0, init, self.cfg.filter);
        if a.gps_denied_after_s.is_some() {
            self.summary.gps_denied_at_s = Some(denied_at.as_secs_f64());
        }
        self.state = Some(Aligned {
            nav,
            ins_only,
            frame,
            denied_at,
            aligned_from: t0,
        });
        self.next_publish = t0;
    }

    fn baro(&mut self, t: TimeNs, alt_m: f64) {
        if !alt_m.is_finite() || alt_m.abs() > 100_000.0 || self.last_baro_t.is_some_and(|l| t <= l)
        {
            self.summary.counters.aiding_invalid += 1;
            return;
        }
        self.last_baro_t = Some(t);
        let Some(st) = self.state.as_mut() else {
            return;
        };
        // Calibrate the baro offset against GPS height while GPS aids the filter.
        if t < st.denied_at
            && let Some((tg, h)) = self.last_gps_alt
            && (t - tg).as_secs_f64().abs() < 0.5
        {
            self.baro_datum.add(tg, h - alt_m);
        }
        let Some(offset) = self.baro_datum.offset_m() else {
            return;
        };
        if !self.cfg.aiding.use_baro {
            return;
        }
        let here = st.frame.to_geodetic(&st.nav.nominal().pos_ned_m);
        let measured = Geodetic {
            height_m: alt_m + offset,
            ..here
        };
        let down = st.frame.to_ned(&measured).z;
        let var = self.cfg.aiding.baro_sigma_m.powi(2);
        match st.nav.fuse_height(t, down, var) {
            Ok(r) if r.accepted => self.summary.counters.baro_fused += 1,
            Ok(_) => self.summary.counters.baro_rejected += 1,
            Err(e) => tracing::debug!("baro at {t}: {e}"),
        }
        let here_ins = st.frame.to_geodetic(&st.ins_only.nominal().pos_ned_m);
        let down_ins = st
            .frame
            .to_ned(&Geodetic {
                height_m: alt_m + offset,
                ..here_ins
            })
            .z;
        let _ = st.ins_only.fuse_height(t, down_ins, var);
    }

    fn frame(&mut self, m: Stamped<CameraFrame>) {
        if !self.cfg.vision.enabled || self.geometry.is_none() {
            return;
        }
        if self.state.is_none() || self.intrinsics.is_none() {
            self.summary.counters.frames_skipped += 1;
            return;
        }
        self.frame_counter += 1;
        let decimated =
            !(self.frame_counter - 1).is_multiple_of(u64::from(self.cfg.vision.frame_decimation));
        let f = &self.cfg.faults;
        let in_outage = f.camera_outage_start_s.is_some_and(|s| {
            let t = m.t.as_secs_f64();
            t >= s && t < s + f.camera_outage_s
        });
        if decimated || in_outage {
            self.summary.counters.frames_skipped += 1;
            return;
        }
        self.summary.counters.frames += 1;
        let id = self.next_frame_id;
        self.next_frame_id += 1;
        self.waiting_frames.push_back((id, m));
    }

    /// Sends every frame whose exposure the filter has reached to the vision thread, with the
    /// estimate at the exposure time.
    fn dispatch_frames(&mut self, now: TimeNs, vision: &mut dyn VisionLink) {
        while self.waiting_frames.front().is_some_and(|(_, f)| f.t <= now) {
            let Some((id, frame)) = self.waiting_frames.pop_front() else {
                break;
            };
            let (Some(st), Some(geom), Some((intr, mount))) = (
                self.state.as_ref(),
                self.geometry.as_ref(),
                self.intrinsics.as_ref(),
            ) else {
                continue;
            };
            let Some((nominal, cov)) = st.nav.state_at(frame.t) else {
                self.summary.counters.frames_skipped += 1;
                continue;
            };
            let g = st.frame.to_geodetic(&nominal.pos_ned_m);
            let (east, north) = geom.crs.from_geodetic(g.lat_rad, g.lon_rad);
            let ground = geom
                .ground_alt_m
                .or(self.origin.and_then(|o| o.ground_alt_m))
                .unwrap_or(0.0);
            let gamma = geom.crs.grid_convergence_rad(east, north);
            let r_grid_local = Rotation3::from_axis_angle(&Vector3::z_axis(), -gamma)
                * Rotation3::from_matrix_unchecked(
                    st.frame.r_local_from_ned_at(&nominal.pos_ned_m).transpose(),
                );
            let r_grid_cam = r_grid_local * nominal.q_ned_body.to_rotation_matrix() * mount;
            let pose = CameraPose {
                east_m: east,
                north_m: north,
                height_agl_m: g.height_m - ground,
                r_grid_cam,
            };
            let sn = cov[(POS.start, POS.start)].max(0.0).sqrt();
            let se = cov[(POS.start + 1, POS.start + 1)].max(0.0).sqrt();
            let v = &self.cfg.vision;
            let growth = f64::from(1u32 << self.misses_in_a_row.min(4));
            let radius =
                (v.search_k_sigma * sn.max(se) * growth).clamp(v.min_radius_m, v.max_radius_m);
            let window = SearchWindow {
                sigma_east_m: se.max(radius / 3.0),
                sigma_north_m: sn.max(radius / 3.0),
                radius_m: radius,
            };
            let due = frame.t + TimeNs::from_secs_f64(self.cfg.vision.fusion_delay_s);
            let request = VisionRequest {
                id,
                exposure: frame.t,
                frame: frame.msg,
                intrinsics: *intr,
                prior: pose,
                window,
            };
            let axis = nominal.q_ned_body * (mount * Vector3::z());
            let att_m_per_rad = camera_fix_attitude_jacobian(&axis, g.height_m - ground);
            if vision.submit(request) {
                self.pending.push_back(PendingFix {
                    id,
                    exposure: frame.t,
                    due,
                    height_m: g.height_m,
                    att_m_per_rad,
                });
            }
        }
    }

    /// Fuses, at their exposure times, the fixes whose fusion time has come before `now`. Their
    /// events are stamped when decided: `now`, or the last IMU step at the end of a run.
    fn fuse_due_fixes(&mut self, now: TimeNs, vision: &mut dyn VisionLink) {
        let decided = self.last_imu.map_or(now, |l| l.min(now));
        while self.pending.front().is_some_and(|p| p.due <= now) {
            let Some(p) = self.pending.pop_front() else {
                break;
            };
            let wait = self.pacing == Pacing::Replay;
            let Some(result) = vision.collect(p.id, wait) else {
                self.summary.counters.fixes_dropped_late += 1;
                let event = FixEvent::unmatched(
                    p.exposure,
                    Some(Cow::Borrowed("late: not ready at its fusion time")),
                );
                self.summary
                    .fix_marks
                    .push((p.exposure.as_secs_f64(), false, [f64::NAN; 2]));
                self.send(Output::Fix(Stamped::new(decided, event)));
                continue;
            };
            let event = self.fuse_fix(&p, result.outcome);
            self.misses_in_a_row = if event.fused {
                0
            } else {
                self.misses_in_a_row.saturating_add(1)
            };
            let at = event.north_east_m.unwrap_or([f64::NAN; 2]);
            self.summary
                .fix_marks
                .push((p.exposure.as_secs_f64(), event.fused, at));
            self.send(Output::Fix(Stamped::new(decided, event)));
        }
    }

    fn fuse_fix(&mut self, p: &PendingFix, outcome: VisionOutcome) -> FixEvent {
        let mut event = FixEvent::unmatched(p.exposure, None);
        let (mut fix, score) = match outcome {
            VisionOutcome::Fix {
                east_m,
                north_m,
                cov_en_m2,
                score,
            } => ((east_m, north_m, cov_en_m2), score),
            VisionOutcome::Refused(reason) => {
                self.summary.counters.fixes_refused += 1;
                event.reason = Some(Cow::Owned(reason));
                return event;
            }
        };
        event.matched = true;
        event.score = Some(score);
        let f = &self.cfg.faults;
        let injected =
            f.wrong_fix_fraction > 0.0 && unit_hash(f.seed, 2 * p.id) < f.wrong_fix_fraction;
        if injected {
            let dist = 50.0 + 450.0 * unit_hash(f.seed, 2 * p.id + 1);
            let dir = std::f64::consts::TAU * unit_hash(f.seed ^ 0xA5A5, p.id);
            fix.0 += dist * dir.sin();
            fix.1 += dist * dir.cos();
            self.summary.counters.wrong_fixes_injected += 1;
        }
        let (Some(st), Some(geom)) = (self.state.as_mut(), self.geometry.as_ref()) else {
            return event;
        };
        // Map grid (east, north) → local (north, east), with the Jacobian for the covariance.
        let to_local = |e: f64, n: f64| {
            let (lat, lon) = geom.crs.to_geodetic(e, n);
            let v = st.frame.to_ned(&Geodetic {
                lat_rad: lat,
                lon_rad: lon,
                height_m: p.height_m,
            });
            Vector2::new(v.x, v.y)
        };
        let z = to_local(fix.0, fix.1);
        let j = nalgebra::Matrix2::from_columns(&[
            to_local(fix.0 + 1.0, fix.1) - z,
            to_local(fix.0, fix.1 + 1.0) - z,
        ]);
        let c = fix.2;
        let cov_en = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
        let floor = self.cfg.vision.min_sigma_m.powi(2);
        let cov = j * cov_en * j.transpose() + Matrix2::identity() * floor;
        event.north_east_m = Some([z.x, z.y]);
        event.sigma_north_east_m = Some([cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt()]);
        let r_inflation = shared_error_count(
            self.last_fused_fix,
            p.exposure,
            self.cfg.vision.fix_error_correlation_s,
        );
        match st.nav.fuse_horizontal_position_coupled(
            p.exposure,
            z,
            cov,
            p.att_m_per_rad,
            r_inflation,
        ) {
            Ok(r) => {
                event.innovation_m = Some([r.innovation[0], r.innovation[1]]);
                event.test_ratio = Some(r.test_ratio);
                event.fused = r.accepted;
                if r.accepted {
                    self.last_fused_fix = Some(p.exposure);
                    self.summary.counters.fixes_accepted += 1;
                    if injected {
                        self.summary.counters.wrong_fixes_fused += 1;
                    }
                } else {
                    self.summary.counters.fixes_gated += 1;
                    // The ratio itself is in `test_ratio`.
                    event.reason = Some(Cow::Borrowed("gate: test ratio > 1"));
                }
            }
            Err(e) => {
                self.summary.counters.fixes_gated += 1;
                tracing::debug!("fix at {} {e}", p.exposure);
                event.reason = Some(Cow::Borrowed(e.summary()));
            }
        }
        event
    }

    fn truth(&mut self, m: Stamped<TruthPose>) {
        let t = m.msg;
        if !(t.lat_deg.is_finite() && t.lon_deg.is_finite() && t.alt_m.is_finite()) {
            return;
        }
        if !self.summary.reference_is_truth {
            self.summary.reference_is_truth = true;
            self.reference.clear();
        }
        self.reference
            .push_back((m.t, Geodetic::from_degrees(t.lat_deg, t.lon_deg, t.alt_m)));
    }

    /// Compares the published estimate with every reference sample the filter has reached.
    fn evaluate_reference(&mut self) {
        let Some(st) = self.state.as_ref() else {
            return;
        };
        let now = st.nav.time();
        while self.reference.len() > 1 && self.reference.front().is_some_and(|(t, _)| *t <= now) {
            let Some((t, g)) = self.reference.pop_front() else {
                break;
            };
            let gps_denied = t >= st.denied_at;
            let truth = st.frame.to_ned(&g);
            let dt = (t - now).as_secs_f64();
            let n = st.nav.nominal();
            let est = n.pos_ned_m + n.vel_ned_m_s * dt;
            let io = st.ins_only.nominal();
            let est_ins = io.pos_ned_m + io.vel_ned_m_s * dt;
            let e = est - truth;
            let e_ins = est_ins - truth;
            let p = &self.reported_covariance(st, now);
            let bound = 3.0
                * (p[(POS.start, POS.start)] + p[(POS.start + 1, POS.start + 1)])
                    .max(0.0)
                    .sqrt();
            let pp = p.fixed_view::<3, 3>(POS.start, POS.start).into_owned();
            if gps_denied {
                if let Some(inv) = pp.try_inverse() {
                    self.summary.nees.push((e.transpose() * inv * e)[(0, 0)]);
                }
                let ph = pp.fixed_view::<2, 2>(0, 0).into_owned();
                if let Some(inv) = ph.try_inverse() {
                    let eh = e.xy();
                    self.summary
                        .nees_horizontal
                        .push((eh.transpose() * inv * eh)[(0, 0)]);
                }
                self.summary.nees_vertical.push(e.z * e.z / pp[(2, 2)]);
            }
            let sample = ErrorSample {
                t_s: t.as_secs_f64(),
                horizontal_m: e.x.hypot(e.y),
                vertical_m: e.z.abs(),
                bound_3sigma_m: bound,
                ins_only_horizontal_m: e_ins.x.hypot(e_ins.y),
                ins_only_vertical_m: e_ins.z.abs(),
                gps_denied,
            };
            let r = &mut self.summary.running;
            if gps_denied {
                r[0].push(sample.horizontal_m);
                r[1].push(sample.vertical_m);
                r[2].push(sample.ins_only_horizontal_m);
                r[3].push(sample.ins_only_vertical_m);
            } else {
                r[4].push(sample.horizontal_m);
            }
            self.summary.errors.push(sample);
        }
    }

    /// Ends the run: fuses what is still pending (waiting in replay) and returns the summary.
    pub fn finish(mut self, vision: &mut dyn VisionLink) -> InsSummary {
        if let Some(last) = self.last_imu {
            self.fuse_due_fixes(last + TimeNs::from_secs_f64(3600.0), vision);
        }
        self.summary.time_range = self.first_imu.zip(self.last_imu);
        if self.state.is_none() {
            self.summary.not_started = Some(if self.last_imu.is_none() {
                "no IMU samples".into()
            } else if self.last_gps_t.is_none() {
                "no GPS fix to initialise from".into()
            } else {
                "too few GPS fixes to initialise (need two, 1 s apart, or one with velocity)".into()
            });
        }
        self.summary
    }
}

#[cfg(test)]
mod tests {
    use super::{BaroDatum, camera_fix_attitude_jacobian, shared_error_count};
    use orthonav_filter::TimeNs;

    #[test]
    fn fixes_within_twice_the_correlation_time_count_as_one() {
        let t = |s: f64| TimeNs::from_secs_f64(s);
        // 5 Hz fixes, τ = 0.5 s: each is a fifth of an independent one.
        assert!((shared_error_count(Some(t(10.0)), t(10.2), 0.5) - 5.0).abs() < 1e-9);
        // After a gap longer than 2τ, and for the first fix, a whole one.
        assert_eq!(shared_error_count(Some(t(10.0)), t(12.0), 0.5), 1.0);
        assert_eq!(shared_error_count(None, t(12.0), 0.5), 1.0);
        assert_eq!(shared_error_count(Some(t(10.0)), t(10.2), 0.0), 1.0);
    }

    #[test]
    fn baro_datum_variance_counts_distinct_gps_fixes() {
        // 5 GPS fixes of ±1 m scatter, each paired with 5 baro samples: the offset's variance
        // is the scatter over 5, not over 25.
        let mut d = BaroDatum::default();
        for k in 0..5 {
            let e = if k % 2 == 0 { 1.0 } else { -1.0 };
            for _ in 0..5 {
                d.add(TimeNs(k), 10.0 + e);
            }
        }
        let n = 25.0;
        let scatter = (1.0 - 0.04) * n / (n - 1.0);
        assert!((d.offset_m().unwrap() - 10.2).abs() < 1e-12);
        assert!(
            (d.variance_m2() - scatter / 5.0).abs() < 1e-12,
            "datum variance {} m²",
            d.variance_m2()
        );
    }
    use nalgebra::{SMatrix, UnitQuaternion, Vector2, Vector3};
    use orthonav_filter::eskf::horizontal_fix_jacobian;
    use orthonav_filter::state::ErrorState;
    use orthonav_filter::{N_STATES, NominalState};

    /// The camera fix the matcher reports for true state `t` when it projects the frame with the
    /// estimate `x`: the ground point the true optical axis sees, moved back along the estimated
    /// axis to the camera (flat ground `height_agl_m` below).
    fn camera_fix(
        x: &NominalState,
        t: &NominalState,
        axis_body: &Vector3<f64>,
        height_agl_m: f64,
    ) -> Vector2<f64> {
        let seen = t.q_ned_body * axis_body;
        let assumed = x.q_ned_body * axis_body;
        let ground = t.pos_ned_m.xy() + seen.xy() * (height_agl_m / seen.z);
        ground - assumed.xy() * (height_agl_m / assumed.z)
    }

    #[test]
    fn camera_fix_jacobian_matches_finite_differences_to_1e_6() {
        let height_agl_m = 600.0;
        let mut worst: f64 = 0.0;
        for (euler, axis_body) in [
            ((0.0, 0.0, 0.0), Vector3::z()),
            ((0.05, -0.08, 2.3), Vector3::z()),
            ((0.3, 0.2, -1.1), Vector3::new(0.3, 0.0, 1.0).normalize()),
        ] {
            let x = NominalState {
                pos_ned_m: Vector3::new(120.0, -340.0, -600.0),
                vel_ned_m_s: Vector3::new(20.0, 3.0, 0.0),
                q_ned_body: UnitQuaternion::from_euler_angles(euler.0, euler.1, euler.2),
                accel_bias_m_s2: Vector3::zeros(),
            };
            let axis_ned = x.q_ned_body * axis_body;
            let h = horizontal_fix_jacobian(&camera_fix_attitude_jacobian(&axis_ned, height_agl_m));
            let eps = 1e-6;
            let mut h_fd = SMatrix::<f64, 2, N_STATES>::zeros();
            for c in 0..N_STATES {
                let mut dx = ErrorState::zeros();
                dx[c] = eps;
                let plus = camera_fix(&x, &x.inject(&dx), &axis_body, height_agl_m);
                let minus = camera_fix(&x, &x.inject(&-dx), &axis_body, height_agl_m);
                h_fd.set_column(c, &((plus - minus) / (2.0 * eps)));
            }
            let rel = (h - h_fd).amax() / h_fd.amax();
            assert!(
                rel < 1e-6,
                "camera-fix H relative error {rel:e} at attitude {euler:?}, axis {axis_body:?}"
            );
            worst = worst.max(rel);
        }
        println!("camera-fix H vs finite differences: worst relative error {worst:.1e}");
    }
}
