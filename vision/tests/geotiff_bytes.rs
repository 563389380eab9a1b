//! The CI stand-in of the `geotiff` fuzz target: GeoTIFF bytes, cut and with bytes changed
//! (header, IFD, georeference tags, GeoKeys, pixels), and arbitrary bytes after a TIFF header,
//! decode to a map or a typed error, never a panic.

use orthonav_vision::map::{GeoMap, GrayConversion, MapOptions};
use proptest::prelude::*;
use std::path::Path;

/// The fuzz seeds (fuzz/scripts/tiny_geotiff.py); their first byte is the fuzz target's choice
/// of gray conversion, not part of the TIFF.
const SEEDS: [&[u8]; 2] = [
    include_bytes!("../../fuzz/corpus/geotiff/utm-gray-4x4.tif"),
    include_bytes!("../../fuzz/corpus/geotiff/geographic-rgba-3x2-nir.tif"),
];

fn decode(bytes: &[u8], gray: GrayConversion) {
    let options = MapOptions {
        crs_override: None,
        gray,
    };
    if let Ok(map) = GeoMap::geotiff_from_bytes(Path::new("prop.tif"), bytes, &options) {
        assert!(map.transform.pixel_size_east > 0.0 && map.transform.pixel_size_north > 0.0);
    }
}

#[test]
fn the_seeds_decode() {
    for (seed, gray) in SEEDS
        .iter()
        .zip([GrayConversion::Luma, GrayConversion::Nir])
    {
        let options = MapOptions {
            crs_override: None,
            gray,
        };
        let map = GeoMap::geotiff_from_bytes(Path::new("seed.tif"), &seed[1..], &options)
            .expect("seed decodes");
        assert!(map.width() >= 3 && map.height() >= 2);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 768, .. ProptestConfig::default() })]

    #[test]
    fn damaged_and_arbitrary_geotiffs_never_panic(
        seed in 0usize..2,
        band in 0u16..6,
        cut in 0usize..512,
        flips in proptest::collection::vec((0usize..512, 1u8..=255), 0..6),
        tail in proptest::collection::vec(any::<u8>(), 0..512),
    ) {
        let gray = match band {
            0 => GrayConversion::Luma,
            5 => GrayConversion::Nir,
            b => GrayConversion::Band(b),
        };
        let mut tiff = SEEDS[seed][1..].to_vec();
        for (at, x) in flips {
            let n = tiff.len();
            tiff[at % n] ^= x;
        }
        decode(&tiff, gray);
        tiff.truncate(cut % (tiff.len() + 1));
        decode(&tiff, gray);
        let mut garbage = b"II*\0".to_vec();
        garbage.extend_from_slice(&tail);
        decode(&garbage, gray);
    }
}
