//! The loop itself: message dispatch, the fixed-rate IMU step and publishing.

use super::fix_trace::{Exposure, TruthTrail};
use super::summary::{ImuSpan, InsSummary, TrackPoint};
use crate::config::ServiceConfig;
use crate::report::metrics::NeesAccumulator;
use crate::service::vision::{MAX_SEQUENCE_FRAMES, VisionLink};
use crate::service::{Input, NavEvent, Output, Pacing};
use crossbeam_channel::Sender;
use nalgebra::{Rotation3, SMatrix, Vector3};
use orthonav_filter::aiding::{BaroDatum, SequenceSpan};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::state::{NominalState, POS, VEL};
use orthonav_filter::{Navigator, TimeNs};
use orthonav_replay::{CameraFrame, GpsFix, LogOrigin, NavState, Stamped};
use orthonav_vision::camera::Intrinsics;
use orthonav_vision::crs::Crs;
use std::collections::VecDeque;

/// The geometry the vision side needs to turn the estimate into a camera pose on the map.
#[derive(Debug, Clone)]
pub struct MapGeometry {
    /// The navigation map's CRS.
    pub crs: Crs,
    /// Ground elevation above the ellipsoid (m) under the flight (flat ground).
    pub ground_alt_m: Option<f64>,
}

pub(super) struct PendingFix {
    pub(super) id: u64,
    pub(super) exposure: TimeNs,
    pub(super) due: TimeNs,
    pub(super) height_m: f64,
    /// How an attitude error at the exposure moves the fix (m/rad).
    pub(super) att_m_per_rad: SMatrix<f64, 2, 3>,
    /// The measurement model of a sequence fix of the newest k frames at index k, when earlier
    /// frames were sent with this one (`None` at 0 and 1: a single frame's).
    pub(super) sequence: [Option<SequenceModel>; MAX_SEQUENCE_FRAMES + 1],
    /// The exposures matched and their told positions, oldest first (for [`super::fix_trace`]).
    pub(super) exposures: [Exposure; MAX_SEQUENCE_FRAMES],
    /// How many of `exposures` are set.
    pub(super) n_exposures: usize,
}

/// What a sequence fix adds to the model of a single frame's.
#[derive(Clone, Copy)]
pub(super) struct SequenceModel {
    /// How an attitude error moves the fix: the mean of the frames' own couplings (m/rad).
    pub(super) att_m_per_rad: SMatrix<f64, 2, 3>,
    /// When the frames were exposed before this one and the motion over their span: how the
    /// fix depends on the filter's velocity, attitude and bias errors here
    /// (`orthonav_filter::aiding::sequence_fix_jacobian`).
    pub(super) span: SequenceSpan,
    /// The relative motion's covariance, for the model without carrying back
    /// (`vision.sequence_carry_back = false`): the horizontal velocity covariance times the
    /// mean time back squared (m²).
    pub(super) relative_cov_m2: nalgebra::Matrix2<f64>,
    /// From the oldest frame's exposure to this one's (s).
    pub(super) span_s: f64,
}

/// A frame sent to the vision thread, kept for the sequences of later frames: the estimate at
/// its exposure, corrected by the fixes fused since (so the relative motion has no jumps).
#[derive(Clone, Copy)]
pub(super) struct KeptFrame {
    pub(super) id: u64,
    pub(super) exposure: TimeNs,
    pub(super) nominal: NominalState,
}

/// The camera as the matcher needs it: intrinsics, and its mount on the body.
pub(super) struct CameraMount {
    pub(super) intrinsics: Intrinsics,
    pub(super) body_from_camera: Rotation3<f64>,
}

/// A camera frame waiting for the filter to reach its exposure, with its request number.
pub(super) struct WaitingFrame {
    pub(super) id: u64,
    pub(super) frame: Stamped<CameraFrame>,
}

/// The latest GPS height, which the baro datum is averaged against.
#[derive(Clone, Copy)]
pub(super) struct GpsHeight {
    pub(super) t: TimeNs,
    pub(super) alt_m: f64,
}

pub(super) struct Aligned {
    pub(super) nav: Navigator,
    pub(super) ins_only: Navigator,
    pub(super) frame: LocalFrame,
    pub(super) denied_at: TimeNs,
    /// Start of the in-flight alignment.
    pub(super) aligned_from: TimeNs,
}

/// The INS loop. Single-threaded and deterministic: [`NavLoop::handle`] consumes the log's messages
/// in order; vision goes through a [`VisionLink`].
pub struct NavLoop {
    pub(super) cfg: ServiceConfig,
    pub(super) pacing: Pacing,
    pub(super) geometry: Option<MapGeometry>,
    pub(super) out: Option<Sender<Output>>,
    pub(super) origin: Option<LogOrigin>,
    pub(super) camera: Option<CameraMount>,
    pub(super) state: Option<Aligned>,
    pub(super) last_imu: Option<TimeNs>,
    pub(super) first_imu: Option<TimeNs>,
    pub(super) level_sum: Vector3<f64>,
    pub(super) level_n: u32,
    pub(super) level_start: Option<TimeNs>,
    pub(super) first_gps: Option<Stamped<GpsFix>>,
    pub(super) last_gps_t: Option<TimeNs>,
    pub(super) last_baro_t: Option<TimeNs>,
    pub(super) baro_datum: BaroDatum,
    /// Exposure of the last fused camera fix: fixes closer together share their error.
    pub(super) last_fused_fix: Option<TimeNs>,
    pub(super) last_gps_height: Option<GpsHeight>,
    pub(super) waiting_frames: VecDeque<WaitingFrame>,
    pub(super) pending: VecDeque<PendingFix>,
    /// The frames sent last, oldest first, for sequence fixes (`vision.sequence_frames`).
    pub(super) kept_frames: VecDeque<KeptFrame>,
    pub(super) next_frame_id: u64,
    pub(super) frame_counter: u64,
    /// Frames in a row the matcher refused or the gate rejected: the search window doubles with
    /// each (up to `max_radius_m`), so a filter that lost the map finds it again.
    pub(super) misses_in_a_row: u32,
    /// GPS fixes in a row rejected by the gate.
    pub(super) gps_rejects_in_a_row: u32,
    /// GPS and baro messages stamped after the filter's time (real logs: between IMU samples).
    pub(super) early_aiding: VecDeque<Input>,
    pub(super) next_publish: TimeNs,
    pub(super) publish_period: TimeNs,
    /// Whether [`NavEvent::GpsDenied`] went out.
    pub(super) denial_published: bool,
    pub(super) reference: VecDeque<Stamped<Geodetic>>,
    /// The last seconds of truth, kept only while [`super::fix_trace`] is enabled.
    pub(super) truth_trail: TruthTrail,
    pub(super) summary: InsSummary,
}

pub(super) fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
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
        let kept = (cfg.vision.sequence_frames.saturating_sub(1) * cfg.vision.sequence_stride)
            as usize
            + 1;
        NavLoop {
            cfg,
            pacing,
            geometry,
            out,
            origin: None,
            camera: None,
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
            last_gps_height: None,
            waiting_frames: VecDeque::new(),
            pending: VecDeque::new(),
            kept_frames: VecDeque::with_capacity(kept),
            next_frame_id: 0,
            frame_counter: 0,
            misses_in_a_row: 0,
            gps_rejects_in_a_row: 0,
            early_aiding: VecDeque::new(),
            next_publish: TimeNs::ZERO,
            publish_period: period,
            denial_published: false,
            reference: VecDeque::new(),
            truth_trail: TruthTrail::default(),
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

    /// Numbers this loop's camera requests on from `previous`'s, so that a vision link shared by
    /// consecutive loops (the laps of `orthonav bench-loop`) never hands one loop a late answer to
    /// a request of the other: the link drops answers older than the request it waits for.
    pub fn continue_frame_ids_from(&mut self, previous: &NavLoop) {
        self.next_frame_id = self.next_frame_id.max(previous.next_frame_id);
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
            Input::Frame(m) => self.frame(m, vision),
            Input::Truth(m) => self.truth(m),
        }
        true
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
            self.level(m.t, accel);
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
        if !self.denial_published && self.state.as_ref().is_some_and(|st| m.t >= st.denied_at) {
            // Also when the denial time had passed before the filter started.
            self.denial_published = true;
            if !self.send(Output::Event(Stamped::new(m.t, NavEvent::GpsDenied))) {
                return false;
            }
        }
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

    fn publish(&mut self, t: TimeNs) -> bool {
        let Some(st) = self.state.as_ref() else {
            return true;
        };
        let cov = self.reported_covariance(st, t);
        let state = Self::nav_state(&st.frame, st.nav.nominal(), &cov);
        let ins = st.ins_only.nominal().pos_ned_m;
        let reference = self.reference.back().map(|g| {
            let p = st.frame.to_ned(&g.msg);
            [p.x, p.y]
        });
        self.summary.tracks.push(TrackPoint {
            aided_ne_m: [state.pos_ned_m[0], state.pos_ned_m[1]],
            ins_only_ne_m: [ins.x, ins.y],
            reference_ne_m: reference,
        });
        self.send(Output::State(Stamped::new(t, state)))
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

    pub(super) fn send(&self, m: Output) -> bool {
        self.out.as_ref().is_none_or(|o| o.send(m).is_ok())
    }

    /// Ends the run: fuses what is still pending (waiting in replay) and returns the summary.
    pub fn finish(mut self, vision: &mut dyn VisionLink) -> InsSummary {
        if let Some(last) = self.last_imu {
            self.fuse_due_fixes(last + TimeNs::from_secs_f64(3600.0), vision);
        }
        self.summary.time_range = self
            .first_imu
            .zip(self.last_imu)
            .map(|(first, last)| ImuSpan { first, last });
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
    use super::*;
    use crate::service::vision::NoVision;
    use orthonav_replay::ImuSample;

    const LAT_DEG: f64 = 47.0;
    const LON_DEG: f64 = -99.0;

    /// A vehicle at rest: level IMU samples at 200 Hz and GPS fixes at 5 Hz (from 0.2 s), the
    /// fixes `north_m(t)` north of where it stands; everything published, in order.
    fn run(cfg: ServiceConfig, seconds: f64, north_m: impl Fn(f64) -> f64) -> Vec<Output> {
        let (tx, rx) = crossbeam_channel::unbounded();
        let mut nav = NavLoop::new(cfg, Pacing::Replay, None, Some(tx));
        let mut inputs = Vec::new();
        for i in 1..=(seconds * 200.0) as i64 {
            let t = TimeNs(i * 5_000_000);
            if i % 40 == 0 {
                let s = t.as_secs_f64();
                let fix = GpsFix {
                    lat_deg: LAT_DEG + (north_m(s) / 6_378_137.0).to_degrees(),
                    lon_deg: LON_DEG,
                    alt_m: 500.0,
                    sigma_horizontal_m: 1.0,
                    sigma_vertical_m: 2.0,
                    vel_ned_m_s: Some([0.0; 3]),
                };
                inputs.push(Input::Gps(Stamped::new(t, fix)));
            }
            let imu = ImuSample {
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, 0.0, -9.806],
            };
            inputs.push(Input::Imu(Stamped::new(t, imu)));
        }
        for input in inputs {
            assert!(nav.handle(input, &mut NoVision));
        }
        drop(nav.finish(&mut NoVision));
        rx.try_iter().collect()
    }

    fn events(outs: &[Output]) -> Vec<(NavEvent, TimeNs)> {
        outs.iter()
            .filter_map(|o| match o {
                Output::Event(e) => Some((e.msg, e.t)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn gps_denied_is_published_when_the_denial_is_in_force_before_the_filter_starts() {
        let mut cfg = ServiceConfig::default();
        cfg.aiding.gps_denied_after_s = Some(0.0);
        let outs = run(cfg, 3.0, |_| 0.0);
        assert_eq!(events(&outs).len(), 1, "one GpsDenied");
        let first_state = outs.iter().position(|o| matches!(o, Output::State(_)));
        assert!(
            matches!(
                outs[0],
                Output::Event(Stamped {
                    msg: NavEvent::GpsDenied,
                    ..
                })
            ),
            "the denial comes before the first state ({first_state:?})"
        );
    }

    #[test]
    fn gps_denied_is_published_when_the_alignment_ends_it() {
        let mut cfg = ServiceConfig::default();
        cfg.aiding.gps_denied_after_s = None;
        cfg.aiding.alignment_s = 1.0;
        cfg.aiding.max_alignment_s = 2.0;
        let outs = run(cfg, 5.0, |_| 0.0);
        let ev = events(&outs);
        assert_eq!(ev.len(), 1, "{ev:?}");
        assert_eq!(ev[0].0, NavEvent::GpsDenied);
        // Initialised at the second fix (the IMU step before 0.4 s); the heading of a vehicle at
        // rest never converges, so the alignment ends at `max_alignment_s`.
        let t = ev[0].1.as_secs_f64();
        assert!((t - (0.395 + 2.0)).abs() < 1e-6, "denied at {t} s");
    }

    #[test]
    fn a_reset_to_gps_is_published() {
        let mut cfg = ServiceConfig::default();
        cfg.aiding.gps_denied_after_s = Some(1000.0);
        // GPS 100 m north from 3 s on: rejected until the reset.
        let outs = run(cfg, 8.0, |t| if t >= 3.0 { 100.0 } else { 0.0 });
        let resets: Vec<TimeNs> = events(&outs)
            .into_iter()
            .filter(|(e, _)| *e == NavEvent::GpsReset)
            .map(|(_, t)| t)
            .collect();
        assert_eq!(resets.len(), 1, "{resets:?}");
        // The tenth rejected fix: 3.0 + 9 × 0.2 s.
        assert!((resets[0].as_secs_f64() - 4.8).abs() < 1e-6, "{resets:?}");
    }
}
