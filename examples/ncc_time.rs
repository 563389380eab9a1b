//! Times the FFT NCC on raw little-endian f32 rasters (for the side-by-side benchmark with
//! OpenCV in `bench/ncc_vs_opencv.py`) and writes the score surface for comparison.
//!
//! ```text
//! ncc_time IMAGE.f32 W H TEMPLATE.f32 TW TH REPEATS OUT.f32
//! ```
//! Prints one JSON line: `{"median_ms", "min_ms", "surface_w", "surface_h"}`.

use std::time::Instant;

use orthonav_vision::matcher::{
    FeatureConfig, MapIndex, Matcher, NccMatcher, Template, WindowRect,
};

fn read_f32(path: &str, n: usize) -> Result<Vec<f32>, String> {
    let b = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    if b.len() != n * 4 {
        return Err(format!("{path}: {} bytes, expected {}", b.len(), n * 4));
    }
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 9 {
        return Err("usage: ncc_time IMAGE.f32 W H TEMPLATE.f32 TW TH REPEATS OUT.f32".into());
    }
    let p = |s: &str| s.parse::<usize>().map_err(|e| format!("{s}: {e}"));
    let (w, h, tw, th, reps) = (p(&a[2])?, p(&a[3])?, p(&a[5])?, p(&a[6])?, p(&a[7])?.max(1));
    let img = read_f32(&a[1], w * h)?;
    let tpl = read_f32(&a[4], tw * th)?;
    let cfg = FeatureConfig::default();
    let map = MapIndex::new(img, w, h, &cfg).map_err(|e| e.to_string())?;
    let t = Template::new(tpl, vec![true; tw * th], tw, th, &cfg).map_err(|e| e.to_string())?;
    let m = NccMatcher;
    let win = WindowRect {
        x0: 0,
        y0: 0,
        width: w,
        height: h,
    };
    let mut times = Vec::with_capacity(reps);
    let mut out = None;
    for _ in 0..reps {
        let t0 = Instant::now();
        let s = m.score_surface(&t, &map, win).map_err(|e| e.to_string())?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        out = Some(s);
    }
    let s = out.ok_or("no run")?;
    let bytes: Vec<u8> = s.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&a[8], bytes).map_err(|e| e.to_string())?;
    times.sort_by(|x, y| x.total_cmp(y));
    println!(
        "{{\"median_ms\": {:.4}, \"min_ms\": {:.4}, \"surface_w\": {}, \"surface_h\": {}}}",
        times[times.len() / 2],
        times[0],
        s.width,
        s.height
    );
    Ok(())
}
