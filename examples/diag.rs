use nalgebra::{Quaternion, Rotation3, UnitQuaternion};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_replay::LogMessage;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator, SearchWindow};
use orthonav_vision::map::GeoMap;
use std::sync::Arc;

fn main() {
    let (msgs, _) = orthonav_replay::read_all(std::path::Path::new("data/default.mcap")).unwrap();
    let map = Arc::new(GeoMap::open(std::path::Path::new("data/naip_2018.tif"), None).unwrap());
    let loc = Locator::new(map.clone(), LocateConfig::default()).unwrap();
    let mut origin = None;
    let mut truth = Vec::new();
    let mut frames = Vec::new();
    for m in msgs {
        match m {
            LogMessage::Origin(o) => origin = Some(o.msg),
            LogMessage::Truth(t) => truth.push(t),
            LogMessage::CameraImage(f) => frames.push(f),
            _ => {}
        }
    }
    let o = origin.unwrap();
    let frame = LocalFrame::new(Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.alt_m));
    let intr = Intrinsics::thesis_360x288();
    for f in frames.iter().step_by(10) {
        let t = truth.iter().min_by_key(|x| (x.t.0 - f.t.0).abs()).unwrap();
        let p = nalgebra::Vector3::from(t.msg.pos_ned_m);
        let g = frame.to_geodetic(&p);
        let (e, n) = map.crs.from_geodetic(g.lat_rad, g.lon_rad);
        let [w, x, y, z] = t.msg.q_ned_body;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let c_here = frame.r_local_from_ned_at(&p).transpose() * q.to_rotation_matrix().matrix();
        let qh = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(c_here));
        let gamma = map.crs.grid_convergence_rad(e, n);
        let pose = CameraPose::from_ned_attitude(e, n, g.height_m - o.ground_alt_m.unwrap(), &qh, gamma, nadir_mount());
        let img = image::load_from_memory(&f.msg.data).unwrap().to_luma8();
        let (roll, _, _) = q.euler_angles();
        let prior = CameraPose { east_m: e + 15.0, north_m: n - 10.0, ..pose };
        let r = loc.locate(&img, &intr, &prior, SearchWindow { sigma_east_m: 20.0, sigma_north_m: 20.0, radius_m: 100.0 });
        match r {
            Ok(fix) => println!("t {:6.1} roll {:5.1}  err E {:7.2} N {:7.2}  score {:.3}", f.t.as_secs_f64(), roll.to_degrees(), fix.east_m - e, fix.north_m - n, fix.score),
            Err(x) => println!("t {:6.1} roll {:5.1}  refused {x}", f.t.as_secs_f64(), roll.to_degrees()),
        }
    }
}
