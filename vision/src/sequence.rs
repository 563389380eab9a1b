//! Locating a short sequence of frames at once: each frame is warped onto the map grid with its
//! own told pose, and the frames are matched together, so a fix sees the ground of the whole
//! sequence instead of one footprint.
//!
//! Why: a footprint at 300 m holds a quarter of the structure of one at 600 m, and the trust test
//! refuses most of them. Over a few seconds the INS knows the relative motion between exposures
//! to centimetres or decimetres, far better than the absolute error the fix is after, so the
//! told poses register the frames to each other and only their common offset is unknown.
//!
//! Two ways of combining the frames ([`SequenceMode`]): one composite footprint (the frames'
//! samples averaged where they overlap) matched once, or each frame matched on its own and
//! the frames' standardised score surfaces averaged over the common offset
//! (`docs/decisions/2026-12-20-sequence-matching.md` says which was kept and why).

use nalgebra::Vector3;

use crate::camera::{CameraPose, Intrinsics};
use crate::locate::{Fix, Locator, Refusal, RejectReason, SearchWindow};
use crate::matcher::ScoreSurface;

/// One frame of a sequence: its bands (as [`Locator::locate_bands`] takes them) and the pose
/// told at its exposure.
#[derive(Debug, Clone)]
pub struct SequenceView<'a> {
    /// One 8-bit image per band of the map, in the map's order.
    pub bands: Vec<&'a image::GrayImage>,
    /// The told camera pose at the frame's exposure.
    pub prior: CameraPose,
}

/// How the frames of a sequence are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SequenceMode {
    /// The frames warped into one footprint (averaged where they overlap), matched once.
    Composite,
    /// Each frame matched on its own; the standardised score surfaces averaged per offset.
    SurfaceSum,
}

impl SequenceMode {
    /// The mode's name on command lines and in configurations.
    pub fn name(self) -> &'static str {
        match self {
            SequenceMode::Composite => "composite",
            SequenceMode::SurfaceSum => "surface-sum",
        }
    }

    /// The mode of a name ([`SequenceMode::name`]).
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "composite" => Some(SequenceMode::Composite),
            "surface-sum" => Some(SequenceMode::SurfaceSum),
            _ => None,
        }
    }
}

impl Locator {
    /// Locates a sequence of frames (oldest first) with one common offset of their told poses;
    /// the fix is that of the last view (its told position plus the offset). The search window
    /// is the last view's. One view is [`Locator::locate_bands`], bit for bit, in either mode.
    /// Deterministic: the same inputs give the same result.
    pub fn locate_sequence(
        &self,
        views: &[SequenceView<'_>],
        cam: &Intrinsics,
        window: SearchWindow,
        mode: SequenceMode,
    ) -> Result<Fix, Refusal> {
        let Some(last) = views.last() else {
            return Err(Refusal::BadGeometry);
        };
        if views.len() == 1 {
            return self.locate_bands(&last.bands, cam, &last.prior, window);
        }
        let level = self.level_for(cam, last.prior.height_agl_m);
        let downs = views
            .iter()
            .map(|v| self.downsample(&v.bands, cam, &v.prior, level))
            .collect::<Result<Vec<_>, _>>()?;
        self.best_trial(|dyaw, scale| {
            let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), dyaw);
            let priors: Vec<CameraPose> = views
                .iter()
                .map(|v| CameraPose {
                    r_grid_cam: turn * v.prior.r_grid_cam,
                    ..v.prior
                })
                .collect();
            let pairs: Vec<_> = downs.iter().zip(&priors).collect();
            match mode {
                SequenceMode::Composite => self
                    .prepare_views(&pairs, cam, window, scale, level)
                    .and_then(|p| {
                        let surface = self.score(&p)?;
                        let area_px = p.template.mask.iter().filter(|m| **m).count() as f64;
                        self.fix_from_surface(&surface, &p, area_px, &priors[priors.len() - 1])
                    }),
                SequenceMode::SurfaceSum => self.surface_sum(&pairs, cam, window, scale, level),
            }
        })
    }

    /// Locates the newest frames of a sequence (oldest first), as many as the structure they
    /// hold needs: the newest frame alone, then the newest 2, 4, 8 … and finally all of them,
    /// stopping at the first length the trust test accepts. The trust test is what says a
    /// footprint holds structure enough (a unique, distinct peak), so the length follows the
    /// ground, not a setting; doubling keeps the tries to about log₂ N. The fix and the number of
    /// frames it used; the refusal of the longest try when none is accepted (or the first
    /// error that is not a refusal after matching, when no try matched).
    pub fn locate_sequence_grown(
        &self,
        views: &[SequenceView<'_>],
        cam: &Intrinsics,
        window: SearchWindow,
        mode: SequenceMode,
    ) -> Result<(Fix, usize), Refusal> {
        let n = views.len();
        if n == 0 {
            return Err(Refusal::BadGeometry);
        }
        let mut last = None;
        let mut len = 1usize;
        loop {
            match self.locate_sequence(&views[n - len..], cam, window, mode) {
                Ok(fix) => return Ok((fix, len)),
                Err(Refusal::MapUnreadable(why)) => return Err(Refusal::MapUnreadable(why)),
                Err(r @ Refusal::Rejected { .. }) => last = Some(r),
                Err(r) => {
                    if !matches!(last, Some(Refusal::Rejected { .. })) {
                        last = Some(r);
                    }
                }
            }
            if len == n {
                break;
            }
            len = (len * 2).min(n);
        }
        Err(last.unwrap_or(Refusal::BadGeometry))
    }

    /// Each view matched on its own; the mean of the standardised surfaces over the offsets
    /// every view has a score at, read on the last view's window. The `peak_z` threshold is
    /// that of the union of the views' footprints.
    fn surface_sum(
        &self,
        views: &[(&crate::locate::Downsampled, &CameraPose)],
        cam: &Intrinsics,
        window: SearchWindow,
        scale: f64,
        level: crate::level::Level,
    ) -> Result<(Fix, Option<RejectReason>), Refusal> {
        let mut prepared = Vec::with_capacity(views.len());
        for v in views {
            let p = self.prepare_views(std::slice::from_ref(v), cam, window, scale, level)?;
            let s = standardised(self.score(&p)?);
            prepared.push((p, s));
        }
        let Some((p_ref, s_ref)) = prepared.last() else {
            return Err(Refusal::BadGeometry);
        };
        let mut sum = vec![0f32; s_ref.data.len()];
        let mut count = vec![0usize; s_ref.data.len()];
        for (p, s) in &prepared {
            // Offset (dx, dy) of the ref surface's (x, y): window.x0 + x − tx0.
            let ox = p_ref.window.x0 as isize - p_ref.tx0 - (p.window.x0 as isize - p.tx0);
            let oy = p_ref.window.y0 as isize - p_ref.ty0 - (p.window.y0 as isize - p.ty0);
            for y in 0..s_ref.height {
                let yk = y as isize + oy;
                if yk < 0 || yk >= s.height as isize {
                    continue;
                }
                for x in 0..s_ref.width {
                    let xk = x as isize + ox;
                    if xk < 0 || xk >= s.width as isize {
                        continue;
                    }
                    let v = s.data[yk as usize * s.width + xk as usize];
                    if v.is_finite() {
                        sum[y * s_ref.width + x] += v;
                        count[y * s_ref.width + x] += 1;
                    }
                }
            }
        }
        let n = prepared.len();
        let data = sum
            .iter()
            .zip(&count)
            .map(|(s, c)| {
                if *c == n {
                    s / n as f32
                } else {
                    f32::NEG_INFINITY
                }
            })
            .collect();
        let surface = ScoreSurface {
            width: s_ref.width,
            height: s_ref.height,
            data,
        };
        let area_px = union_area_px(prepared.iter().map(|(p, _)| p));
        self.fix_from_surface(&surface, p_ref, area_px, views[views.len() - 1].1)
    }
}

/// `(s − mean) / std` over the finite scores (the surface as it is when it has no spread).
fn standardised(mut s: ScoreSurface) -> ScoreSurface {
    let (mut n, mut s1, mut s2) = (0usize, 0f64, 0f64);
    for v in s.data.iter().filter(|v| v.is_finite()) {
        n += 1;
        s1 += f64::from(*v);
        s2 += f64::from(*v).powi(2);
    }
    if n < 2 {
        return s;
    }
    let mean = s1 / n as f64;
    let sd = (s2 / n as f64 - mean * mean).max(0.0).sqrt();
    if sd > 1e-12 {
        for v in s.data.iter_mut().filter(|v| v.is_finite()) {
            *v = ((f64::from(*v) - mean) / sd) as f32;
        }
    }
    s
}

/// Level pixels covered by at least one of the templates, each placed at its told position.
fn union_area_px<'a>(ps: impl Iterator<Item = &'a crate::locate::Prepared> + Clone) -> f64 {
    let x0 = ps.clone().map(|p| p.tx0).min().unwrap_or(0);
    let y0 = ps.clone().map(|p| p.ty0).min().unwrap_or(0);
    let x1 = ps
        .clone()
        .map(|p| p.tx0 + p.template.width as isize)
        .max()
        .unwrap_or(0);
    let y1 = ps
        .clone()
        .map(|p| p.ty0 + p.template.height as isize)
        .max()
        .unwrap_or(0);
    let w = (x1 - x0).max(0) as usize;
    let h = (y1 - y0).max(0) as usize;
    let mut covered = vec![false; w * h];
    for p in ps {
        let t = &p.template;
        for (i, m) in t.mask.iter().enumerate() {
            if *m {
                let x = (p.tx0 - x0) as usize + i % t.width;
                let y = (p.ty0 - y0) as usize + i / t.width;
                covered[y * w + x] = true;
            }
        }
    }
    covered.iter().filter(|c| **c).count() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::nadir_mount;
    use crate::crs::Crs;
    use crate::locate::LocateConfig;
    use crate::map::{GeoMap, GeoTransform, GrayF32};
    use crate::render::render_view;
    use std::sync::Arc;

    /// A 5 m map of non-repeating blocks at two scales (a hash of the block), deterministic.
    fn map() -> Arc<GeoMap> {
        let (w, h) = (400u32, 400u32);
        let hash = |a: u32, b: u32| -> f64 {
            let mut z = u64::from(a).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ u64::from(b);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let img = GrayF32::from_fn(w, h, |x, y| {
            let v = 0.2 + 0.4 * hash(x / 5, y / 4) + 0.3 * hash(1000 + x / 13, 1000 + y / 17);
            image::Luma([v.clamp(0.0, 1.0) as f32])
        });
        let t = GeoTransform {
            origin_east: 500_000.0,
            origin_north: 5_200_000.0,
            pixel_size_east: 5.0,
            pixel_size_north: 5.0,
        };
        Arc::new(GeoMap::from_parts(img, t, Crs::from_epsg(32614).unwrap()).unwrap())
    }

    fn track(
        n: usize,
        offset: (f64, f64),
        rel_err_m: f64,
    ) -> (Vec<image::GrayImage>, Vec<CameraPose>, CameraPose) {
        let m = map();
        let cam = Intrinsics::thesis_360x288();
        let yaw = 0.6f64;
        let (ce, cn) = (501_000.0, 5_199_000.0);
        let mut imgs = Vec::new();
        let mut told = Vec::new();
        let mut truth_last = None;
        for k in 0..n {
            let back = (n - 1 - k) as f64 * 25.0;
            let (e, nn) = (ce - back * yaw.sin(), cn - back * yaw.cos());
            let truth = CameraPose::from_body(e, nn, 300.0, 0.01, -0.01, yaw, nadir_mount());
            imgs.push(render_view(&m, &cam, &truth).unwrap());
            let wiggle = if k % 2 == 0 { rel_err_m } else { -rel_err_m };
            told.push(CameraPose {
                east_m: e + offset.0 + wiggle,
                north_m: nn + offset.1,
                ..truth
            });
            truth_last = Some(truth);
        }
        (imgs, told, truth_last.unwrap())
    }

    fn views<'a>(imgs: &'a [image::GrayImage], told: &[CameraPose]) -> Vec<SequenceView<'a>> {
        imgs.iter()
            .zip(told)
            .map(|(i, p)| SequenceView {
                bands: vec![i],
                prior: *p,
            })
            .collect()
    }

    fn window() -> SearchWindow {
        SearchWindow {
            sigma_east_m: 20.0,
            sigma_north_m: 20.0,
            radius_m: 100.0,
        }
    }

    #[test]
    fn one_view_is_the_single_frame_fix_bit_for_bit() {
        let loc = Locator::new(map(), LocateConfig::default()).unwrap();
        let cam = Intrinsics::thesis_360x288();
        let (imgs, told, _) = track(1, (13.0, -9.0), 0.0);
        let single = loc.locate_bands(&[&imgs[0]], &cam, &told[0], window());
        for mode in [SequenceMode::Composite, SequenceMode::SurfaceSum] {
            let seq = loc.locate_sequence(&views(&imgs, &told), &cam, window(), mode);
            assert_eq!(format!("{single:?}"), format!("{seq:?}"), "{mode:?}");
        }
    }

    #[test]
    fn a_grown_sequence_stops_at_the_first_length_accepted() {
        let cam = Intrinsics::thesis_360x288();
        let (imgs, told, _) = track(5, (13.0, -9.0), 0.0);
        let v = views(&imgs, &told);
        // Refused alone (Indistinct on this map at 300 m): the first of 2, 4, 5 frames accepted.
        let loc = Locator::new(map(), LocateConfig::default()).unwrap();
        let (g, n) = loc
            .locate_sequence_grown(&v, &cam, window(), SequenceMode::Composite)
            .unwrap();
        let tried: Vec<usize> = [1, 2, 4, 5].into_iter().filter(|k| *k < n).collect();
        assert!(n > 1 && [2, 4, 5].contains(&n), "{n}");
        for k in tried {
            let r = loc.locate_sequence(&v[5 - k..], &cam, window(), SequenceMode::Composite);
            assert!(matches!(r, Err(Refusal::Rejected { .. })), "{k}: {r:?}");
        }
        let direct = loc.locate_sequence(&v[5 - n..], &cam, window(), SequenceMode::Composite);
        assert_eq!(format!("{direct:?}"), format!("{:?}", Ok::<_, Refusal>(g)));
        // Accepted alone under a lower z threshold: the frame alone, bit for bit.
        let lenient = Locator::new(
            map(),
            LocateConfig {
                min_peak_z: crate::locate::PeakZRule::constant(4.0),
                ..LocateConfig::default()
            },
        )
        .unwrap();
        let single = lenient.locate_bands(&[&imgs[4]], &cam, &told[4], window());
        let f = single.as_ref().expect("accepted alone under z ≥ 4");
        let (g, n) = lenient
            .locate_sequence_grown(&v, &cam, window(), SequenceMode::Composite)
            .unwrap();
        assert_eq!((format!("{f:?}"), 1), (format!("{g:?}"), n));
        // A trust test nothing passes: every length tried, the longest's refusal returned.
        let strict = Locator::new(
            map(),
            LocateConfig {
                max_peak_ratio: 0.0,
                ..LocateConfig::default()
            },
        )
        .unwrap();
        let all = strict.locate_sequence(&v, &cam, window(), SequenceMode::Composite);
        let grown = strict.locate_sequence_grown(&v, &cam, window(), SequenceMode::Composite);
        assert!(matches!(all, Err(Refusal::Rejected { .. })), "{all:?}");
        assert_eq!(format!("{all:?}"), format!("{:?}", grown.map(|(f, _)| f)));
        assert!(matches!(
            loc.locate_sequence_grown(&[], &cam, window(), SequenceMode::Composite),
            Err(Refusal::BadGeometry)
        ));
    }

    #[test]
    fn a_sequence_recovers_the_common_offset_of_its_told_poses() {
        let loc = Locator::new(map(), LocateConfig::default()).unwrap();
        let cam = Intrinsics::thesis_360x288();
        let (imgs, told, truth) = track(5, (17.0, -12.0), 0.3);
        for mode in [SequenceMode::Composite, SequenceMode::SurfaceSum] {
            // The peak is what is tested here, accepted or not (trust is `matcher::trust`'s).
            let fix = match loc.locate_sequence(&views(&imgs, &told), &cam, window(), mode) {
                Ok(f) => f,
                Err(Refusal::Rejected { fix, .. }) => *fix,
                Err(e) => panic!("{mode:?}: {e}"),
            };
            let err = (fix.east_m - truth.east_m).hypot(fix.north_m - truth.north_m);
            assert!(err < 5.0, "{mode:?}: {err:.2} m off");
            // Deterministic.
            let again = loc.locate_sequence(&views(&imgs, &told), &cam, window(), mode);
            let again = match again {
                Ok(f) => f,
                Err(Refusal::Rejected { fix, .. }) => *fix,
                Err(e) => panic!("{mode:?}: {e}"),
            };
            assert_eq!(format!("{fix:?}"), format!("{again:?}"));
        }
    }

    #[test]
    fn the_composite_covers_more_ground_than_one_frame() {
        let loc = Locator::new(map(), LocateConfig::default()).unwrap();
        let cam = Intrinsics::thesis_360x288();
        let (imgs, told, _) = track(5, (0.0, 0.0), 0.0);
        let level = loc.level_for(&cam, 300.0);
        let downs: Vec<_> = imgs
            .iter()
            .zip(&told)
            .map(|(i, p)| loc.downsample(&[i], &cam, p, level).unwrap())
            .collect();
        let area = |k: usize| {
            let pairs: Vec<_> = downs[5 - k..].iter().zip(&told[5 - k..]).collect();
            let p = loc
                .prepare_views(&pairs, &cam, window(), 1.0, level)
                .unwrap();
            p.template.mask.iter().filter(|m| **m).count()
        };
        let (one, five) = (area(1), area(5));
        // 100 m of track over a 167 m long footprint: about 1.6 times the area.
        assert!(
            five as f64 > 1.4 * one as f64 && (five as f64) < 1.8 * one as f64,
            "{one} → {five}"
        );
    }

    #[test]
    fn an_empty_sequence_is_refused() {
        let loc = Locator::new(map(), LocateConfig::default()).unwrap();
        let cam = Intrinsics::thesis_360x288();
        assert!(matches!(
            loc.locate_sequence(&[], &cam, window(), SequenceMode::Composite),
            Err(Refusal::BadGeometry)
        ));
    }
}
