//! Any bytes through the GeoTIFF map reader (georeference tags, GeoKeys, pixels): a typed error
//! or a map with a finite, positive georeference, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use orthonav_vision::map::{GeoMap, GrayConversion, MapOptions};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    // The first byte picks the gray conversion, so the band-selection paths are reached too.
    let (gray, bytes) = match data.split_first() {
        Some((b, rest)) => (
            match b % 4 {
                0 => GrayConversion::Luma,
                1 => GrayConversion::Nir,
                2 => GrayConversion::Band(1),
                _ => GrayConversion::Band(u16::from(*b)),
            },
            rest,
        ),
        None => (GrayConversion::Luma, data),
    };
    let options = MapOptions {
        crs_override: None,
        gray,
    };
    if let Ok(map) = GeoMap::geotiff_from_bytes(Path::new("fuzz.tif"), bytes, &options) {
        let t = map.transform;
        assert!(
            t.pixel_size_east > 0.0 && t.pixel_size_north > 0.0 && t.pixel_size_east.is_finite()
        );
        assert!(t.origin_east.is_finite() && t.origin_north.is_finite());
        assert!(map.width() >= 2 && map.height() >= 2);
    }
});
