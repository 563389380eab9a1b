//! The comparison with the reference (simulated truth, else GPS): errors, 3σ bounds and NEES.

use super::fix_trace::{self, TruthSample};
use super::nav_loop::NavLoop;
use super::summary::ErrorSample;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use orthonav_filter::earth::Geodetic;
use orthonav_filter::state::POS;
use orthonav_replay::{Stamped, TruthPose};

impl NavLoop {
    pub(super) fn truth(&mut self, m: Stamped<TruthPose>) {
        let t = m.msg;
        if !(t.lat_deg.is_finite() && t.lon_deg.is_finite() && t.alt_m.is_finite()) {
            return;
        }
        if let Some(st) = self.state.as_ref().filter(|_| fix_trace::enabled()) {
            let [w, x, y, z] = t.q_ned_body;
            let keep_s = self.cfg.vision.sequence_max_span_s + 2.0;
            self.truth_trail.push(
                TruthSample {
                    t: m.t,
                    pos_ned_m: st
                        .frame
                        .to_ned(&Geodetic::from_degrees(t.lat_deg, t.lon_deg, t.alt_m)),
                    vel_ned_m_s: Vector3::from(t.vel_ned_m_s),
                    q_ned_body: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
                },
                keep_s,
            );
        }
        if !self.summary.reference_is_truth {
            self.summary.reference_is_truth = true;
            self.reference.clear();
        }
        self.reference.push_back(Stamped::new(
            m.t,
            Geodetic::from_degrees(t.lat_deg, t.lon_deg, t.alt_m),
        ));
    }

    /// Compares the published estimate with every reference sample the filter has reached.
    pub(super) fn evaluate_reference(&mut self) {
        let Some(st) = self.state.as_ref() else {
            return;
        };
        let now = st.nav.time();
        while self.reference.len() > 1 && self.reference.front().is_some_and(|r| r.t <= now) {
            let Some(Stamped { t, msg: g }) = self.reference.pop_front() else {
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
                r.horizontal.push(sample.horizontal_m);
                r.vertical.push(sample.vertical_m);
                r.ins_only_horizontal.push(sample.ins_only_horizontal_m);
                r.ins_only_vertical.push(sample.ins_only_vertical_m);
            } else {
                r.gps_aided_horizontal.push(sample.horizontal_m);
            }
            self.summary.errors.push(sample);
        }
    }
}
