//! The vision thread: decodes each frame, matches it around the predicted pose and answers in
//! order. The INS side talks to it through a [`VisionLink`].

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use orthonav_filter::TimeNs;
use orthonav_replay::{CameraFrame, ImageFormat};
use orthonav_vision::camera::{CameraPose, Intrinsics};
use orthonav_vision::locate::{Locator, Refusal, SearchWindow};
use orthonav_vision::map::split_channels;
use orthonav_vision::sequence::{SequenceMode, SequenceView};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// One frame to match, with the estimate at its exposure time.
#[derive(Debug, Clone)]
pub struct VisionRequest {
    /// Sequence number; results come back in this order.
    pub id: u64,
    /// Exposure time.
    pub exposure: TimeNs,
    /// The encoded frame.
    pub frame: CameraFrame,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Predicted camera pose on the map at the exposure time.
    pub prior: CameraPose,
    /// Search window from the predicted covariance.
    pub window: SearchWindow,
    /// Earlier frames to match together with this one (none: a single-frame fix).
    pub sequence: SequenceMembers,
}

/// Most frames one sequence fix combines, this one included (`vision.sequence_frames`).
pub const MAX_SEQUENCE_FRAMES: usize = 16;

/// Decoded frames the vision thread keeps for the sequences of later requests.
const DECODED_FRAMES_KEPT: usize = 64;

/// An earlier frame of a sequence: its request number and the pose the filter now holds at
/// its exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceMember {
    /// The request number the frame was sent with.
    pub id: u64,
    /// Camera pose on the map at its exposure.
    pub prior: CameraPose,
}

/// The earlier frames of a sequence request, oldest first, in a fixed array (a request is sent
/// without allocating), and how to combine them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceMembers {
    members: [Option<SequenceMember>; MAX_SEQUENCE_FRAMES - 1],
    len: usize,
    /// How the frames are combined.
    pub mode: SequenceMode,
    /// Match the frame alone first, and the sequence only if it is refused
    /// (`vision.sequence_when_refused`).
    pub when_refused: bool,
    /// Grow the sequence from the frame alone while the trust test refuses it: the newest
    /// 1, 2, 4 … frames, up to all (`vision.sequence_grow`).
    pub grow: bool,
}

impl SequenceMembers {
    /// No earlier frame: a single-frame request.
    pub fn none(mode: SequenceMode) -> Self {
        Self {
            members: [None; MAX_SEQUENCE_FRAMES - 1],
            len: 0,
            mode,
            when_refused: false,
            grow: false,
        }
    }

    /// Appends a member (oldest first); `false` when full.
    pub fn push(&mut self, m: SequenceMember) -> bool {
        if self.len + 1 >= MAX_SEQUENCE_FRAMES {
            return false;
        }
        self.members[self.len] = Some(m);
        self.len += 1;
        true
    }

    /// Number of earlier frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No earlier frame.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The members, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &SequenceMember> {
        self.members[..self.len].iter().flatten()
    }
}

/// What the matcher made of a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum VisionOutcome {
    /// A fix in map coordinates.
    Fix {
        /// East in the map CRS (m).
        east_m: f64,
        /// North in the map CRS (m).
        north_m: f64,
        /// Covariance of (east, north) (m²).
        cov_en_m2: [[f64; 2]; 2],
        /// Matcher score of the peak.
        score: f64,
        /// Frames the fix was matched on (1: a single frame).
        frames: u32,
    },
    /// No fix, and why.
    Refused(String),
}

/// The answer to one [`VisionRequest`].
#[derive(Debug, Clone)]
pub struct VisionResult {
    /// The request's sequence number.
    pub id: u64,
    /// The outcome.
    pub outcome: VisionOutcome,
    /// Wall time from the request leaving the INS thread to the answer being sent (ms).
    pub latency_ms: f64,
    /// Wall time the matcher itself took (ms).
    pub match_ms: f64,
}

/// How the INS thread reaches the matcher.
pub trait VisionLink {
    /// Whether the camera side delivers the frame exposed at `exposure`; the INS thread skips
    /// one it does not before numbering it (a camera that is down).
    fn takes_frame(&mut self, _exposure: TimeNs) -> bool {
        true
    }
    /// Hands a request over; `false` if the vision side is gone.
    fn submit(&mut self, request: VisionRequest) -> bool;
    /// The result of request `id`: waits for it when `wait`, else returns it only if ready.
    fn collect(&mut self, id: u64, wait: bool) -> Option<VisionResult>;
    /// What the filter did with the result of request `id`: fused it, or not.
    fn fix_decided(&mut self, _id: u64, _fused: bool) {}
}

impl<L: VisionLink + ?Sized> VisionLink for &mut L {
    fn takes_frame(&mut self, exposure: TimeNs) -> bool {
        (**self).takes_frame(exposure)
    }
    fn submit(&mut self, request: VisionRequest) -> bool {
        (**self).submit(request)
    }
    fn collect(&mut self, id: u64, wait: bool) -> Option<VisionResult> {
        (**self).collect(id, wait)
    }
    fn fix_decided(&mut self, id: u64, fused: bool) {
        (**self).fix_decided(id, fused)
    }
}

/// Decodes an encoded frame into its `bands` 8-bit bands (its first channels; one band: its
/// gray) and checks it against the calibration.
pub fn decode_frame(
    frame: &CameraFrame,
    intr: &Intrinsics,
    bands: usize,
) -> Result<Vec<image::GrayImage>, String> {
    let img = match frame.format {
        ImageFormat::Jpeg | ImageFormat::Png => {
            let fmt = if frame.format == ImageFormat::Jpeg {
                image::ImageFormat::Jpeg
            } else {
                image::ImageFormat::Png
            };
            image::load_from_memory_with_format(&frame.data, fmt)
                .map_err(|e| format!("frame does not decode: {e}"))?
        }
        ImageFormat::Mono8 => {
            let need = frame.width as usize * frame.height as usize;
            if frame.data.len() != need {
                return Err(format!(
                    "mono8 frame has {} bytes, {}×{} needs {need}",
                    frame.data.len(),
                    frame.width,
                    frame.height
                ));
            }
            image::DynamicImage::ImageLuma8(
                image::GrayImage::from_raw(frame.width, frame.height, frame.data.clone())
                    .ok_or_else(|| "mono8 frame of the wrong size".to_string())?,
            )
        }
    };
    if img.width() != intr.width || img.height() != intr.height {
        return Err(format!(
            "frame is {}×{} px but the calibration says {}×{}",
            img.width(),
            img.height(),
            intr.width,
            intr.height
        ));
    }
    split_channels(&img, bands)
}

/// A map that could not be read under a frame's search window: a fault of the map file.
#[derive(Debug, Clone, PartialEq)]
pub struct MapFault(pub String);

/// Matches one request: decode, locate, and turn the answer into an outcome. The inner `Err`
/// is a frame that cannot be used at all (it does not decode, or not into the map's bands, or
/// disagrees with the calibration): a problem of the log or the configuration, not of the
/// scene; the outer one a map that cannot be read there.
pub fn process(
    locator: &Locator,
    req: &VisionRequest,
) -> Result<Result<VisionOutcome, String>, MapFault> {
    process_kept(locator, req, &mut DecodedFrames::default())
}

/// The frames the vision thread decoded last, by request number, for later sequences.
#[derive(Default)]
pub struct DecodedFrames {
    kept: VecDeque<(u64, Vec<image::GrayImage>)>,
}

impl DecodedFrames {
    fn get(&self, id: u64) -> Option<&Vec<image::GrayImage>> {
        self.kept.iter().find(|(k, _)| *k == id).map(|(_, b)| b)
    }

    fn keep(&mut self, id: u64, bands: Vec<image::GrayImage>) {
        if self.kept.len() >= DECODED_FRAMES_KEPT {
            self.kept.pop_front();
        }
        self.kept.push_back((id, bands));
    }
}

/// The views of the request's earlier frames still kept, oldest first.
fn earlier_views<'a>(req: &'a VisionRequest, kept: &'a DecodedFrames) -> Vec<SequenceView<'a>> {
    req.sequence
        .iter()
        .filter_map(|m| {
            kept.get(m.id).map(|b| SequenceView {
                bands: b.iter().collect(),
                prior: m.prior,
            })
        })
        .collect()
}

/// As [`process`], keeping the decoded frame in `kept` for later sequences and combining the
/// request's earlier frames found there with it. A sequence that cannot be formed or warped
/// (a frame off the map, a view missing the ground) falls back to the frame alone; one refused
/// after matching is refused. With `when_refused`, the frame is matched alone first and the
/// sequence only if that is refused.
pub fn process_kept(
    locator: &Locator,
    req: &VisionRequest,
    kept: &mut DecodedFrames,
) -> Result<Result<VisionOutcome, String>, MapFault> {
    let bands = match decode_frame(&req.frame, &req.intrinsics, locator.bands()) {
        Ok(b) => b,
        Err(e) => return Ok(Err(e)),
    };
    let frame: Vec<&image::GrayImage> = bands.iter().collect();
    let single = |locator: &Locator| {
        locator
            .locate_bands(&frame, &req.intrinsics, &req.prior, req.window)
            .map(|f| (f, 1))
    };
    let this_view = || SequenceView {
        bands: bands.iter().collect(),
        prior: req.prior,
    };
    let mut result = None;
    if req.sequence.grow && !req.sequence.is_empty() {
        let mut views = earlier_views(req, kept);
        views.push(this_view());
        let grown = locator
            .locate_sequence_grown(&views, &req.intrinsics, req.window, req.sequence.mode)
            .map(|(fix, n)| (fix, n as u32));
        if let Err(Refusal::MapUnreadable(why)) = grown {
            return Err(MapFault(why));
        }
        result = Some(grown);
    }
    if result.is_none() && req.sequence.when_refused && !req.sequence.is_empty() {
        match single(locator) {
            Err(Refusal::MapUnreadable(why)) => return Err(MapFault(why)),
            Ok(fix) => result = Some(Ok(fix)),
            // Refused alone: the sequence below, or this refusal if none can be formed.
            Err(refusal) => result = Some(Err(refusal)),
        }
    }
    if !req.sequence.grow && !matches!(result, Some(Ok(_))) {
        let mut views = earlier_views(req, kept);
        if !views.is_empty() {
            views.push(this_view());
            let n = views.len() as u32;
            match locator.locate_sequence(&views, &req.intrinsics, req.window, req.sequence.mode) {
                Ok(fix) => result = Some(Ok((fix, n))),
                Err(Refusal::MapUnreadable(why)) => return Err(MapFault(why)),
                Err(r @ Refusal::Rejected { .. }) => result = Some(Err(r)),
                Err(_) => {}
            }
        }
    }
    let result = match result {
        Some(r) => r,
        None => single(locator),
    };
    kept.keep(req.id, bands);
    Ok(Ok(match result {
        Ok((fix, frames)) => VisionOutcome::Fix {
            east_m: fix.east_m,
            north_m: fix.north_m,
            cov_en_m2: fix.cov_en_m2,
            score: fix.score,
            frames,
        },
        Err(Refusal::MapUnreadable(why)) => return Err(MapFault(why)),
        Err(refusal) => VisionOutcome::Refused(refusal.to_string()),
    }))
}

/// The vision thread's body: answers requests in order until the request channel closes.
/// `jitter_max_ms` adds a random wall-clock delay to each answer (timing must not matter).
/// A map that cannot be read under a search window (a map read by window: a corrupt chunk, a
/// missing or mismatched tile) ends the thread; its description is returned, for the run to
/// fail naming the file.
pub fn worker(
    locator: Locator,
    requests: Receiver<(Instant, VisionRequest)>,
    results: Sender<VisionResult>,
    jitter_max_ms: u64,
) -> Option<String> {
    let mut lcg: u64 = 0x2545_F491_4F6C_DD1D;
    let mut warned = false;
    let mut kept = DecodedFrames::default();
    for (sent, req) in requests {
        let t0 = Instant::now();
        let outcome = match process_kept(&locator, &req, &mut kept) {
            Err(MapFault(why)) => {
                tracing::error!("camera frame {}: map unreadable: {why}", req.id);
                return Some(why);
            }
            Ok(outcome) => outcome,
        };
        let outcome = outcome.unwrap_or_else(|why| {
            if !warned {
                warned = true;
                tracing::warn!(
                    "camera frame {} cannot be matched: {why} (vision.map_bands must name \
                     the bands the frames carry); such frames are refused, with their reason \
                     in the fix events",
                    req.id
                );
            }
            VisionOutcome::Refused(why)
        });
        let match_ms = t0.elapsed().as_secs_f64() * 1e3;
        if jitter_max_ms > 0 {
            lcg = lcg
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            std::thread::sleep(Duration::from_micros(
                (lcg >> 33) % (jitter_max_ms * 1000 + 1),
            ));
        }
        let latency_ms = sent.elapsed().as_secs_f64() * 1e3;
        if results
            .send(VisionResult {
                id: req.id,
                outcome,
                latency_ms,
                match_ms,
            })
            .is_err()
        {
            return None;
        }
    }
    None
}

/// The channel pair to the vision thread, with the results that came early.
pub struct ThreadLink {
    requests: Sender<(Instant, VisionRequest)>,
    results: Receiver<VisionResult>,
    early: BTreeMap<u64, VisionResult>,
    /// Real time: a request the vision thread has no room for is dropped instead of waited for.
    never_block: bool,
    /// Latencies (ms) of fused-or-late results as they were collected.
    pub latencies_ms: Vec<f64>,
    /// Matcher times (ms).
    pub match_ms: Vec<f64>,
}

impl ThreadLink {
    /// A link over the two channels of a running [`worker`].
    pub fn new(
        requests: Sender<(Instant, VisionRequest)>,
        results: Receiver<VisionResult>,
    ) -> Self {
        ThreadLink {
            requests,
            results,
            early: BTreeMap::new(),
            never_block: false,
            latencies_ms: Vec::new(),
            match_ms: Vec::new(),
        }
    }

    /// A link for a fixed-rate loop: [`VisionLink::submit`] never waits. When the vision thread
    /// is so far behind that its request queue is full, the request is dropped (and its fix is
    /// counted late at its fusion time) instead of stalling the INS thread on the send. Room for
    /// `results` latencies is reserved up front, so collecting does not grow them either.
    pub fn real_time(
        requests: Sender<(Instant, VisionRequest)>,
        results: Receiver<VisionResult>,
        capacity: usize,
    ) -> Self {
        let mut link = Self::new(requests, results);
        link.never_block = true;
        link.latencies_ms.reserve(capacity);
        link.match_ms.reserve(capacity);
        link
    }

    fn take(&mut self, id: u64, r: VisionResult) -> Option<VisionResult> {
        self.latencies_ms.push(r.latency_ms);
        self.match_ms.push(r.match_ms);
        if r.id == id {
            return Some(r);
        }
        self.early.insert(r.id, r);
        None
    }
}

impl VisionLink for ThreadLink {
    fn submit(&mut self, request: VisionRequest) -> bool {
        if self.never_block {
            return match self.requests.try_send((Instant::now(), request)) {
                // Dropped: its fix is not ready at its fusion time and is counted late there.
                Ok(()) | Err(TrySendError::Full(_)) => true,
                Err(TrySendError::Disconnected(_)) => false,
            };
        }
        self.requests.send((Instant::now(), request)).is_ok()
    }

    fn collect(&mut self, id: u64, wait: bool) -> Option<VisionResult> {
        // Results of requests older than `id` were dropped late: discard them.
        self.early = self.early.split_off(&id);
        if let Some(r) = self.early.remove(&id) {
            return Some(r);
        }
        loop {
            let r = if wait {
                self.results.recv().ok()?
            } else {
                match self.results.try_recv() {
                    Ok(r) => r,
                    Err(TryRecvError::Empty | TryRecvError::Disconnected) => return None,
                }
            };
            if r.id < id {
                continue;
            }
            // Answers come in request order: one newer than `id` means `id` will not come.
            return self.take(id, r);
        }
    }
}

/// The link of a run without vision: nothing is ever matched.
pub struct NoVision;

impl VisionLink for NoVision {
    fn submit(&mut self, _request: VisionRequest) -> bool {
        false
    }

    fn collect(&mut self, _id: u64, _wait: bool) -> Option<VisionResult> {
        None
    }
}

/// The matcher's configuration inside the service, from `[vision]`: the filter models how an
/// attitude error moves a fix (`orthonav_filter::aiding::camera_fix_attitude_jacobian`), so the
/// matcher must not add it to the fix covariance too.
pub fn service_locate_config(
    v: &crate::config::VisionConfig,
) -> orthonav_vision::locate::LocateConfig {
    orthonav_vision::locate::LocateConfig {
        tilt_sigma_rad: 0.0,
        map_cache_mb: v.map_cache_mb,
        fix_covariance: v.fix_covariance,
        trust_area_m: v.trust_area_m,
        trust_area_fixed: v.trust_area_fixed,
        prepared_levels: v.prepared_levels.clone(),
        ..orthonav_vision::locate::LocateConfig::default()
    }
}
