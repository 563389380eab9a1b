//! The simulated world: the local frame, the truth trajectory, and what an ideal IMU and the
//! truth topic read from them.

use super::error::SimError;
use super::trajectory::Trajectory;
use crate::messages::TruthPose;
use crate::scenario::Scenario;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame, normal_gravity_m_s2};
use orthonav_filter::mechanization;

/// The simulated world: local frame, trajectory, and (optionally) the camera renderer.
pub struct World {
    /// The local NED frame of the log.
    pub frame: LocalFrame,
    /// The truth.
    pub trajectory: Trajectory,
    /// Ground elevation above the ellipsoid (m).
    pub ground_alt_m: f64,
}

/// Plan the truth of a scenario around a known geodetic centre (the map centre, or the
/// scenario's `center_lat_deg/lon_deg`). `waypoints_ne` are local north/east (m).
pub fn plan_world(
    scenario: &Scenario,
    center: (f64, f64),
    waypoints_ne: &[[f64; 2]],
) -> Result<World, SimError> {
    let f = &scenario.flight;
    let origin = Geodetic::from_degrees(center.0, center.1, scenario.ground_alt_m);
    let frame = LocalFrame::new(origin);
    let g_bank = normal_gravity_m_s2(origin.lat_rad, scenario.ground_alt_m + f.height_agl_m);
    let down = -f.height_agl_m;
    let trajectory = Trajectory::plan(f, scenario.duration_s, waypoints_ne, down, g_bank)?;
    Ok(World {
        frame,
        trajectory,
        ground_alt_m: scenario.ground_alt_m,
    })
}

/// The noise-free IMU sample over `(t1 − dt, t1]`, body FRD: the coning-compensated attitude
/// increment relative to inertial space and the sculling-compensated specific force, as rates
/// (the filter's IMU sample contract, [`mechanization::ideal_imu_sample`]).
pub fn ideal_imu(world: &World, t0: f64, t1: f64) -> (Vector3<f64>, Vector3<f64>) {
    let omega = world.frame.earth_rate_ned();
    let (start, end) = (world.trajectory.at(t0), world.trajectory.at(t1));
    mechanization::ideal_imu_sample(&world.frame, t1 - t0, &start.c_nb, &end.c_nb, |s| {
        let k = world.trajectory.at(t0 + s);
        k.acc + 2.0 * omega.cross(&k.vel) - world.frame.gravity_ned(&k.pos)
    })
}

fn quat_wxyz(c: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*c));
    // One hemisphere (w ≥ 0) so equal attitudes give equal numbers.
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// The truth pose message at time `t` (s).
pub fn truth_pose(world: &World, t: f64) -> TruthPose {
    let k = world.trajectory.at(t);
    let g = world.frame.to_geodetic(&k.pos);
    TruthPose {
        lat_deg: g.lat_rad.to_degrees(),
        lon_deg: g.lon_rad.to_degrees(),
        alt_m: g.height_m,
        pos_ned_m: k.pos.into(),
        vel_ned_m_s: k.vel.into(),
        q_ned_body: quat_wxyz(&k.c_nb),
    }
}
