//! PNG or JPEG with a world file (`.pgw`, `.jgw`, `.tfw`, `.wld`) and a CRS given by the user.

use std::path::{Path, PathBuf};

use super::bands::build_gray;
use super::error::MapError;
use super::options::MapOptions;
use super::raster::{GeoMap, GeoTransform, check_size};

/// World-file names tried next to an image, in order: `<stem>.<x>w` style (`.pgw`, `.jgw`),
/// `.tfw`, `.wld`, and `<file>.<ext>w` (e.g. `map.pngw`).
fn world_file_candidates(path: &Path) -> Vec<PathBuf> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let short = match ext.as_str() {
        "png" => "pgw",
        "jpg" | "jpeg" => "jgw",
        _ => "wld",
    };
    let mut v = vec![
        path.with_extension(short),
        path.with_extension(short.to_ascii_uppercase()),
        path.with_extension("tfw"),
        path.with_extension("wld"),
    ];
    v.push(path.with_extension(format!("{ext}w")));
    v
}

/// Parses a world file: six numbers A, D, B, E, C, F (pixel size x, rotation terms, negative pixel
/// size y, centre of the upper-left pixel).
pub fn parse_world_file(text: &str) -> Result<GeoTransform, String> {
    let vals: Vec<f64> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    if vals.len() != 6 {
        return Err(format!("{} numbers, expected 6", vals.len()));
    }
    let (a, d, b, e, c, f) = (vals[0], vals[1], vals[2], vals[3], vals[4], vals[5]);
    if d != 0.0 || b != 0.0 {
        return Err(format!(
            "rotation terms ({d}, {b}) are not zero; only north-up maps are supported"
        ));
    }
    if e.is_nan() || e >= 0.0 {
        return Err(format!(
            "line 4 (pixel size in y) is {e}; a north-up world file has it negative"
        ));
    }
    let t = GeoTransform {
        origin_east: c - 0.5 * a,
        origin_north: f - 0.5 * e,
        pixel_size_east: a,
        pixel_size_north: -e,
    };
    t.validate()?;
    Ok(t)
}

/// Opens a PNG or JPEG georeferenced by the world file beside it.
pub(super) fn open_with_world_file(path: &Path, options: &MapOptions) -> Result<GeoMap, MapError> {
    let crs = options.crs_override.ok_or_else(|| MapError::MissingCrs {
        path: path.to_path_buf(),
    })?;
    let candidates = world_file_candidates(path);
    let wf = candidates
        .iter()
        .find(|c| c.is_file())
        .ok_or_else(|| MapError::WorldFile {
            path: path.to_path_buf(),
            reason: format!(
                "none found (tried {})",
                candidates
                    .iter()
                    .filter_map(|c| c.file_name().and_then(|n| n.to_str()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
    let text = std::fs::read_to_string(wf).map_err(|source| MapError::Io {
        path: wf.clone(),
        source,
    })?;
    let transform = parse_world_file(&text).map_err(|reason| MapError::WorldFile {
        path: path.to_path_buf(),
        reason: format!("{}: {reason}", wf.display()),
    })?;
    let img = image::ImageReader::open(path)
        .map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .decode()
        .map_err(|e| MapError::Decode {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    let (w, h) = (img.width(), img.height());
    check_size(path, w, h)?;
    let (bands, samples): (u16, Vec<f32>) = match img.color().channel_count() {
        1 => (1, img.to_luma32f().into_raw()),
        2 => (2, img.to_luma_alpha32f().into_raw()),
        3 => (3, img.to_rgb32f().into_raw()),
        _ => (4, img.to_rgba32f().into_raw()),
    };
    let map = build_gray(
        path,
        w,
        h,
        bands,
        &samples,
        options.gray,
        None,
        crs,
        transform,
    )?;
    // A PNG's second or fourth channel is its alpha, not imagery.
    let file_bands = if img.color().has_alpha() {
        bands - 1
    } else {
        bands
    };
    Ok(GeoMap { file_bands, ..map })
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_file_parsing() {
        let t = parse_world_file("5.0\n0.0\n0.0\n-5.0\n485902.5\n5209245.5\n").unwrap();
        assert_eq!(t.origin_east, 485900.0);
        assert_eq!(t.origin_north, 5209248.0);
        assert_eq!((t.pixel_size_east, t.pixel_size_north), (5.0, 5.0));
        assert!(
            parse_world_file("5 0.1 0 -5 0 0")
                .unwrap_err()
                .contains("rotation")
        );
        assert!(parse_world_file("5 0 0 -5 0").is_err());
        assert!(parse_world_file("5 0 0 5 0 0").is_err());
        assert!(parse_world_file("5 0 0 -5 x 0").is_err());
    }
}
