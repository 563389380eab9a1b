//! Camera fixes: frames are sent to the matcher with the estimate at their exposure, and their
//! fixes fused at the exposure once their fusion time has come.

use super::fix_trace::{self, Exposure, FixRecord};
use super::nav_loop::{
    Aligned, CameraMount, KeptFrame, MapGeometry, NavLoop, PendingFix, SequenceModel, WaitingFrame,
};
use super::summary::FixMark;
use crate::service::vision::{
    MAX_SEQUENCE_FRAMES, SequenceMember, SequenceMembers, VisionLink, VisionOutcome, VisionRequest,
};
use crate::service::{Output, Pacing};
use nalgebra::{Matrix2, Rotation3, SMatrix, UnitQuaternion, Vector2, Vector3};
use orthonav_filter::TimeNs;
use orthonav_filter::aiding::{
    SequenceSpan, camera_fix_attitude_jacobian, sequence_fix_jacobian, shared_error_count,
};
use orthonav_filter::earth::Geodetic;
use orthonav_filter::earth::normal_gravity_m_s2;
use orthonav_filter::eskf::horizontal_fix_jacobian;
use orthonav_filter::state::{NominalState, POS, VEL};
use orthonav_replay::{CameraCalibration, CameraFrame, FixEvent, Stamped};
use orthonav_vision::camera::CameraPose;
use orthonav_vision::locate::SearchWindow;
use std::borrow::Cow;

impl NavLoop {
    pub(super) fn set_calibration(&mut self, c: &CameraCalibration) {
        let mut intr = c.intrinsics();
        if !self.cfg.vision.flat_field {
            intr.vignetting = 0.0;
        }
        if let Err(e) = intr.validate() {
            // Without a calibration the frames are skipped (counted in `frames_skipped`).
            tracing::warn!("/camera/calibration refused: {e}");
            self.camera = None;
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
        self.camera = Some(CameraMount {
            intrinsics: intr,
            body_from_camera: q.to_rotation_matrix(),
        });
    }

    pub(super) fn frame(&mut self, m: Stamped<CameraFrame>, vision: &mut dyn VisionLink) {
        if !self.cfg.vision.enabled || self.geometry.is_none() {
            return;
        }
        if self.state.is_none() || self.camera.is_none() {
            self.summary.counters.frames_skipped += 1;
            return;
        }
        self.frame_counter += 1;
        let decimated =
            !(self.frame_counter - 1).is_multiple_of(u64::from(self.cfg.vision.frame_decimation));
        if decimated || !vision.takes_frame(m.t) {
            self.summary.counters.frames_skipped += 1;
            return;
        }
        self.summary.counters.frames += 1;
        let id = self.next_frame_id;
        self.next_frame_id += 1;
        self.waiting_frames.push_back(WaitingFrame { id, frame: m });
    }

    /// Sends every frame whose exposure the filter has reached to the vision thread, with the
    /// estimate at the exposure time, and with the frames kept before it when sequences are on.
    pub(super) fn dispatch_frames(&mut self, now: TimeNs, vision: &mut dyn VisionLink) {
        while self
            .waiting_frames
            .front()
            .is_some_and(|w| w.frame.t <= now)
        {
            let Some(WaitingFrame { id, frame }) = self.waiting_frames.pop_front() else {
                break;
            };
            let (Some(st), Some(geom), Some(camera)) = (
                self.state.as_ref(),
                self.geometry.as_ref(),
                self.camera.as_ref(),
            ) else {
                continue;
            };
            let (intr, mount) = (&camera.intrinsics, &camera.body_from_camera);
            let Some((nominal, cov)) = st.nav.state_at(frame.t) else {
                self.summary.counters.frames_skipped += 1;
                continue;
            };
            let ground = geom
                .ground_alt_m
                .or(self.origin.and_then(|o| o.ground_alt_m))
                .unwrap_or(0.0);
            let (pose, g, scale) = camera_pose(st, geom, ground, mount, &nominal);
            let sn = cov[(POS.start, POS.start)].max(0.0).sqrt();
            let se = cov[(POS.start + 1, POS.start + 1)].max(0.0).sqrt();
            let v = &self.cfg.vision;
            let growth = f64::from(1u32 << self.misses_in_a_row.min(4));
            let radius =
                (v.search_k_sigma * sn.max(se) * growth).clamp(v.min_radius_m, v.max_radius_m);
            let window = SearchWindow {
                sigma_east_m: se.max(radius / 3.0) * scale,
                sigma_north_m: sn.max(radius / 3.0) * scale,
                radius_m: radius * scale,
            };
            let due = frame.t + TimeNs::from_secs_f64(self.cfg.vision.fusion_delay_s);
            let axis = nominal.q_ned_body * (mount * Vector3::z());
            let att_m_per_rad = camera_fix_attitude_jacobian(&axis, g.height_m - ground);
            // The earlier frames of the sequence: every `stride`-th kept frame back, newest
            // first, within the span; each with the (corrected) estimate at its exposure.
            let mut sequence = SequenceMembers::none(v.sequence_mode);
            sequence.when_refused = v.sequence_when_refused;
            sequence.grow = v.sequence_grow;
            // The model of the fix of the newest k frames, at index k (the vision thread may
            // use fewer frames than sent: `vision.sequence_grow`).
            let mut models: [Option<SequenceModel>; MAX_SEQUENCE_FRAMES + 1] =
                [None; MAX_SEQUENCE_FRAMES + 1];
            let mut exposures = [Exposure::default(); MAX_SEQUENCE_FRAMES];
            let mut n_exposures = 0usize;
            if v.sequence_frames > 1 {
                let stride = v.sequence_stride as usize;
                let max_span = TimeNs::from_secs_f64(v.sequence_max_span_s);
                let mut back = [0usize; MAX_SEQUENCE_FRAMES - 1];
                let mut n = 0usize;
                let kept = self.kept_frames.len();
                while n + 1 < v.sequence_frames as usize && (n + 1) * stride <= kept {
                    let i = kept - (n + 1) * stride;
                    if frame.t - self.kept_frames[i].exposure > max_span {
                        break;
                    }
                    back[n] = i;
                    n += 1;
                }
                if n > 0 {
                    for &i in back[..n].iter().rev() {
                        let k = &self.kept_frames[i];
                        let (prior, _, _) = camera_pose(st, geom, ground, mount, &k.nominal);
                        sequence.push(SequenceMember { id: k.id, prior });
                        exposures[n_exposures] = Exposure {
                            t: k.exposure,
                            told_pos_ned_m: k.nominal.pos_ned_m,
                        };
                        n_exposures += 1;
                    }
                    // Each earlier frame's attitude coupling and time back, newest first.
                    let mut att_k = [SMatrix::<f64, 2, 3>::zeros(); MAX_SEQUENCE_FRAMES - 1];
                    let mut dt_k = [0.0f64; MAX_SEQUENCE_FRAMES - 1];
                    for (j, &i) in back[..n].iter().enumerate() {
                        let k = &self.kept_frames[i];
                        let (_, gk, _) = camera_pose(st, geom, ground, mount, &k.nominal);
                        let axis_k = k.nominal.q_ned_body * (mount * Vector3::z());
                        att_k[j] = camera_fix_attitude_jacobian(&axis_k, gk.height_m - ground);
                        dt_k[j] = (frame.t - k.exposure).as_secs_f64();
                    }
                    let gravity =
                        Vector3::new(0.0, 0.0, normal_gravity_m_s2(g.lat_rad, g.height_m));
                    for m in 1..=n {
                        // The newest m earlier frames, summed oldest first.
                        let (mut att_sum, mut dt_sum, mut dt2_sum) = (att_m_per_rad, 0.0, 0.0);
                        let mut span_s = 0.0f64;
                        for j in (0..m).rev() {
                            att_sum += att_k[j];
                            dt_sum += dt_k[j];
                            dt2_sum += dt_k[j] * dt_k[j];
                            span_s = span_s.max(dt_k[j]);
                        }
                        let frames = (m + 1) as f64;
                        // The mean acceleration over the span, from the velocities at its ends.
                        let oldest = &self.kept_frames[back[m - 1]].nominal;
                        let accel = (nominal.vel_ned_m_s - oldest.vel_ned_m_s) / span_s.max(1e-3);
                        models[m + 1] = Some(SequenceModel {
                            att_m_per_rad: att_sum / frames,
                            span: SequenceSpan {
                                mean_dt_s: dt_sum / frames,
                                mean_dt2_s2: dt2_sum / frames,
                                specific_force_ned_m_s2: accel - gravity,
                                r_ned_body: nominal.q_ned_body.to_rotation_matrix().into_inner(),
                            },
                            relative_cov_m2: cov.fixed_view::<2, 2>(VEL.start, VEL.start)
                                * (dt_sum / frames).powi(2),
                            span_s,
                        });
                    }
                }
            }
            exposures[n_exposures] = Exposure {
                t: frame.t,
                told_pos_ned_m: nominal.pos_ned_m,
            };
            n_exposures += 1;
            let request = VisionRequest {
                id,
                exposure: frame.t,
                frame: frame.msg,
                intrinsics: *intr,
                prior: pose,
                window,
                sequence,
            };
            if vision.submit(request) {
                self.pending.push_back(PendingFix {
                    id,
                    exposure: frame.t,
                    due,
                    height_m: g.height_m,
                    att_m_per_rad,
                    sequence: models,
                    exposures,
                    n_exposures,
                });
                if self.cfg.vision.sequence_frames > 1 {
                    let keep = ((self.cfg.vision.sequence_frames - 1)
                        * self.cfg.vision.sequence_stride) as usize;
                    if self.kept_frames.len() >= keep {
                        self.kept_frames.pop_front();
                    }
                    self.kept_frames.push_back(KeptFrame {
                        id,
                        exposure: frame.t,
                        nominal,
                    });
                }
            }
        }
    }

    /// Fuses, at their exposure times, the fixes whose fusion time has come before `now`. Their
    /// events are stamped when decided: `now`, or the last IMU step at the end of a run.
    pub(super) fn fuse_due_fixes(&mut self, now: TimeNs, vision: &mut dyn VisionLink) {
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
                self.summary.fix_marks.push(FixMark {
                    exposure_s: p.exposure.as_secs_f64(),
                    fused: false,
                    north_east_m: [f64::NAN; 2],
                });
                self.send(Output::Fix(Stamped::new(decided, event)));
                continue;
            };
            let event = self.fuse_fix(&p, result.outcome);
            vision.fix_decided(p.id, event.fused);
            self.misses_in_a_row = if event.fused {
                0
            } else {
                self.misses_in_a_row.saturating_add(1)
            };
            let at = event.north_east_m.unwrap_or([f64::NAN; 2]);
            self.summary.fix_marks.push(FixMark {
                exposure_s: p.exposure.as_secs_f64(),
                fused: event.fused,
                north_east_m: at,
            });
            self.send(Output::Fix(Stamped::new(decided, event)));
        }
    }

    pub(super) fn fuse_fix(&mut self, p: &PendingFix, outcome: VisionOutcome) -> FixEvent {
        let mut event = FixEvent::unmatched(p.exposure, None);
        let (east_m, north_m, c, frames) = match outcome {
            VisionOutcome::Fix {
                east_m,
                north_m,
                cov_en_m2,
                score,
                frames,
            } => {
                event.score = Some(score);
                (east_m, north_m, cov_en_m2, frames)
            }
            VisionOutcome::Refused(reason) => {
                self.summary.counters.fixes_refused += 1;
                event.reason = Some(Cow::Owned(reason));
                return event;
            }
        };
        event.matched = true;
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
        let z = to_local(east_m, north_m);
        let j = nalgebra::Matrix2::from_columns(&[
            to_local(east_m + 1.0, north_m) - z,
            to_local(east_m, north_m + 1.0) - z,
        ]);
        let cov_en = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
        let floor = self.cfg.vision.min_sigma_m.powi(2);
        let mut cov = j * cov_en * j.transpose() + Matrix2::identity() * floor;
        // A sequence fix: the frames' relative motion is uncertain, each frame couples its own
        // attitude, and consecutive fixes share frames over their span as well as the ground.
        let mut h = horizontal_fix_jacobian(&p.att_m_per_rad);
        let mut correlation_s = self.cfg.vision.fix_error_correlation_s;
        if let Some(m) = p.sequence.get(frames as usize).copied().flatten() {
            h = if self.cfg.vision.sequence_carry_back {
                sequence_fix_jacobian(&m.att_m_per_rad, &m.span)
            } else {
                cov += m.relative_cov_m2;
                horizontal_fix_jacobian(&m.att_m_per_rad)
            };
            correlation_s += self.cfg.vision.sequence_span_correlation * m.span_s;
        }
        event.north_east_m = Some([z.x, z.y]);
        event.sigma_north_east_m = Some([cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt()]);
        let r_inflation = shared_error_count(self.last_fused_fix, p.exposure, correlation_s);
        let before = st.nav.state_at(p.exposure).map(|(n, _)| n);
        let traced = fix_trace::enabled()
            .then(|| st.nav.state_at(p.exposure))
            .flatten();
        match st
            .nav
            .fuse_horizontal_position_jacobian(p.exposure, z, cov, h, r_inflation)
        {
            Ok(r) => {
                event.innovation_m = Some([r.innovation[0], r.innovation[1]]);
                event.test_ratio = Some(r.test_ratio);
                event.fused = r.accepted;
                if r.accepted {
                    // The kept frames' estimates take the correction: those exposed since the
                    // fix as the filter now has them; the older ones with the correction carried
                    // back to their exposure (position jump less the velocity jump times the
                    // time back, the attitude turned alike), as a smoother would over seconds
                    // in which the IMU's noise adds little.
                    let after = st.nav.state_at(p.exposure).map(|(n, _)| n);
                    let carry_back = self.cfg.vision.sequence_carry_back;
                    let jump = before.zip(after).map(|(b, a)| {
                        let turn = a.q_ned_body * b.q_ned_body.inverse();
                        (
                            a.pos_ned_m - b.pos_ned_m,
                            a.vel_ned_m_s - b.vel_ned_m_s,
                            turn,
                        )
                    });
                    for k in self.kept_frames.iter_mut() {
                        match (k.exposure >= p.exposure)
                            .then(|| st.nav.state_at(k.exposure))
                            .flatten()
                        {
                            Some((n, _)) => k.nominal = n,
                            None => {
                                if let Some((dp, mut dv, turn)) = jump {
                                    if !carry_back {
                                        dv = Vector3::zeros();
                                    }
                                    let back_s = (p.exposure - k.exposure).as_secs_f64();
                                    k.nominal.pos_ned_m += dp - dv * back_s;
                                    k.nominal.vel_ned_m_s += dv;
                                    if carry_back {
                                        k.nominal.q_ned_body = turn * k.nominal.q_ned_body;
                                    }
                                }
                            }
                        }
                    }
                    self.last_fused_fix = Some(p.exposure);
                    self.summary.counters.fixes_accepted += 1;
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
        if let Some((est, pc)) = traced {
            let n = (frames as usize).clamp(1, p.n_exposures.max(1));
            let record = FixRecord {
                exposures: &p.exposures[p.n_exposures - n..p.n_exposures],
                z_ne_m: z,
                sigma_ne_m: [cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt()],
                est_pos_ned_m: est.pos_ned_m,
                est_vel_ned_m_s: est.vel_ned_m_s,
                est_q_ned_body: est.q_ned_body,
                sigma_vel_ne_m_s: [
                    pc[(VEL.start, VEL.start)].max(0.0).sqrt(),
                    pc[(VEL.start + 1, VEL.start + 1)].max(0.0).sqrt(),
                ],
                fused: event.fused,
                test_ratio: event.test_ratio.unwrap_or(f64::NAN),
            };
            fix_trace::trace(&self.truth_trail, &record);
        }
        event
    }
}

/// The camera pose on the map that an estimate gives (grid units: ground metres times the
/// point scale), its geodetic position and the point scale there.
fn camera_pose(
    st: &Aligned,
    geom: &MapGeometry,
    ground_alt_m: f64,
    mount: &Rotation3<f64>,
    nominal: &NominalState,
) -> (CameraPose, Geodetic, f64) {
    let g = st.frame.to_geodetic(&nominal.pos_ned_m);
    let (east, north) = geom.crs.from_geodetic(g.lat_rad, g.lon_rad);
    let gamma = geom.crs.grid_convergence_rad(east, north);
    // The locator works in grid units: ground metres times the point scale here.
    let scale = geom.crs.grid_scale(east, north);
    let r_grid_local = Rotation3::from_axis_angle(&Vector3::z_axis(), -gamma)
        * Rotation3::from_matrix_unchecked(
            st.frame.r_local_from_ned_at(&nominal.pos_ned_m).transpose(),
        );
    let r_grid_cam = r_grid_local * nominal.q_ned_body.to_rotation_matrix() * mount;
    let pose = CameraPose {
        east_m: east,
        north_m: north,
        height_agl_m: (g.height_m - ground_alt_m) * scale,
        r_grid_cam,
    };
    (pose, g, scale)
}
