//! Prepared levels: the box-averaged level blocks of a map read by window, computed once
//! (`orthonav map prepare`) and stored in one file per level factor.
//!
//! Why: a frame on new ground of a fine mosaic spends nearly all its time decoding the
//! full-resolution chunks under its window and box-averaging them (16 to 100 map pixels a level
//! pixel, every band). Read from a prepared level, the same blocks cost a file read of the
//! level's own pixels. A block read from the file holds the values the map gives when computed
//! on demand, bit for bit, so fixes do not depend on whether a map was prepared.
//!
//! A level file is `MAGIC`, the header's length (u64, little-endian), the header (TOML), one
//! hash (u64, FNV-1a over 64-bit words) per block, then the blocks in row-major order, each its bands' samples
//! (f32, little-endian, row-major) then its pixels' validity (one byte each).

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::map::{GrayConversion, MapError, PixelRect, WindowedMap};

/// First bytes of a level file.
const MAGIC: &[u8; 16] = b"ORTHONAV-LEVEL1\n";

/// Suffix of the folder of prepared levels found beside a map (`map.vrt` → `map.vrt.levels`).
pub const SIDECAR_SUFFIX: &str = ".levels";

/// The folder of prepared levels found beside the map at `map` when none is configured.
pub fn sidecar_dir(map: &Path) -> PathBuf {
    let mut name = map.file_name().unwrap_or_default().to_os_string();
    name.push(SIDECAR_SUFFIX);
    map.with_file_name(name)
}

/// The file of the level of `factor` in the folder `dir`.
pub fn level_file(dir: &Path, factor: usize) -> PathBuf {
    dir.join(format!("level_f{factor}.bin"))
}

/// A file the map's pixels come from, as the header records it: moved maps keep their names
/// and sizes, and a changed tile almost always changes its size (the verified block catches
/// the rest).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct SourceFile {
    name: String,
    bytes: u64,
}

/// What a level file was computed from and how it is laid out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    /// Map width and height, map pixels.
    map_width: usize,
    map_height: usize,
    crs_epsg: u16,
    /// Origin east and north, pixel size east and north, map units.
    transform: [f64; 4],
    sources: Vec<SourceFile>,
    /// The camera's bands then the structure's, as the blocks hold them.
    bands: Vec<GrayConversion>,
    factor: usize,
    block_px: usize,
}

impl Header {
    fn of(
        map: &WindowedMap,
        convs: &[GrayConversion],
        factor: usize,
        block_px: usize,
    ) -> Result<Self, MapError> {
        let t = map.transform();
        let sources = map
            .source_files()
            .iter()
            .map(|f| {
                let bytes = std::fs::metadata(f)
                    .map_err(|source| MapError::Io {
                        path: f.clone(),
                        source,
                    })?
                    .len();
                let name = f
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                Ok(SourceFile { name, bytes })
            })
            .collect::<Result<_, MapError>>()?;
        Ok(Self {
            map_width: map.width(),
            map_height: map.height(),
            crs_epsg: map.crs().epsg(),
            transform: [
                t.origin_east,
                t.origin_north,
                t.pixel_size_east,
                t.pixel_size_north,
            ],
            sources,
            bands: convs.to_vec(),
            factor,
            block_px,
        })
    }

    fn level_size(&self) -> (usize, usize) {
        (self.map_width / self.factor, self.map_height / self.factor)
    }

    fn blocks(&self) -> (usize, usize) {
        let (w, h) = self.level_size();
        (w.div_ceil(self.block_px), h.div_ceil(self.block_px))
    }

    /// The rectangle (level pixels, as [`WindowedMap::box_averaged`] takes it) of block
    /// `(bx, by)`.
    fn block_rect(&self, bx: usize, by: usize) -> PixelRect {
        let (w, h) = self.level_size();
        let b = self.block_px;
        PixelRect {
            x0: bx * b,
            y0: by * b,
            width: b.min(w - bx * b),
            height: b.min(h - by * b),
        }
    }

    fn block_bytes(&self, rect: PixelRect) -> u64 {
        (rect.width * rect.height * (4 * self.bands.len() + 1)) as u64
    }

    /// What differs from `other` (the map as it is now), in words; `None` when nothing does.
    fn difference(&self, other: &Header) -> Option<String> {
        if (self.map_width, self.map_height) != (other.map_width, other.map_height) {
            return Some(format!(
                "prepared for a {}×{} px map, the map is {}×{} px",
                self.map_width, self.map_height, other.map_width, other.map_height
            ));
        }
        if self.crs_epsg != other.crs_epsg || self.transform != other.transform {
            return Some("prepared for another georeference".to_string());
        }
        if self.sources != other.sources {
            return Some(format!(
                "prepared from other files: {}",
                describe_sources(&self.sources, &other.sources)
            ));
        }
        if self.bands != other.bands {
            return Some(format!(
                "prepared for the bands {:?}, the configuration asks for {:?}",
                self.bands, other.bands
            ));
        }
        if self.factor != other.factor || self.block_px != other.block_px {
            return Some(format!(
                "factor {} in {} px blocks, expected factor {} in {} px blocks",
                self.factor, self.block_px, other.factor, other.block_px
            ));
        }
        None
    }
}

/// The first source that differs, in words.
fn describe_sources(was: &[SourceFile], now: &[SourceFile]) -> String {
    for (a, b) in was.iter().zip(now) {
        if a != b {
            return format!(
                "{} ({} bytes) then, {} ({} bytes) now",
                a.name, a.bytes, b.name, b.bytes
            );
        }
    }
    format!("{} files then, {} now", was.len(), now.len())
}

/// FNV-1a over 64-bit little-endian words (the tail byte by byte): enough to find a corrupt
/// block, eight times fewer steps than over bytes, and nothing to add to set-up.
fn block_hash(bytes: &[u8]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let words = bytes.chunks_exact(8);
    let tail = words.remainder();
    let h = words.fold(0xcbf2_9ce4_8422_2325u64, |h, w| {
        let w = u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]);
        (h ^ w).wrapping_mul(PRIME)
    });
    tail.iter()
        .fold(h, |h, b| (h ^ u64::from(*b)).wrapping_mul(PRIME))
}

/// The bytes of a block as the file stores them.
fn encode_block(bands: &[Vec<f32>], valid: &[bool]) -> Vec<u8> {
    let mut out =
        Vec::with_capacity(bands.iter().map(|b| b.len() * 4).sum::<usize>() + valid.len());
    for b in bands {
        for v in b {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out.extend(valid.iter().map(|v| u8::from(*v)));
    out
}

/// A prepared level, opened and checked against its map; blocks are read from the file as
/// frames ask for them, so memory stays what the block cache allows.
#[derive(Debug)]
pub struct PreparedLevel {
    path: PathBuf,
    file: File,
    header: Header,
    hashes: Vec<u64>,
    offsets: Vec<u64>,
}

/// A level file that cannot serve its map.
fn refused(path: &Path, reason: impl std::fmt::Display) -> MapError {
    MapError::Decode {
        path: path.to_path_buf(),
        reason: format!(
            "prepared level: {reason} (run `orthonav map prepare` again, or remove it)"
        ),
    }
}

impl PreparedLevel {
    /// Opens the level file at `path` for `map` read in `convs` (the camera's bands then the
    /// structure's) by blocks of `block_px` level pixels: refused, naming the file, when it was
    /// prepared from other files, bands, blocks or georeference, when it is truncated, or when
    /// its centre block, computed from the map now, differs from the stored one.
    pub fn open(
        path: &Path,
        map: &WindowedMap,
        convs: &[GrayConversion],
        block_px: usize,
    ) -> Result<Self, MapError> {
        let io = |source| MapError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let mut magic = [0u8; 16];
        let mut len = [0u8; 8];
        file.read_exact(&mut magic)
            .and_then(|_| file.read_exact(&mut len))
            .map_err(|_| refused(path, "not a level file (too short)"))?;
        if &magic != MAGIC {
            return Err(refused(path, "not a level file (no magic)"));
        }
        let len = u64::from_le_bytes(len);
        if len > 1 << 24 {
            return Err(refused(path, format!("header of {len} bytes")));
        }
        let mut text = vec![0u8; len as usize];
        file.read_exact(&mut text)
            .map_err(|_| refused(path, "truncated header"))?;
        let header: Header = std::str::from_utf8(&text)
            .ok()
            .and_then(|t| toml::from_str(t).ok())
            .ok_or_else(|| refused(path, "unreadable header"))?;
        if header.factor == 0 || header.block_px == 0 {
            return Err(refused(path, "factor or block size of 0"));
        }
        let now = Header::of(map, convs, header.factor, block_px)?;
        if let Some(why) = header.difference(&now) {
            return Err(refused(
                path,
                format!("{why}, map {}", map.path().display()),
            ));
        }
        let (nx, ny) = header.blocks();
        let n = nx * ny;
        let mut raw = vec![0u8; n * 8];
        file.read_exact(&mut raw)
            .map_err(|_| refused(path, "truncated block table"))?;
        let hashes: Vec<u64> = raw
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or_default()))
            .collect();
        let mut at = 16 + 8 + len + (n * 8) as u64;
        let mut offsets = Vec::with_capacity(n);
        for by in 0..ny {
            for bx in 0..nx {
                offsets.push(at);
                at += header.block_bytes(header.block_rect(bx, by));
            }
        }
        let size = file.seek(SeekFrom::End(0)).map_err(io)?;
        if size != at {
            return Err(refused(
                path,
                format!("{size} bytes where its blocks take {at} (truncated or extended)"),
            ));
        }
        let level = Self {
            path: path.to_path_buf(),
            file,
            header,
            hashes,
            offsets,
        };
        level.verify_block(map, convs, nx / 2, ny / 2)?;
        Ok(level)
    }

    /// The level's factor.
    pub fn factor(&self) -> usize {
        self.header.factor
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Recomputes block `(bx, by)` from the map and compares it with the stored one.
    fn verify_block(
        &self,
        map: &WindowedMap,
        convs: &[GrayConversion],
        bx: usize,
        by: usize,
    ) -> Result<(), MapError> {
        let rect = self.header.block_rect(bx, by);
        let (bands, valid) = map.box_averaged(rect, self.header.factor, convs)?;
        let stored = self.read_block(bx, by)?;
        if stored != (bands, valid) {
            return Err(refused(
                &self.path,
                format!(
                    "block ({bx}, {by}) differs from the map {} as it is now",
                    map.path().display()
                ),
            ));
        }
        Ok(())
    }

    /// Block `(bx, by)`: each band's samples and the pixels' validity, over
    /// [`Self::block_rect`]; a block whose bytes do not match their hash is refused, naming it.
    pub(crate) fn read_block(
        &self,
        bx: usize,
        by: usize,
    ) -> Result<(Vec<Vec<f32>>, Vec<bool>), MapError> {
        let (nx, ny) = self.header.blocks();
        if bx >= nx || by >= ny {
            return Err(refused(&self.path, format!("no block ({bx}, {by})")));
        }
        let rect = self.header.block_rect(bx, by);
        let i = by * nx + bx;
        let mut raw = vec![0u8; self.header.block_bytes(rect) as usize];
        self.file
            .read_exact_at(&mut raw, self.offsets[i])
            .map_err(|source| MapError::Io {
                path: self.path.clone(),
                source,
            })?;
        if block_hash(&raw) != self.hashes[i] {
            return Err(refused(
                &self.path,
                format!("block ({bx}, {by}) is corrupt"),
            ));
        }
        let n = rect.width * rect.height;
        let bands = raw[..n * 4 * self.header.bands.len()]
            .chunks_exact(n * 4)
            .map(|b| {
                b.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect()
            })
            .collect();
        let valid = raw[n * 4 * self.header.bands.len()..]
            .iter()
            .map(|v| *v != 0)
            .collect();
        Ok((bands, valid))
    }
}

/// What [`prepare_level`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreparedSummary {
    /// The level file.
    pub path: PathBuf,
    /// Map pixels per level pixel.
    pub factor: usize,
    /// Level width and height, level pixels.
    pub level_px: (usize, usize),
    /// Blocks written.
    pub blocks: usize,
    /// File size, bytes.
    pub bytes: u64,
}

/// Computes every block (of `block_px` level pixels) of the level of `factor` of `map` in
/// `convs` and writes them to
/// `path` (through a temporary file beside it, renamed when complete, so an interrupted run
/// leaves no half file); `progress(done, total)` is called after each block.
pub fn prepare_level(
    map: &WindowedMap,
    convs: &[GrayConversion],
    factor: usize,
    block_px: usize,
    path: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PreparedSummary, MapError> {
    let header = Header::of(map, convs, factor.max(1), block_px.max(1))?;
    let (lw, lh) = header.level_size();
    if lw == 0 || lh == 0 {
        return Err(MapError::Decode {
            path: map.path().to_path_buf(),
            reason: format!("the level of factor {factor} has no pixel"),
        });
    }
    let text = toml::to_string(&header).map_err(|e| refused(path, e))?;
    let (nx, ny) = header.blocks();
    let n = nx * ny;
    let tmp = path.with_extension("bin.partial");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| MapError::Io { path: p, source }
    };
    let file = File::create(&tmp).map_err(io(&tmp))?;
    let mut w = BufWriter::new(file);
    w.write_all(MAGIC)
        .and_then(|_| w.write_all(&(text.len() as u64).to_le_bytes()))
        .and_then(|_| w.write_all(text.as_bytes()))
        .and_then(|_| w.write_all(&vec![0u8; n * 8]))
        .map_err(io(&tmp))?;
    let mut hashes = Vec::with_capacity(n);
    for by in 0..ny {
        for bx in 0..nx {
            let rect = header.block_rect(bx, by);
            let (bands, valid) = map.box_averaged(rect, factor, convs)?;
            let bytes = encode_block(&bands, &valid);
            hashes.push(block_hash(&bytes));
            w.write_all(&bytes).map_err(io(&tmp))?;
            progress(hashes.len(), n);
        }
    }
    let mut file = w.into_inner().map_err(|e| io(&tmp)(e.into_error()))?;
    let table: Vec<u8> = hashes.iter().flat_map(|h| h.to_le_bytes()).collect();
    file.seek(SeekFrom::Start((16 + 8 + text.len()) as u64))
        .and_then(|_| file.write_all(&table))
        .and_then(|_| file.sync_all())
        .map_err(io(&tmp))?;
    let bytes = file.metadata().map_err(io(&tmp))?.len();
    drop(file);
    std::fs::rename(&tmp, path).map_err(io(path))?;
    Ok(PreparedSummary {
        path: path.to_path_buf(),
        factor,
        level_px: (lw, lh),
        blocks: n,
        bytes,
    })
}

/// Opens every level file in the folder `dir` for `map` read in `convs` by blocks of
/// `block_px`, by factor.
pub fn open_levels(
    dir: &Path,
    map: &WindowedMap,
    convs: &[GrayConversion],
    block_px: usize,
) -> Result<Vec<PreparedLevel>, MapError> {
    let entries = std::fs::read_dir(dir).map_err(|source| MapError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("level_f") && n.ends_with(".bin"))
        })
        .collect();
    files.sort();
    files
        .iter()
        .map(|f| PreparedLevel::open(f, map, convs, block_px))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sidecar_folder_is_named_after_the_map_file() {
        assert_eq!(
            sidecar_dir(Path::new("/maps/nav_24.vrt")),
            PathBuf::from("/maps/nav_24.vrt.levels")
        );
        assert_eq!(
            sidecar_dir(Path::new("tiles")),
            PathBuf::from("tiles.levels")
        );
    }

    #[test]
    fn a_block_that_no_longer_matches_its_map_is_refused_at_open() {
        let map_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/naip_2018.tif");
        let map = WindowedMap::open(&map_path, None, 4.0).unwrap();
        let convs = [GrayConversion::Luma];
        let tmp = tempfile::tempdir().unwrap();
        let file = level_file(tmp.path(), 4);
        prepare_level(&map, &convs, 4, 64, &file, &mut |_, _| {}).unwrap();
        let level = PreparedLevel::open(&file, &map, &convs, 64).unwrap();
        // The verified block's first sample changed, its hash made to match: only the
        // comparison with the map can tell.
        let (nx, ny) = level.header.blocks();
        let i = (ny / 2) * nx + nx / 2;
        let at = level.offsets[i] as usize;
        let len = level
            .header
            .block_bytes(level.header.block_rect(nx / 2, ny / 2)) as usize;
        let mut bytes = std::fs::read(&file).unwrap();
        let v = f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) + 1.0;
        bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
        let hash = block_hash(&bytes[at..at + len]);
        let table = level.offsets[0] as usize - nx * ny * 8;
        bytes[table + i * 8..table + i * 8 + 8].copy_from_slice(&hash.to_le_bytes());
        std::fs::write(&file, &bytes).unwrap();
        let e = PreparedLevel::open(&file, &map, &convs, 64)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("level_f4.bin") && e.contains("differs from the map"),
            "{e}"
        );
    }

    #[test]
    fn a_changed_byte_changes_the_hash() {
        let a = encode_block(&[vec![1.0, 2.0]], &[true, false]);
        let mut b = a.clone();
        b[3] ^= 1;
        assert_ne!(block_hash(&a), block_hash(&b));
        assert_eq!(a.len(), 2 * 4 + 2);
    }
}
