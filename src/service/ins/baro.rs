//! Baro aiding: the datum is averaged against GPS while GPS aids, and its error is reported
//! once the baro is the only height reference.

use super::nav_loop::{Aligned, NavLoop};
use orthonav_filter::TimeNs;
use orthonav_filter::earth::Geodetic;
use orthonav_filter::state::{Covariance, POS};

impl NavLoop {
    /// The covariance the service reports: the filter's, plus the baro datum's variance on the
    /// vertical once GPS is denied and the baro is the only height reference.
    pub(super) fn reported_covariance(&self, st: &Aligned, t: TimeNs) -> Covariance {
        let mut p = *st.nav.covariance();
        if self.cfg.aiding.use_baro && t >= st.denied_at {
            p[(POS.start + 2, POS.start + 2)] += self.baro_datum.variance_m2();
        }
        p
    }

    pub(super) fn baro(&mut self, t: TimeNs, alt_m: f64) {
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
            && let Some(gps) = self.last_gps_height
            && (t - gps.t).as_secs_f64().abs() < 0.5
        {
            self.baro_datum.add(gps.t, gps.alt_m - alt_m);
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
}
