//! Start-up: coarse levelling at rest, initialisation from GPS, and the in-flight alignment
//! after which GPS is denied.

use super::nav_loop::{Aligned, NavLoop, finite3};
use nalgebra::{UnitQuaternion, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::state::{ATT, NominalState};
use orthonav_filter::{InitialState, Navigator, TimeNs, coarse_level};
use orthonav_replay::{GpsFix, LogOrigin, Stamped};

impl NavLoop {
    /// Coarse levelling: averages the specific force over the last `leveling_s`.
    pub(super) fn level(&mut self, t: TimeNs, accel: Vector3<f64>) {
        let window = TimeNs::from_secs_f64(self.cfg.aiding.leveling_s);
        match self.level_start {
            Some(t0) if t - t0 <= window => {}
            _ => {
                self.level_start = Some(t);
                self.level_sum = Vector3::zeros();
                self.level_n = 0;
            }
        }
        self.level_sum += accel;
        self.level_n += 1;
    }

    /// Without an explicit denial time, GPS is denied once the in-flight alignment is done: at
    /// least `alignment_s` of GPS aiding and a heading 1σ below `aligned_yaw_sigma_rad` (heading
    /// is observable from position aiding only through accelerations, i.e. after a turn), or
    /// `max_alignment_s` at the latest.
    pub(super) fn check_alignment(&mut self, t: TimeNs) {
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

    pub(super) fn try_initialise(&mut self, m: Stamped<GpsFix>) {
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
}
