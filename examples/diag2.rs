use nalgebra::{Matrix2, Quaternion, UnitQuaternion, Vector2, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState, TimeNs};
use orthonav_replay::LogMessage;

fn main() {
    let path = std::env::args().nth(1).unwrap();
    let delay_ms: i64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let (msgs, _) = orthonav_replay::read_all(std::path::Path::new(&path)).unwrap();
    let mut origin = None;
    let mut truth = Vec::new();
    let mut imu = Vec::new();
    for m in msgs {
        match m {
            LogMessage::Origin(o) => origin = Some(o.msg),
            LogMessage::Truth(t) => truth.push(t),
            LogMessage::Imu(t) => imu.push(t),
            _ => {}
        }
    }
    let o = origin.unwrap();
    let frame = LocalFrame::new(Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.alt_m));
    let t0 = &truth[0];
    let [w, x, y, z] = t0.msg.q_ned_body;
    let nominal = NominalState {
        pos_ned_m: Vector3::from(t0.msg.pos_ned_m),
        vel_ned_m_s: Vector3::from(t0.msg.vel_ned_m_s),
        q_ned_body: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        accel_bias_m_s2: Vector3::zeros(),
    };
    let init = InitialState::with_default_sigmas(nominal);
    let mut nav = Navigator::new(frame, t0.t, init, FilterConfig::default());
    let mut pending: Vec<(TimeNs, Vector2<f64>)> = Vec::new();
    let mut ti = 0;
    for s in &imu {
        nav.predict(s.t, Vector3::from(s.msg.gyro_rad_s), Vector3::from(s.msg.accel_m_s2)).unwrap();
        // truth fixes at 5 Hz
        while ti < truth.len() && truth[ti].t <= s.t {
            if (truth[ti].t.0 / 1_000_000) % 200 == 0 {
                let p = truth[ti].msg.pos_ned_m;
                pending.push((truth[ti].t, Vector2::new(p[0], p[1])));
            }
            if (truth[ti].t.0 / 1_000_000) % 10000 == 0 {
                let p = nav.nominal().pos_ned_m;
                let tp = truth[ti].msg.pos_ned_m;
                let (_, _, yaw) = nav.nominal().q_ned_body.euler_angles();
                let [w, x, y, z] = truth[ti].msg.q_ned_body;
                let (_, _, ty) = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles();
                println!("t {:6.1} errN {:8.3} errE {:8.3} dyaw {:7.3}°", truth[ti].t.as_secs_f64(), p.x - tp[0], p.y - tp[1], (yaw - ty).to_degrees());
            }
            ti += 1;
        }
        let due: Vec<_> = pending.iter().filter(|(t, _)| s.t.0 >= t.0 + delay_ms * 1_000_000).cloned().collect();
        pending.retain(|(t, _)| s.t.0 < t.0 + delay_ms * 1_000_000);
        for (t, z) in due {
            let r = nav.fuse_horizontal_position(t, z, Matrix2::identity() * 4.0).unwrap();
            if !r.accepted {
                println!("rejected at {t}");
            }
        }
    }
}
