//! The covariance is honest over many flights, not only over the default one: eight flights of
//! the default scenario, each with its own seed and over its own ground (the pattern's centre
//! moved up to 500 m east and 600 m north of the map's centre), simulated and replayed
//! GPS-denied. One flight says little of consistency, since its errors are slow and every
//! flight over one track sees the same misregistration between the two years
//! (`docs/results/consistency.md`); averaged over the eight, the horizontal NEES must be near
//! the 2 of a consistent filter, and most epochs inside its 95 % bound.
//!
//! Means of so few flights spread by about ±0.5 (figures: `docs/results/consistency.md`).
//! `KEEP=1` keeps the logs in
//! `target/test-output/consistency_flights` for a look.

mod common;

use common::{default_config, replay_log, root};
use orthonav::service::Pacing;
use orthonav_replay::{Scenario, simulate};
use orthonav_vision::map::GeoMap;

/// Offsets of the pattern's centre from the map's centre, east and north (m), one per flight.
const CENTRE_OFFSETS_M: [(f64, f64); 8] = [
    (-420.0, 310.0),
    (250.0, -560.0),
    (480.0, 420.0),
    (-150.0, -280.0),
    (60.0, 590.0),
    (-490.0, -530.0),
    (330.0, 90.0),
    (-260.0, 540.0),
];

/// Horizontal NEES mean and fraction of epochs inside the 95 % bound of one flight.
fn fly(k: usize, base: &Scenario, centre: (f64, f64)) -> (f64, f64) {
    let data = root().join("data");
    let dir = root().join("target/test-output/consistency_flights");
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = base.clone();
    s.seed = 100 + k as u64;
    s.duration_s = 150.0;
    let (de, dn) = CENTRE_OFFSETS_M[k];
    s.flight.center_east_m = Some(centre.0 + de);
    s.flight.center_north_m = Some(centre.1 + dn);
    let log = dir.join(format!("flight{k}.mcap"));
    simulate(&s, &data, &log, &mut |_| {}).unwrap_or_else(|e| panic!("flight {k}: {e}"));
    let r = replay_log(&log, default_config(), None, Pacing::Replay, 1.0, None);
    if std::env::var_os("KEEP").is_none() {
        let _ = std::fs::remove_file(&log);
    }
    assert!(
        r.gps_denied_after_s.is_some(),
        "flight {k}: GPS never denied"
    );
    (r.nees.horizontal.mean, r.nees.horizontal.frac_within_95)
}

#[test]
fn eight_flights_over_different_ground_have_an_honest_horizontal_covariance() {
    let data = root().join("data");
    let base = Scenario::from_toml_file(&data.join("default.toml")).unwrap();
    let centre = GeoMap::open(&data.join(&base.camera_map), None)
        .unwrap()
        .centre();
    // Two flights at a time, one per core: the even ones here, the odd ones beside.
    let flights = |first: usize| -> Vec<(f64, f64)> {
        (first..CENTRE_OFFSETS_M.len())
            .step_by(2)
            .map(|k| fly(k, &base, centre))
            .collect()
    };
    let per_flight: Vec<(f64, f64)> = std::thread::scope(|scope| {
        let odd = scope.spawn(|| flights(1));
        let even = flights(0);
        even.into_iter().chain(odd.join().unwrap()).collect()
    });
    let n = per_flight.len() as f64;
    let mean_nees = per_flight.iter().map(|f| f.0).sum::<f64>() / n;
    let inside = per_flight.iter().map(|f| f.1).sum::<f64>() / n;
    println!(
        "horizontal NEES per flight (even, then odd) {:?}: mean {mean_nees:.2}, {inside:.3} of epochs inside the 95 % bound",
        per_flight
            .iter()
            .map(|f| (f.0 * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    // 2 for a consistent filter; eight flights of one sample each spread it by about ±0.5.
    assert!(
        (1.0..=3.5).contains(&mean_nees),
        "mean horizontal NEES {mean_nees:.2} over {n} flights, outside 1–3.5"
    );
    assert!(
        inside >= 0.85,
        "only {inside:.3} of epochs inside the 95 % horizontal NEES bound"
    );
}
