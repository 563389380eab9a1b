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

/// SampleFormat with no values, and SamplesPerPixel 0 with an empty BitsPerSample: the `tiff`
/// crate panics on these, the map reader refuses them with an error. The first is the input the
/// fuzz target found.
#[test]
fn tiff_layouts_that_panic_the_decoder_are_errors() {
    let found = include_bytes!("../../fuzz/corpus/geotiff/regression-panic-empty-sampleformat.tif");
    let options = MapOptions::default();
    let e = GeoMap::geotiff_from_bytes(Path::new("found.tif"), &found[1..], &options).unwrap_err();
    assert!(e.to_string().contains("SampleFormat"), "{e}");
    // Found on the re-run: SampleFormat stored as ASCII text.
    let found = include_bytes!("../../fuzz/corpus/geotiff/regression-panic-ascii-sampleformat.tif");
    let e = GeoMap::geotiff_from_bytes(Path::new("found2.tif"), &found[1..], &options).unwrap_err();
    assert!(e.to_string().contains("SampleFormat"), "{e}");

    // The gray seed with its SamplesPerPixel (277) set to 0 and BitsPerSample (258) emptied.
    let mut tiff = SEEDS[0][1..].to_vec();
    let n = u16::from_le_bytes([tiff[8], tiff[9]]) as usize;
    for k in 0..n {
        let at = 10 + 12 * k;
        match u16::from_le_bytes([tiff[at], tiff[at + 1]]) {
            258 => tiff[at + 4..at + 8].copy_from_slice(&0u32.to_le_bytes()),
            277 => tiff[at + 8..at + 10].copy_from_slice(&0u16.to_le_bytes()),
            _ => {}
        }
    }
    let e = GeoMap::geotiff_from_bytes(Path::new("zero.tif"), &tiff, &options).unwrap_err();
    assert!(e.to_string().contains("cannot decode"), "{e}");
}
