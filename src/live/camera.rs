//! Camera frames from outside the MAVLink link, behind [`FrameSource`]: the seam for any camera.
//! The one built is a directory the camera application writes into ([`DirectorySource`]); a video
//! device (V4L2) or a stream (GStreamer, RTSP) is not built: it would implement [`FrameSource`],
//! handing over each frame encoded (PNG/JPEG; `Mono8` rows also decode) with the capture time its
//! driver gives on the companion's monotonic clock ([`FrameTime::Companion`], e.g. a V4L2 buffer's
//! `CLOCK_MONOTONIC` stamp), which the merge maps to the autopilot's clock with the offset it
//! estimates for the IMU stream, or with no time at all, to be matched to the autopilot's
//! `CAMERA_TRIGGER` / `CAMERA_FEEDBACK` in order of arrival.

use orthonav_replay::{CameraFrame, ImageFormat};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// When a frame was exposed, as far as its source knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameTime {
    /// Exposure on the autopilot's clock (boot microseconds): the log clock of a live run.
    AutopilotUs(u64),
    /// Exposure on the companion's monotonic clock (a video driver's capture stamp).
    Companion(Instant),
    /// The camera's image sequence number, matched to a trigger message's `seq` / `img_idx`.
    Sequence(u64),
    /// Nothing: matched to the trigger messages in order of arrival.
    Unknown,
}

/// A frame as its source hands it over.
#[derive(Debug, Clone)]
pub struct SourceFrame {
    /// When it was exposed, or how to find out.
    pub time: FrameTime,
    /// The encoded frame.
    pub frame: CameraFrame,
    /// Where it came from (for messages).
    pub name: String,
}

/// Where frames come from. `poll` is called before every IMU sample is handed on, so it must be
/// cheap when nothing is new.
pub trait FrameSource: Send {
    /// Frames that appeared since the last call, in exposure order where the source knows it.
    fn poll(&mut self) -> Vec<SourceFrame>;
    /// Files or frames that could not be read so far.
    fn errors(&self) -> u64;
}

/// How a directory's file names give a frame's exposure (a sidecar `NAME.json` always wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FrameTimes {
    /// The last run of digits in the name is the exposure, autopilot boot µs.
    #[default]
    Name,
    /// The last run of digits in the name is the image's sequence number, matched to the
    /// trigger message with that `seq` (`CAMERA_TRIGGER`) or `img_idx` (`CAMERA_FEEDBACK`).
    TriggerSeq,
    /// The name says nothing: frames take the trigger messages' times in order of arrival.
    TriggerOrder,
}

/// A directory the camera application writes frames into: `*.png` / `*.jpg` / `*.jpeg`, written
/// under another name and renamed into place (names starting with `.` or ending in `.tmp` are
/// not read). The exposure time is the sidecar `NAME.json` `{"exposure_time_usec": N}` if there is
/// one, else what the name says by [`FrameTimes`]: by default the last run of digits in it, in
/// autopilot boot microseconds (`frame_000012345678.png`).
pub struct DirectorySource {
    dir: PathBuf,
    times: FrameTimes,
    seen: HashSet<String>,
    last_mtime: Option<SystemTime>,
    last_scan: Option<Instant>,
    errors: u64,
}

/// A directory is read again at least this often even if its time did not change (file times
/// are coarse, so two renames in one tick show as one change).
const RESCAN_EVERY: Duration = Duration::from_millis(10);
/// How long after its last change a directory is read at every call (file times are coarse).
const RECENT: Duration = Duration::from_millis(20);

impl DirectorySource {
    /// Watches `dir` (frames already in it are read too), exposure times from the names.
    pub fn new(dir: &Path) -> std::io::Result<DirectorySource> {
        DirectorySource::with_times(dir, FrameTimes::Name)
    }

    /// Watches `dir`, the names read by `times`.
    pub fn with_times(dir: &Path, times: FrameTimes) -> std::io::Result<DirectorySource> {
        if !dir.is_dir() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("{} is not a directory", dir.display()),
            ));
        }
        Ok(DirectorySource {
            dir: dir.to_path_buf(),
            times,
            seen: HashSet::new(),
            last_mtime: None,
            last_scan: None,
            errors: 0,
        })
    }

    fn read_frame(&mut self, path: &Path, name: &str) -> Option<SourceFrame> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        let format = match ext.as_str() {
            "png" => ImageFormat::Png,
            "jpg" | "jpeg" => ImageFormat::Jpeg,
            _ => return None,
        };
        let time = match sidecar_exposure(&path.with_extension("json")) {
            Some(Ok(t)) => FrameTime::AutopilotUs(t),
            Some(Err(e)) => {
                self.fail(name, &e);
                return None;
            }
            None => match (self.times, exposure_from_name(name)) {
                (FrameTimes::Name, Some(t)) => FrameTime::AutopilotUs(t),
                (FrameTimes::Name, None) => {
                    self.fail(name, "no exposure time in the name and no sidecar");
                    return None;
                }
                (FrameTimes::TriggerSeq, Some(n)) => FrameTime::Sequence(n),
                (FrameTimes::TriggerSeq, None) => {
                    self.fail(name, "no sequence number in the name and no sidecar");
                    return None;
                }
                (FrameTimes::TriggerOrder, _) => FrameTime::Unknown,
            },
        };
        let data = match std::fs::read(path) {
            Ok(d) => d,
            Err(e) => {
                self.fail(name, &e.to_string());
                return None;
            }
        };
        let dims = image::ImageReader::new(std::io::Cursor::new(&data))
            .with_guessed_format()
            .ok()
            .and_then(|r| r.into_dimensions().ok());
        let Some((width, height)) = dims else {
            self.fail(name, "not a readable PNG/JPEG");
            return None;
        };
        Some(SourceFrame {
            time,
            frame: CameraFrame {
                format,
                width,
                height,
                data,
            },
            name: name.to_string(),
        })
    }

    fn fail(&mut self, name: &str, why: &str) {
        self.errors += 1;
        if self.errors <= 5 {
            tracing::warn!("{}/{name}: {why}; frame skipped", self.dir.display());
        }
    }
}

impl FrameSource for DirectorySource {
    fn poll(&mut self) -> Vec<SourceFrame> {
        let mtime = std::fs::metadata(&self.dir).and_then(|m| m.modified()).ok();
        let now = Instant::now();
        // A directory changed within a coarse file-time tick may change again under the same
        // time: read it at every call until its time is older than that.
        let recent = mtime
            .and_then(|m| SystemTime::now().duration_since(m).ok())
            .is_none_or(|age| age < RECENT);
        if mtime.is_some()
            && mtime == self.last_mtime
            && !recent
            && self.last_scan.is_some_and(|s| now - s < RESCAN_EVERY)
        {
            return Vec::new();
        }
        self.last_mtime = mtime;
        self.last_scan = Some(now);
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| !n.starts_with('.') && !n.ends_with(".tmp") && !n.ends_with(".json"))
            .filter(|n| !self.seen.contains(n))
            .collect();
        names.sort();
        let mut out = Vec::new();
        for name in names {
            let path = self.dir.join(&name);
            self.seen.insert(name.clone());
            if let Some(f) = self.read_frame(&path, &name) {
                out.push(f);
            }
        }
        // Names sort as the camera application numbers them; exposures as they were taken.
        out.sort_by_key(|f| match f.time {
            FrameTime::AutopilotUs(t) | FrameTime::Sequence(t) => t,
            FrameTime::Companion(_) | FrameTime::Unknown => 0,
        });
        out
    }

    fn errors(&self) -> u64 {
        self.errors
    }
}

/// The exposure in a sidecar, if there is one.
fn sidecar_exposure(path: &Path) -> Option<Result<u64, String>> {
    let text = std::fs::read_to_string(path).ok()?;
    #[derive(serde::Deserialize)]
    struct Sidecar {
        exposure_time_usec: u64,
    }
    Some(
        serde_json::from_str::<Sidecar>(&text)
            .map(|s| s.exposure_time_usec)
            .map_err(|e| format!("sidecar {}: {e}", path.display())),
    )
}

/// The last run of digits in a file name's stem (an exposure or a sequence number).
pub fn exposure_from_name(name: &str) -> Option<u64> {
    let stem = name.rsplit_once('.').map_or(name, |(s, _)| s);
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposure_is_the_last_digits_of_the_name() {
        assert_eq!(
            exposure_from_name("frame_000012345678.png"),
            Some(12_345_678)
        );
        assert_eq!(exposure_from_name("cam2_t1500us.jpg"), Some(1500));
        assert_eq!(exposure_from_name("frame.png"), None);
    }

    #[test]
    fn new_frames_are_picked_up_once_with_a_sidecar_first() {
        let dir = tempfile::tempdir().unwrap();
        let mut src = DirectorySource::new(dir.path()).unwrap();
        assert!(src.poll().is_empty());
        let img = image::GrayImage::from_pixel(8, 4, image::Luma([7u8]));
        img.save(dir.path().join("frame_000000200000.png")).unwrap();
        img.save(dir.path().join("b.png")).unwrap();
        std::fs::write(
            dir.path().join("b.json"),
            r#"{"exposure_time_usec": 100000}"#,
        )
        .unwrap();
        std::fs::write(dir.path().join("c.png.tmp"), b"partial").unwrap();
        std::thread::sleep(RESCAN_EVERY);
        let got = src.poll();
        let times: Vec<FrameTime> = got.iter().map(|f| f.time).collect();
        assert_eq!(
            times,
            vec![
                FrameTime::AutopilotUs(100_000),
                FrameTime::AutopilotUs(200_000)
            ]
        );
        assert_eq!((got[0].frame.width, got[0].frame.height), (8, 4));
        std::thread::sleep(RESCAN_EVERY);
        assert!(src.poll().is_empty(), "frames are read once");
        std::fs::write(dir.path().join("frame_9.png"), b"not a png").unwrap();
        std::thread::sleep(RESCAN_EVERY);
        assert!(src.poll().is_empty());
        assert_eq!(src.errors(), 1);
    }

    #[test]
    fn trigger_modes_read_a_sequence_number_or_nothing_from_the_name() {
        let img = image::GrayImage::from_pixel(4, 4, image::Luma([9u8]));
        for (times, want) in [
            (FrameTimes::TriggerSeq, FrameTime::Sequence(42)),
            (FrameTimes::TriggerOrder, FrameTime::Unknown),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let mut src = DirectorySource::with_times(dir.path(), times).unwrap();
            img.save(dir.path().join("IMG_0042.png")).unwrap();
            // A sidecar still gives the exposure.
            img.save(dir.path().join("IMG_0043.png")).unwrap();
            std::fs::write(
                dir.path().join("IMG_0043.json"),
                r#"{"exposure_time_usec": 7}"#,
            )
            .unwrap();
            std::thread::sleep(RESCAN_EVERY);
            let mut got: Vec<FrameTime> = src.poll().iter().map(|f| f.time).collect();
            got.sort_by_key(|t| matches!(t, FrameTime::AutopilotUs(_)));
            assert_eq!(got, vec![want, FrameTime::AutopilotUs(7)], "{times:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let mut src = DirectorySource::with_times(dir.path(), FrameTimes::TriggerSeq).unwrap();
        img.save(dir.path().join("frame.png")).unwrap();
        std::thread::sleep(RESCAN_EVERY);
        assert!(src.poll().is_empty());
        assert_eq!(src.errors(), 1, "no number to match by");
    }
}
