//! Bands: how a multi-band file becomes a gray raster ([`GrayConversion`]), the bands a camera
//! records ([`BandSet`]), and splitting a frame into them.
//!
//! Multi-band to gray: by default the Rec. 601 luma of R, G, B (0.299 R + 0.587 G + 0.114 B, the
//! weighting of the analogue video cameras the thesis flew), scaled to 0..1. [`GrayConversion`]
//! can select one band instead, e.g. the near-infrared band 4 of NAIP.

use std::path::Path;

use super::error::MapError;
use super::raster::{GeoMap, GeoTransform, GrayF32};
use crate::crs::Crs;

/// How a multi-band image becomes the gray raster.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GrayConversion {
    /// Rec. 601 luma of bands 1–3 (R, G, B); a 1- or 2-band image uses band 1.
    #[default]
    Luma,
    /// Band 4 (near-infrared in NAIP); an error if the image has fewer bands.
    Nir,
    /// One band, numbered from 1.
    Band(u16),
}

impl std::str::FromStr for GrayConversion {
    type Err = String;

    /// `luma`, `nir` or `bandN` (N from 1), as the command lines take it.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "luma" => Ok(GrayConversion::Luma),
            "nir" => Ok(GrayConversion::Nir),
            _ => s
                .strip_prefix("band")
                .and_then(|n| n.parse().ok())
                .filter(|&n: &u16| n >= 1)
                .map(GrayConversion::Band)
                .ok_or_else(|| format!("{s:?}: expected luma, nir or bandN (N from 1)")),
        }
    }
}

/// The bands a camera records, each as a conversion of the map's bands: one for a gray
/// camera, three for an RGB one (`rgb` = bands 1, 2, 3), four for RGB plus near-infrared
/// (`rgbn` = bands 1–4, NAIP's own). A frame carries them as its channels, in the same order
/// ([`BandSet::split_frame`]). In configuration files: a name as the command lines take it
/// (`"rgb"`, `"band2,nir"`), one [`GrayConversion`] (`{ band = 2 }`), or a list of them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(transparent)]
pub struct BandSet(pub Vec<GrayConversion>);

impl BandSet {
    /// The frame's bands ([`split_channels`] for this many bands).
    pub fn split_frame(&self, img: &image::DynamicImage) -> Result<Vec<image::GrayImage>, String> {
        split_channels(img, self.0.len()).map_err(|e| format!("{e} ({})", self.names()))
    }

    /// The bands' names, comma-separated (`band1,band2,nir`).
    pub fn names(&self) -> String {
        self.0
            .iter()
            .map(|b| match b {
                GrayConversion::Luma => "luma".to_string(),
                GrayConversion::Nir => "nir".to_string(),
                GrayConversion::Band(n) => format!("band{n}"),
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// A frame's `n` bands: its first `n` channels, in order; a one-band camera's colour frame is
/// taken as its gray (luma). A frame with fewer channels is an error.
pub fn split_channels(
    img: &image::DynamicImage,
    n: usize,
) -> Result<Vec<image::GrayImage>, String> {
    let channels = img.color().channel_count() as usize;
    if n <= 1 {
        return Ok(vec![img.to_luma8()]);
    }
    if channels < n {
        return Err(format!(
            "the frame has {channels} channel(s), fewer than the {n} bands matched"
        ));
    }
    let rgba = img.to_rgba8();
    Ok((0..n)
        .map(|k| {
            image::GrayImage::from_fn(img.width(), img.height(), |x, y| {
                image::Luma([rgba.get_pixel(x, y).0[k]])
            })
        })
        .collect())
}

impl<'de> serde::Deserialize<'de> for BandSet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = BandSet;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a band name (luma, nir, bandN, rgb, rgbn, or a comma-separated list), { band = N }, or a list of them")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<BandSet, E> {
                v.parse().map_err(E::custom)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, m: A) -> Result<BandSet, A::Error> {
                let one = serde::Deserialize::deserialize(
                    serde::de::value::MapAccessDeserializer::new(m),
                )?;
                Ok(BandSet(vec![one]))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut s: A,
            ) -> Result<BandSet, A::Error> {
                let mut v = Vec::new();
                while let Some(b) = s.next_element()? {
                    v.push(b);
                }
                if v.is_empty() {
                    return Err(serde::de::Error::custom("no band given"));
                }
                Ok(BandSet(v))
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl Default for BandSet {
    /// One band, luma.
    fn default() -> Self {
        BandSet(vec![GrayConversion::Luma])
    }
}

impl std::str::FromStr for BandSet {
    type Err = String;

    /// `rgb`, `rgbn`, or a comma-separated list of [`GrayConversion`] names (`luma`,
    /// `band2,nir`, …).
    fn from_str(s: &str) -> Result<Self, String> {
        let band = GrayConversion::Band;
        match s {
            "rgb" => Ok(BandSet(vec![band(1), band(2), band(3)])),
            "rgbn" => Ok(BandSet(vec![band(1), band(2), band(3), band(4)])),
            _ => s
                .split(',')
                .map(|b| b.trim().parse())
                .collect::<Result<Vec<_>, _>>()
                .map(BandSet)
                .map_err(|e| format!("{e}; or rgb, rgbn, or a comma-separated list")),
        }
    }
}

/// Interleaved samples (0..1 for integer types) → gray map.
#[allow(clippy::too_many_arguments)]
pub(super) fn build_gray(
    path: &Path,
    w: u32,
    h: u32,
    bands: u16,
    samples: &[f32],
    conv: GrayConversion,
    nodata: Option<f32>,
    crs: Crs,
    transform: GeoTransform,
) -> Result<GeoMap, MapError> {
    let nb = bands as usize;
    let npx = w as usize * h as usize;
    if nb == 0 || samples.len() != npx * nb {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: format!(
                "{} samples for {w}×{h} pixels of {bands} bands (planar layout?)",
                samples.len()
            ),
        });
    }
    let band_index = |b: u16| -> Result<usize, MapError> {
        if b == 0 || b > bands {
            Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!("band {b} requested, the image has {bands} band(s)"),
            })
        } else {
            Ok(b as usize - 1)
        }
    };
    let mut gray = Vec::with_capacity(npx);
    match conv {
        GrayConversion::Luma if nb >= 3 => {
            for px in samples.chunks_exact(nb) {
                gray.push(0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2]);
            }
        }
        GrayConversion::Luma => gray.extend(samples.chunks_exact(nb).map(|px| px[0])),
        GrayConversion::Nir => {
            let b = band_index(4)?;
            gray.extend(samples.chunks_exact(nb).map(|px| px[b]));
        }
        GrayConversion::Band(n) => {
            let b = band_index(n)?;
            gray.extend(samples.chunks_exact(nb).map(|px| px[b]));
        }
    }
    let valid = nodata.and_then(|nd| {
        let v: Vec<bool> = samples
            .chunks_exact(nb)
            .map(|px| px.iter().any(|&s| s != nd))
            .collect();
        if v.iter().all(|x| *x) { None } else { Some(v) }
    });
    if let Some(i) = gray.iter().position(|v| !v.is_finite()) {
        // Float rasters may carry NaN as no-data: only acceptable if masked.
        let masked = valid.as_ref().is_some_and(|m| !m[i]);
        if !masked {
            return Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!(
                    "non-finite sample at col {}, row {} not marked no-data",
                    i % w as usize,
                    i / w as usize
                ),
            });
        }
    }
    if let Some(m) = &valid {
        for (g, ok) in gray.iter_mut().zip(m) {
            if !ok || !g.is_finite() {
                *g = 0.0;
            }
        }
    }
    let img = GrayF32::from_raw(w, h, gray).ok_or_else(|| MapError::UnsupportedLayout {
        path: path.to_path_buf(),
        reason: "raster size mismatch".into(),
    })?;
    transform
        .validate()
        .map_err(|reason| MapError::BadGeoreference {
            path: path.to_path_buf(),
            reason,
        })?;
    Ok(GeoMap {
        crs,
        transform,
        gray: img,
        valid,
        file_bands: bands,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_conversions_parse_from_their_command_line_names() {
        let parse = |s: &str| s.parse::<GrayConversion>();
        assert_eq!(parse("luma"), Ok(GrayConversion::Luma));
        assert_eq!(parse("nir"), Ok(GrayConversion::Nir));
        assert_eq!(parse("band3"), Ok(GrayConversion::Band(3)));
        for bad in ["band0", "band", "NIR", "band-1", "red"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("luma, nir or bandN"), "{e}");
        }
    }

    #[test]
    fn band_sets_parse_from_their_command_line_names() {
        let parse = |s: &str| s.parse::<BandSet>().map(|b| b.0);
        let b = GrayConversion::Band;
        assert_eq!(parse("luma"), Ok(vec![GrayConversion::Luma]));
        assert_eq!(parse("rgb"), Ok(vec![b(1), b(2), b(3)]));
        assert_eq!(parse("rgbn"), Ok(vec![b(1), b(2), b(3), b(4)]));
        assert_eq!(parse("band2, nir"), Ok(vec![b(2), GrayConversion::Nir]));
        assert_eq!(BandSet::default().0, vec![GrayConversion::Luma]);
        for bad in ["", "rgb,", "red,nir"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains("rgbn"), "{e}");
        }
    }
}
