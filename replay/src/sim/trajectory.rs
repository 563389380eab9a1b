//! The truth trajectory: level flight at constant ground speed, heading driven by a turn-rate
//! schedule with raised-cosine roll-in/roll-out (so acceleration and body rates are continuous),
//! coordinated-turn attitude. Heading and turn rate are analytic; position is integrated with
//! Gauss–Legendre quadrature on a fine grid and interpolated with quintic Hermite polynomials
//! (position, velocity and acceleration known at both ends), so its error is far below a
//! micrometre.

use crate::scenario::{Flight, Pattern};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

/// One piece of the turn-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start time (s).
    pub t0: f64,
    /// Ramp time (s); 0 for a straight.
    pub ramp_s: f64,
    /// Hold time at the peak rate (s) (the whole length for a straight).
    pub hold_s: f64,
    /// Peak turn rate (rad/s), positive clockwise seen from above (right turn).
    pub rate: f64,
    /// Heading at the start (rad).
    pub psi0: f64,
}

impl Segment {
    fn duration(&self) -> f64 {
        2.0 * self.ramp_s + self.hold_s
    }

    /// Heading (rad), turn rate (rad/s), turn acceleration (rad/s²) at local time `s`.
    fn eval(&self, s: f64) -> (f64, f64, f64) {
        let (r, tau, h) = (self.rate, self.ramp_s, self.hold_s);
        if tau <= 0.0 {
            return (self.psi0 + r * s, r, 0.0);
        }
        if s < tau {
            let x = PI * s / tau;
            (
                self.psi0 + r * (s / 2.0 - tau / (2.0 * PI) * x.sin()),
                r * (1.0 - x.cos()) / 2.0,
                r * PI / (2.0 * tau) * x.sin(),
            )
        } else if s < tau + h {
            (self.psi0 + r * tau / 2.0 + r * (s - tau), r, 0.0)
        } else {
            let u = (s - tau - h).min(tau);
            let x = PI * u / tau;
            (
                self.psi0 + r * tau / 2.0 + r * h + r * (u / 2.0 + tau / (2.0 * PI) * x.sin()),
                r * (1.0 + x.cos()) / 2.0,
                -r * PI / (2.0 * tau) * x.sin(),
            )
        }
    }
}

/// What to fly, before timing: straights (length, m) and turns (signed angle, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Leg {
    Straight(f64),
    Turn(f64),
}

/// The kinematic truth at one instant, in the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position (m).
    pub pos: Vector3<f64>,
    /// Velocity relative to the Earth (m/s).
    pub vel: Vector3<f64>,
    /// Acceleration relative to the Earth frame (m/s²).
    pub acc: Vector3<f64>,
    /// Attitude, body FRD → NED.
    pub c_nb: Matrix3<f64>,
    /// Body rate relative to the local (Earth-fixed) frame, body axes (rad/s).
    pub w_nb_b: Vector3<f64>,
}

/// A planned flight: schedule plus the integrated horizontal track.
#[derive(Debug, Clone)]
pub struct Trajectory {
    segments: Vec<Segment>,
    speed: f64,
    /// Down coordinate (m), constant.
    down_m: f64,
    /// Horizontal offset added to the integrated track (m, north/east).
    offset_ne: [f64; 2],
    /// Gravity magnitude used for the coordinated-turn bank (m/s²).
    g_bank: f64,
    /// Grid step of the stored track (s).
    step: f64,
    /// Integrated north/east at every grid node, before the offset (m).
    nodes: Vec<[f64; 2]>,
    duration: f64,
}

/// Why a flight cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct PlanError(pub String);

const GL4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];

impl Trajectory {
    /// Plan `flight` for `duration_s` seconds. `waypoints_ne` (local north/east, m) are used by
    /// the waypoint pattern; other patterns are centred on the local origin. `down_m` is the
    /// constant local down coordinate of the flight; `g_bank` the gravity for the bank angle.
    pub fn plan(
        flight: &Flight,
        duration_s: f64,
        waypoints_ne: &[[f64; 2]],
        down_m: f64,
        g_bank: f64,
    ) -> Result<Trajectory, PlanError> {
        let v = flight.ground_speed_m_s;
        let rate_bank = g_bank * flight.max_bank_deg.to_radians().tan() / v;
        let rmax = flight.max_turn_rate_deg_s.to_radians().min(rate_bank);
        let radius = v / rmax;
        let tau = flight.turn_ramp_s;
        let axis = flight.heading_deg.to_radians();
        let leg = flight.leg_length_m;
        let step = 0.01;
        let build = |psi0: f64, legs: &[Leg], offset_ne: [f64; 2]| {
            let segments = time_legs(legs, psi0, v, rmax, tau, duration_s)?;
            Ok::<_, PlanError>(Trajectory::integrate(
                segments, v, down_m, offset_ne, g_bank, step, duration_s,
            ))
        };
        match flight.pattern {
            Pattern::Racetrack => {
                let legs = [
                    Leg::Straight(leg),
                    Leg::Turn(PI),
                    Leg::Straight(leg),
                    Leg::Turn(PI),
                ];
                build(axis, &legs, [0.0, 0.0]).map(Trajectory::centred)
            }
            Pattern::Lawnmower => {
                let n = flight.lawnmower_legs.max(2) as usize;
                let mut legs = Vec::new();
                let mut sign = 1.0;
                for _block in 0..64 {
                    for k in 0..n - 1 {
                        legs.push(Leg::Straight(leg));
                        legs.push(Leg::Turn(sign * PI));
                        if k + 1 < n - 1 {
                            sign = -sign;
                        }
                    }
                    if legs.len() as f64 * (leg / v) > 2.0 * duration_s {
                        break;
                    }
                }
                build(axis, &legs, [0.0, 0.0]).map(Trajectory::centred)
            }
            Pattern::FigureEight => {
                // Legs at ±h0 from the axis' normal, turns of 360° − 2·h0: closed for ideal turns
                // when leg = 2 R tan h0. The ramps shift it a little: one secant step on the leg
                // length cancels the drift per cycle.
                let h0 = (leg / (2.0 * radius)).atan();
                let turn = 2.0 * PI - 2.0 * h0;
                let psi0 = axis - PI / 2.0 + h0;
                let drift = |l: f64| -> Result<f64, PlanError> {
                    let half = [Leg::Straight(l), Leg::Turn(turn)];
                    let segs = time_legs(&half, psi0, v, rmax, tau, f64::INFINITY)?;
                    let t_end = segs.iter().map(|s| s.t0 + s.duration()).fold(0.0, f64::max);
                    let tr = Trajectory::integrate(segs, v, 0.0, [0.0; 2], g_bank, step, t_end);
                    let end = tr.nodes.last().copied().unwrap_or([0.0; 2]);
                    // Component of the half-cycle displacement along the axis' normal: the
                    // mirror half doubles it instead of cancelling it.
                    Ok(end[0] * (axis - PI / 2.0).cos() + end[1] * (axis - PI / 2.0).sin())
                };
                let d0 = drift(leg)?;
                let d1 = drift(leg + 1.0)?;
                let l = if (d1 - d0).abs() > 1e-9 {
                    leg - d0 / (d1 - d0)
                } else {
                    leg
                };
                if l <= 0.0 {
                    return Err(PlanError(format!(
                        "figure-eight: leg {leg} m too short for the turn radius {radius:.0} m"
                    )));
                }
                let legs = [
                    Leg::Straight(l),
                    Leg::Turn(turn),
                    Leg::Straight(l),
                    Leg::Turn(-turn),
                ];
                // Start half a leg before the crossing point, which is the centre.
                let back = -l / 2.0;
                build(psi0, &legs, [back * psi0.cos(), back * psi0.sin()])
            }
            Pattern::Waypoints => {
                if waypoints_ne.len() < 2 {
                    return Err(PlanError("waypoints: need at least two".into()));
                }
                let n = waypoints_ne.len();
                let bearing = |a: [f64; 2], b: [f64; 2]| (b[1] - a[1]).atan2(b[0] - a[0]);
                let dist = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]).hypot(b[1] - a[1]);
                // Closed polygon: leg i goes from wp i to wp i+1 (mod n).
                let mut legs = Vec::new();
                let mut prev_d = 0.0;
                for lap in 0..1000 {
                    for i in 0..n {
                        let (a, b, c) = (
                            waypoints_ne[i],
                            waypoints_ne[(i + 1) % n],
                            waypoints_ne[(i + 2) % n],
                        );
                        let turn = orthonav_vision::crs::wrap_pi(bearing(b, c) - bearing(a, b));
                        let d = radius * (turn.abs() / 2.0).tan();
                        let straight = dist(a, b) - prev_d - d;
                        if straight < 0.0 || dist(a, b) < 1.0 {
                            return Err(PlanError(format!(
                                "waypoints {i} → {}: {:.0} m apart, too close for the turns \
                                 (radius {radius:.0} m)",
                                (i + 1) % n,
                                dist(a, b)
                            )));
                        }
                        legs.push(Leg::Straight(straight));
                        legs.push(Leg::Turn(turn));
                        prev_d = d;
                    }
                    let _ = lap;
                    let total: f64 = legs
                        .iter()
                        .map(|l| match l {
                            Leg::Straight(x) => x / v,
                            Leg::Turn(a) => a.abs() / rmax,
                        })
                        .sum();
                    if total > duration_s + 10.0 {
                        break;
                    }
                }
                let psi0 = bearing(waypoints_ne[0], waypoints_ne[1]);
                build(psi0, &legs, waypoints_ne[0])
            }
        }
    }

    fn integrate(
        segments: Vec<Segment>,
        speed: f64,
        down_m: f64,
        offset_ne: [f64; 2],
        g_bank: f64,
        step: f64,
        duration: f64,
    ) -> Trajectory {
        let mut tr = Trajectory {
            segments,
            speed,
            down_m,
            offset_ne,
            g_bank,
            step,
            nodes: Vec::new(),
            duration,
        };
        let n = (duration / step).ceil() as usize + 2;
        let mut p = [0.0, 0.0];
        tr.nodes.reserve(n + 1);
        tr.nodes.push(p);
        for k in 0..n {
            let (a, b) = (k as f64 * step, (k + 1) as f64 * step);
            let (mid, half) = ((a + b) / 2.0, (b - a) / 2.0);
            for (x, w) in GL4 {
                let (psi, _, _) = tr.heading(mid + half * x);
                p[0] += w * half * speed * psi.cos();
                p[1] += w * half * speed * psi.sin();
            }
            tr.nodes.push(p);
        }
        tr
    }

    /// Shift so that the bounding box of the whole flight is centred on the origin.
    fn centred(mut self) -> Trajectory {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let last = ((self.duration / self.step).ceil() as usize + 1).min(self.nodes.len());
        for p in &self.nodes[..last] {
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        self.offset_ne = [-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0];
        self
    }

    /// Heading, turn rate, turn acceleration at time `t` (s).
    fn heading(&self, t: f64) -> (f64, f64, f64) {
        // Segments are sorted by t0; binary search the last one starting at or before t.
        let i = self
            .segments
            .partition_point(|s| s.t0 <= t)
            .saturating_sub(1);
        match self.segments.get(i) {
            Some(s) => s.eval(t - s.t0),
            None => (0.0, 0.0, 0.0),
        }
    }

    /// Planned duration (s).
    pub fn duration_s(&self) -> f64 {
        self.duration
    }

    /// The full kinematic state at time `t` (s).
    pub fn at(&self, t: f64) -> Kinematics {
        let (psi, w, wdot) = self.heading(t);
        let v = self.speed;
        let (s, c) = psi.sin_cos();
        // Horizontal position: quintic Hermite between grid nodes.
        let k = ((t / self.step).floor().max(0.0) as usize).min(self.nodes.len().saturating_sub(2));
        let (ta, tb) = (k as f64 * self.step, (k + 1) as f64 * self.step);
        let h = tb - ta;
        let u = (t - ta) / h;
        let ends = |tt: f64| {
            let (p2, w2, _) = self.heading(tt);
            let (s2, c2) = p2.sin_cos();
            ([v * c2, v * s2], [-v * w2 * s2, v * w2 * c2])
        };
        let (va, aa) = ends(ta);
        let (vb, ab) = ends(tb);
        let pa = self.nodes.get(k).copied().unwrap_or([0.0; 2]);
        let pb = self.nodes.get(k + 1).copied().unwrap_or(pa);
        let (u2, u3) = (u * u, u * u * u);
        let (u4, u5) = (u3 * u, u3 * u2);
        let h00 = 1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5;
        let h10 = u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5;
        let h20 = 0.5 * u2 - 1.5 * u3 + 1.5 * u4 - 0.5 * u5;
        let h01 = 10.0 * u3 - 15.0 * u4 + 6.0 * u5;
        let h11 = -4.0 * u3 + 7.0 * u4 - 3.0 * u5;
        let h21 = 0.5 * u3 - u4 + 0.5 * u5;
        let mut pos = [0.0; 2];
        for i in 0..2 {
            pos[i] = h00 * pa[i]
                + h10 * h * va[i]
                + h20 * h * h * aa[i]
                + h01 * pb[i]
                + h11 * h * vb[i]
                + h21 * h * h * ab[i]
                + self.offset_ne[i];
        }
        // Coordinated turn: bank φ = atan(v ψ̇ / g), level flight (pitch 0, no sideslip).
        let q = v * w / self.g_bank;
        let phi = q.atan();
        let phidot = (v * wdot / self.g_bank) / (1.0 + q * q);
        let (sp, cp) = phi.sin_cos();
        let c_nb = rot_z(psi) * rot_x(phi);
        // Euler-rate to body-rate for yaw-pitch-roll with pitch 0.
        let w_nb_b = Vector3::new(phidot, w * sp, w * cp);
        Kinematics {
            pos: Vector3::new(pos[0], pos[1], self.down_m),
            vel: Vector3::new(v * c, v * s, 0.0),
            acc: Vector3::new(-v * w * s, v * w * c, 0.0),
            c_nb,
            w_nb_b,
        }
    }
}

/// Lay legs out in time with turn-rate limit `rmax` and ramps `tau`, until `duration` is covered
/// (legs repeat cyclically).
fn time_legs(
    legs: &[Leg],
    psi0: f64,
    v: f64,
    rmax: f64,
    tau: f64,
    duration: f64,
) -> Result<Vec<Segment>, PlanError> {
    let mut out = Vec::new();
    let (mut t, mut psi) = (0.0, psi0);
    let limit = if duration.is_finite() {
        duration + 1.0
    } else {
        f64::INFINITY
    };
    let mut i = 0usize;
    while t <= limit {
        let Some(leg) = legs.get(i % legs.len().max(1)) else {
            return Err(PlanError("empty flight plan".into()));
        };
        match *leg {
            Leg::Straight(len) => {
                let hold = len.max(0.0) / v;
                out.push(Segment {
                    t0: t,
                    ramp_s: 0.0,
                    hold_s: hold,
                    rate: 0.0,
                    psi0: psi,
                });
                t += hold;
            }
            Leg::Turn(angle) => {
                let (rate, hold) = if angle.abs() >= rmax * tau {
                    (angle.signum() * rmax, angle.abs() / rmax - tau)
                } else {
                    (angle / tau, 0.0)
                };
                out.push(Segment {
                    t0: t,
                    ramp_s: tau,
                    hold_s: hold,
                    rate,
                    psi0: psi,
                });
                t += 2.0 * tau + hold;
                psi += angle;
            }
        }
        i += 1;
        if !duration.is_finite() && i >= legs.len() {
            break;
        }
        if out.len() > 10_000_000 {
            return Err(PlanError("flight plan too long".into()));
        }
    }
    Ok(out)
}

/// Rotation about the down axis by `a` (yaw).
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Rotation about the forward axis by `a` (roll).
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(pattern: Pattern) -> Flight {
        Flight {
            pattern,
            center_east_m: None,
            center_north_m: None,
            center_lat_deg: None,
            center_lon_deg: None,
            leg_length_m: 1000.0,
            heading_deg: 90.0,
            lawnmower_legs: 4,
            waypoints_en_m: vec![],
            ground_speed_m_s: 25.0,
            height_agl_m: 600.0,
            max_bank_deg: 20.0,
            max_turn_rate_deg_s: 10.0,
            turn_ramp_s: 3.0,
        }
    }

    #[test]
    fn position_interpolation_is_consistent_with_velocity_and_acceleration() {
        let tr = Trajectory::plan(&flight(Pattern::FigureEight), 200.0, &[], -600.0, 9.81).unwrap();
        for &t in &[0.3, 17.123, 55.5, 101.0, 180.7] {
            let h = 1e-3;
            let (a, b, c) = (tr.at(t - h), tr.at(t), tr.at(t + h));
            let v_num = (c.pos - a.pos) / (2.0 * h);
            let a_num = (c.pos - 2.0 * b.pos + a.pos) / (h * h);
            assert!(
                (v_num - b.vel).norm() < 1e-6,
                "t {t}: v {v_num} vs {}",
                b.vel
            );
            assert!(
                (a_num - b.acc).norm() < 1e-3,
                "t {t}: a {a_num} vs {}",
                b.acc
            );
        }
    }

    #[test]
    fn figure_eight_closes_and_turns_both_ways() {
        let tr = Trajectory::plan(&flight(Pattern::FigureEight), 400.0, &[], -600.0, 9.81).unwrap();
        let cycle: f64 = tr.segments[..4].iter().map(Segment::duration).sum();
        let p0 = tr.at(0.0).pos;
        let p1 = tr.at(cycle).pos;
        assert!(
            (p1 - p0).norm() < 0.5,
            "closure error {} m",
            (p1 - p0).norm()
        );
        let (mut left, mut right) = (false, false);
        for k in 0..400 {
            let w = tr.at(k as f64).w_nb_b.z;
            left |= w < -0.05;
            right |= w > 0.05;
        }
        assert!(left && right);
    }
}
