//! A map fault found late in a run: `orthonav replay` of the default flight on a mosaic folder
//! read by window, one of whose tiles has an intact header but corrupt image data, which the
//! flight first reaches well after the start. The run exits 2 naming the tile, and what was
//! written before is kept: `nav.mcap` is complete and readable, with the fixes fused before the
//! fault, `trajectory.csv` holds every published state, and `report.json` says the run is
//! incomplete and why.

mod cli;

use std::fs::File;
use std::path::Path;

use cli::{orthonav, scratch};
use orthonav_replay::{LogMessage, read_all};
use orthonav_vision::map::GeoMap;
use tiff::encoder::{Compression, DeflateLevel, TiffEncoder, colortype};
use tiff::tags::Tag;

/// Map column where the mosaic's two tiles meet (1100 m west of the map's centre): the default
/// flight starts over the centre heading east, so the frames reach the west tile only on the
/// figure-eight's west lobe.
const SPLIT_COL: u32 = 247;

/// Writes columns `x0..x1` of `rgb` (the 2018 map's bands 1–3, `full_w` wide) as a striped,
/// deflate-compressed GeoTIFF (strips of 8 rows) on the map's grid; returns its strips'
/// (offset, byte count).
fn write_tile(
    path: &Path,
    rgb: &[u8],
    full_w: u32,
    h: u32,
    (x0, x1): (u32, u32),
    (e0, n0, px): (f64, f64, f64),
) -> Vec<(u64, u64)> {
    let w = x1 - x0;
    {
        let mut enc = TiffEncoder::new(File::create(path).unwrap())
            .unwrap()
            .with_compression(Compression::Deflate(DeflateLevel::Balanced));
        let mut img = enc.new_image::<colortype::RGB8>(w, h).unwrap();
        img.rows_per_strip(8).unwrap();
        img.encoder()
            .write_tag(Tag::ModelPixelScaleTag, &[px, px, 0.0][..])
            .unwrap();
        let e = e0 + f64::from(x0) * px;
        img.encoder()
            .write_tag(Tag::ModelTiepointTag, &[0.0, 0.0, 0.0, e, n0, 0.0][..])
            .unwrap();
        let keys: [u16; 16] = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 26914];
        img.encoder()
            .write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
            .unwrap();
        let mut out = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            let i = ((y * full_w + x0) * 3) as usize;
            out.extend_from_slice(&rgb[i..i + (w * 3) as usize]);
        }
        img.write_data(&out).unwrap();
    }
    let mut dec = tiff::decoder::Decoder::new(File::open(path).unwrap()).unwrap();
    let offsets = dec.get_tag_u64_vec(Tag::StripOffsets).unwrap();
    let counts = dec.get_tag_u64_vec(Tag::StripByteCounts).unwrap();
    offsets.into_iter().zip(counts).collect()
}

#[test]
fn a_tile_found_corrupt_mid_run_exits_2_naming_it_and_keeps_the_outputs_so_far() {
    let dir = scratch("late_map_fault", "replay");
    let bands = GeoMap::open_every_band(&cli::root().join("data/naip_2018.tif"), None).unwrap();
    let m = &bands[0];
    let (w, h) = (m.width(), m.height());
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for i in 0..(w * h) as usize {
        for b in &bands[..3] {
            rgb.push((b.gray.as_raw()[i] * 255.0).round() as u8);
        }
    }
    let t = m.transform;
    let geo = (t.origin_east, t.origin_north, t.pixel_size_east);
    let tiles = dir.join("tiles");
    std::fs::create_dir_all(&tiles).unwrap();
    let west = tiles.join("a_west.tif");
    let strips = write_tile(&west, &rgb, w, h, (0, SPLIT_COL), geo);
    write_tile(&tiles.join("b_east.tif"), &rgb, w, h, (SPLIT_COL, w), geo);
    // The west tile's image data overwritten but for its first strip, which opening the mosaic
    // decodes to check the tile; its header (written after the data) intact.
    let mut bytes = std::fs::read(&west).unwrap();
    for (o, c) in strips.into_iter().skip(1) {
        bytes[o as usize..(o + c) as usize].fill(0xA5);
    }
    std::fs::write(&west, &bytes).unwrap();
    // 8 MB: the mosaic (30 MB held whole) is read by window, so the tile is read only when a
    // frame's window first reaches it.
    let config = dir.join("config.toml");
    std::fs::write(
        &config,
        "[vision]\nmap = \"tiles\"\nmap_cache_mb = 8\n\n[output]\nplots = false\n",
    )
    .unwrap();
    let out = dir.join("out");
    let run = orthonav(&[
        "replay",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(
        err.contains("a_west.tif") && err.contains("map unreadable"),
        "the message names the tile: {err}"
    );
    // What was written is there and readable to its end.
    let (nav, damage) = read_all(&out.join("nav.mcap")).expect("nav.mcap is readable");
    assert!(damage.is_none(), "nav.mcap is damaged: {damage:?}");
    let fused: Vec<f64> = nav
        .iter()
        .filter_map(|m| match m {
            LogMessage::NavFix(f) if f.msg.fused => Some(f.msg.exposure.as_secs_f64()),
            _ => None,
        })
        .collect();
    let states = nav
        .iter()
        .filter(|m| matches!(m, LogMessage::NavState(_)))
        .count();
    let last_fix_s = fused.last().copied().unwrap_or(0.0);
    println!(
        "{} fixes fused, the last at {last_fix_s:.1} s; {states} states",
        fused.len()
    );
    assert!(
        fused.len() > 100 && last_fix_s > 60.0,
        "the fault came early: {} fixes fused, the last at {last_fix_s:.1} s",
        fused.len()
    );
    // The report is written too, incomplete, saying why.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["complete"], false, "{report}");
    assert!(
        report["stopped"]
            .as_str()
            .is_some_and(|s| s.contains("a_west.tif")),
        "{report}"
    );
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).expect("trajectory.csv");
    assert_eq!(
        csv.lines().count(),
        states + 1,
        "trajectory.csv holds a row per published state and its header"
    );
}
