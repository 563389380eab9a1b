//! A live run: the link, the camera directory, the merge into one input stream, the service's
//! threads, the recording and the report.

use super::camera::{DirectorySource, FrameSource, FrameTime, FrameTimes, SourceFrame};
use super::convert::{BaroMessage, Converted, Converter, ImuMessage};
use super::link::{self, Headers, Link, Received, sequence_gap};
use super::outputs::{
    Arrivals, Autopilot, AutopilotSink, GpsClock, OutputReport, SinkOptions, send_status,
};
use super::record::{RecordReport, recorder};
use super::timesync::{ClockReport, ClockSync, EPOCH_THRESHOLD_US, Timesync, log_time};
use super::trigger::{TriggerMatcher, TriggerMessage, TriggerReport};
use crate::bench::realtime;
use crate::config::{LiveConfig, ServiceConfig};
use crate::error::{Result, ServiceError};
use crate::pipeline::inputs::nav_map_path;
use crate::pipeline::report::{ReplayReport, build_report};
use crate::service::ins::{MapGeometry, NavLoop};
use crate::service::output::{self, NavSink, OutputSummary};
use crate::service::threads::{self, panic_text};
use crate::service::vision::{self, ThreadLink, VisionRequest, VisionResult};
use crate::service::{Input, Output, Pacing};
use crossbeam_channel::{RecvTimeoutError, Sender, bounded};
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
    TIMESYNC_DATA,
};
use orthonav_filter::TimeNs;
use orthonav_replay::{CameraCalibration, LogOrigin, Stamped};
use orthonav_vision::nav_map::nav_locator;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// SCHED_FIFO priorities of the threads an IMU sample passes on its way to the autopilot: above
/// every normal task, so that a hand-off never waits behind the vision thread, the recorder or
/// another process for a time slice. Each blocks between samples; granted or not, the run goes on.
const RX_PRIORITY: i32 = 22;
/// The merge (the calling thread).
const MERGE_PRIORITY: i32 = 21;
/// The INS thread.
const INS_PRIORITY: i32 = 20;
/// The output thread.
const OUTPUT_PRIORITY: i32 = 19;

/// Whether each thread on the IMU-to-position path got SCHED_FIFO.
#[derive(Debug, Default)]
struct FifoGranted {
    receiver: AtomicBool,
    merge: AtomicBool,
    ins: AtomicBool,
    output: AtomicBool,
}

/// The real-time set-up of a live run.
#[derive(Debug, Clone, Serialize, Default)]
pub struct RealtimeReport {
    /// Whether SCHED_FIFO was asked for (`--no-realtime`: not).
    pub requested: bool,
    /// The threads that got it, of receiver, merge, INS and output.
    pub fifo_granted: Vec<String>,
}

/// Asks for SCHED_FIFO `priority` for the calling thread if `wanted`; notes whether it came.
fn ask_fifo(wanted: bool, priority: i32, granted: &AtomicBool) {
    if wanted {
        granted.store(realtime::try_fifo(priority), Ordering::Relaxed);
    }
}

/// Puts the calling thread back to the normal scheduling policy.
fn back_to_normal() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_self is the calling thread; the parameter struct lives for the call.
    let _ = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
}

/// Aiding stamped at most this much before the last input handed on is taken at that input's
/// stamp (a `time_boot_ms` stamp is up to 1 ms behind a `time_usec` one); older is dropped.
const RESTAMP_WITHIN: TimeNs = TimeNs(20_000_000);

/// Everything a live run needs.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The connection string.
    pub connect: String,
    /// The camera directory (`None`: no frames, INS + baro (+ GPS) only).
    pub camera_dir: Option<PathBuf>,
    /// How the directory's file names give the exposure.
    pub frame_times: FrameTimes,
    /// The camera's calibration.
    pub calibration: Option<CameraCalibration>,
    /// The local frame's origin (`None`: the first GPS fix, with `[vision] ground_alt_m`).
    pub origin: Option<LogOrigin>,
    /// The service configuration (its `live` section: the frames' reorder window).
    pub config: ServiceConfig,
    /// Output folder: `inputs.mcap` (the recording), `report.json`, `trajectory.csv`.
    pub out: PathBuf,
    /// Which autopilot the position goes to.
    pub autopilot: Autopilot,
    /// Position messages per second.
    pub rate_hz: f64,
    /// End after this much log time from the first IMU sample (s).
    pub duration_s: Option<f64>,
    /// End when nothing arrives for this long after the first message (s).
    pub idle_exit_s: f64,
    /// No message for this long is a link drop (s).
    pub link_drop_s: f64,
    /// No new frame for this long, after frames came, is a camera stall (s).
    pub camera_stall_s: f64,
    /// Ask for SCHED_FIFO for the threads on the IMU-to-position path.
    pub realtime: bool,
    /// Stop cleanly when set (SIGINT/SIGTERM).
    pub stop: Arc<AtomicBool>,
}

/// The link as the merge saw it.
#[derive(Debug, Clone, Serialize, Default)]
pub struct LinkReport {
    /// Messages that decoded (valid CRC).
    pub messages: u64,
    /// Messages by name.
    pub by_name: BTreeMap<String, u64>,
    /// Frames of message ids the dialects do not know.
    pub unknown: u64,
    /// Frames that did not parse.
    pub malformed: u64,
    /// Frames missing from the senders' sequence numbers (lost, or dropped for a bad CRC).
    pub sequence_gaps: u64,
    /// Times nothing arrived for `link_drop_s` or longer.
    pub link_drops: u64,
    /// Longest time without a message (s).
    pub longest_silence_s: f64,
    /// The IMU message used.
    pub imu_message: Option<ImuMessage>,
    /// The baro message used.
    pub baro_message: Option<BaroMessage>,
    /// IMU or baro messages of a second stream, not used.
    pub other_streams: u64,
    /// IMU samples whose interval differs by more than a quarter from the one before.
    pub imu_rate_changes: u64,
    /// Inputs stamped before what was already handed on, dropped.
    pub out_of_order: u64,
    /// Aiding stamped up to 20 ms before what was handed on, taken at that stamp.
    pub aiding_restamped: u64,
    /// Messages with values out of range, or stamps on the UNIX epoch, not used.
    pub invalid: u64,
    /// GPS messages without a 3D fix.
    pub gps_no_fix: u64,
}

/// The camera source as the merge saw it.
#[derive(Debug, Clone, Serialize, Default)]
pub struct CameraReport {
    /// Frames handed on.
    pub frames: u64,
    /// Frames that appeared after IMU samples past their exposure, within the reorder window:
    /// handed on late, fused at their exposure through the filter's delayed fusion.
    pub reordered: u64,
    /// Frames that appeared more than the reorder window behind the IMU samples handed on, dropped.
    pub late: u64,
    /// Frames exposed at or before a frame already handed on, dropped.
    pub out_of_order: u64,
    /// Frames stamped on the companion's clock before its offset from the autopilot's was known.
    pub unmapped: u64,
    /// The matching of frames without a time to `CAMERA_TRIGGER` / `CAMERA_FEEDBACK`.
    pub triggers: TriggerReport,
    /// Files that could not be read.
    pub errors: u64,
    /// Times no new frame came for `camera_stall_s`.
    pub stalls: u64,
}

/// The timing of a live run in one place: the IMU-to-position latency beside the clock's offset
/// and jitter (each also in its own section).
#[derive(Debug, Clone, Serialize, Default)]
pub struct TimingReport {
    /// IMU message arrival to the position message sent, median (ms).
    pub imu_to_position_ms_p50: Option<f64>,
    /// The same, 99th percentile (ms).
    pub imu_to_position_ms_p99: Option<f64>,
    /// The same, largest (ms).
    pub imu_to_position_ms_max: Option<f64>,
    /// Companion clock minus autopilot clock, from the stamped stream (s).
    pub clock_offset_s: Option<f64>,
    /// The same, from TIMESYNC (s).
    pub timesync_offset_s: Option<f64>,
    /// TIMESYNC round trip, median (ms).
    pub timesync_rtt_ms_p50: Option<f64>,
    /// Arrival delay beyond the smallest, median (ms).
    pub clock_jitter_ms_p50: Option<f64>,
    /// The same, 99th percentile (ms).
    pub clock_jitter_ms_p99: Option<f64>,
}

impl TimingReport {
    fn of(output: &OutputReport, clock: &ClockReport) -> TimingReport {
        TimingReport {
            imu_to_position_ms_p50: output.imu_to_position_ms_p50,
            imu_to_position_ms_p99: output.imu_to_position_ms_p99,
            imu_to_position_ms_max: output.imu_to_position_ms_max,
            clock_offset_s: clock.offset_s,
            timesync_offset_s: clock.timesync.offset_s,
            timesync_rtt_ms_p50: clock.timesync.rtt_ms_p50,
            clock_jitter_ms_p50: clock.jitter_ms_p50,
            clock_jitter_ms_p99: clock.jitter_ms_p99,
        }
    }
}

/// The report of a live run (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct LiveReport {
    /// The connection string.
    pub connect: String,
    /// The autopilot the position went to.
    pub autopilot: Autopilot,
    /// The recording: replay it to reproduce the run.
    pub recording: String,
    /// Why the run ended.
    pub ended: String,
    /// Latency, clock offset and jitter.
    pub timing: TimingReport,
    /// The link.
    pub link: LinkReport,
    /// The camera source.
    pub camera: CameraReport,
    /// The autopilot clock against the companion's.
    pub clock: ClockReport,
    /// What went to the autopilot, and the latency.
    pub output: OutputReport,
    /// The scheduling of the threads on the IMU-to-position path.
    pub realtime: RealtimeReport,
    /// What was recorded.
    pub record: RecordReport,
    /// Horizontal error against GPS while GPS aided the filter (m, RMS; `None` without GPS):
    /// what `orthonav drift` reports as `aided_horizontal_error_m` for the same inputs.
    pub gps_aided_horizontal_rms_m: Option<f64>,
    /// The service's own report, as `orthonav replay` gives it (errors against GPS while it
    /// came; `output_digest` is the one a replay of the recording must give).
    pub service: ReplayReport,
}

/// The merge: turns arrivals into one input stream whose stamps never go back.
struct Merge {
    in_tx: Sender<Input>,
    rec_tx: Sender<Input>,
    last_t: Option<TimeNs>,
    last_imu: Option<TimeNs>,
    last_dt: Option<TimeNs>,
    pending: BTreeMap<(TimeNs, u64), Input>,
    n: u64,
    /// The reorder window for frames.
    window: TimeNs,
    /// The exposure of the last frame handed on.
    last_frame: Option<TimeNs>,
    link: LinkReport,
    camera: CameraReport,
    arrivals: Arc<Arrivals>,
    closed: bool,
}

fn restamp(input: &mut Input, t: TimeNs) {
    match input {
        Input::Imu(m) => m.t = t,
        Input::Baro(m) => m.t = t,
        Input::Gps(m) => m.t = t,
        Input::Frame(m) => m.t = t,
        Input::Truth(m) => m.t = t,
        Input::Origin(_) | Input::Calibration(_) => {}
    }
}

impl Merge {
    /// A merge whose frame reorder window is the configuration's `live.frame_reorder_window_s`.
    fn new(
        in_tx: Sender<Input>,
        rec_tx: Sender<Input>,
        arrivals: Arc<Arrivals>,
        live: &LiveConfig,
    ) -> Self {
        Merge {
            in_tx,
            rec_tx,
            last_t: None,
            last_imu: None,
            last_dt: None,
            pending: BTreeMap::new(),
            n: 0,
            window: TimeNs::from_secs_f64(live.frame_reorder_window_s),
            last_frame: None,
            link: LinkReport::default(),
            camera: CameraReport::default(),
            arrivals,
            closed: false,
        }
    }

    fn forward(&mut self, input: Input) {
        if let Some(t) = input.stamp() {
            self.last_t = Some(self.last_t.map_or(t, |l| l.max(t)));
        }
        if let Input::Frame(f) = &input {
            self.camera.frames += 1;
            self.last_frame = Some(f.t);
        }
        if self.closed {
            return;
        }
        // The INS thread first: the recorder is not on the path to the autopilot.
        if self.in_tx.send(input.clone()).is_err() {
            self.closed = true;
        }
        let _ = self.rec_tx.send(input);
    }

    /// A stamped input other than IMU: waits until an IMU sample at or after its stamp.
    fn offer(&mut self, mut input: Input) {
        let Some(t) = input.stamp() else {
            return self.forward(input);
        };
        let frame = matches!(input, Input::Frame(_));
        if frame && self.last_frame.is_some_and(|l| t <= l) {
            self.camera.out_of_order += 1;
            return;
        }
        if let Some(last) = self.last_t
            && t < last
        {
            if frame {
                // Behind the stream but within the window: handed on now, exposure kept; the INS
                // takes the estimate at the exposure from its history and fuses the fix there.
                if last - t <= self.window {
                    self.camera.reordered += 1;
                    return self.forward(input);
                }
                self.camera.late += 1;
                if self.camera.late <= 5 {
                    tracing::warn!(
                        "frame exposed at {t} appeared after {last} was handed on, beyond the \
                         reorder window: dropped"
                    );
                }
                return;
            }
            if last - t > RESTAMP_WITHIN {
                self.link.out_of_order += 1;
                return;
            }
            self.link.aiding_restamped += 1;
            restamp(&mut input, last);
        }
        self.n += 1;
        let key = (input.stamp().unwrap_or(TimeNs(0)), self.n);
        self.pending.insert(key, input);
    }

    fn release_until(&mut self, t: TimeNs) {
        while let Some(entry) = self.pending.first_entry() {
            if entry.key().0 > t {
                break;
            }
            let input = entry.remove();
            self.forward(input);
        }
    }

    /// An IMU sample read from the link at `received` and taken by the merge at `merged`.
    fn imu(&mut self, m: Stamped<orthonav_replay::ImuSample>, received: Instant, merged: Instant) {
        if self.last_imu.is_some_and(|l| m.t <= l) || self.last_t.is_some_and(|l| m.t < l) {
            self.link.out_of_order += 1;
            return;
        }
        if let Some(l) = self.last_imu {
            let dt = m.t - l;
            if let Some(p) = self.last_dt
                && (dt.as_secs_f64() - p.as_secs_f64()).abs() > 0.25 * p.as_secs_f64()
            {
                self.link.imu_rate_changes += 1;
            }
            self.last_dt = Some(dt);
        }
        self.release_until(m.t);
        self.last_imu = Some(m.t);
        self.arrivals.push(m.t, received, merged, Instant::now());
        self.forward(Input::Imu(m));
    }
}

/// Companion clock minus autopilot clock (µs): from TIMESYNC when it answered, else the stream's.
fn companion_offset_us(timesync: &Timesync, clock: &ClockSync) -> Option<i64> {
    timesync
        .offset_ns()
        .map(|o| o.div_euclid(1000))
        .or(clock.offset_us())
}

/// Frames given their exposure by a trigger, to the merge.
fn offer_matched(merge: &mut Merge, matched: Vec<(u64, SourceFrame)>) {
    for (t, f) in matched {
        merge.offer(Input::Frame(Stamped::new(log_time(t), f.frame)));
    }
}

/// A frame from the source, to the merge: at its exposure on the autopilot's clock, now or once
/// its trigger comes. A companion-clock stamp is mapped with the offset estimated for the IMU's
/// stream (`offset_us`: companion minus autopilot, µs).
fn place_frame(
    f: SourceFrame,
    now: Instant,
    wall0: Instant,
    offset_us: Option<i64>,
    matcher: &mut TriggerMatcher,
    merge: &mut Merge,
) {
    match f.time {
        FrameTime::AutopilotUs(t) => merge.offer(Input::Frame(Stamped::new(log_time(t), f.frame))),
        FrameTime::Companion(at) => {
            let us = offset_us.map(|o| nanos_since(wall0, at) / 1000 - o);
            match us.and_then(|u| u64::try_from(u).ok()) {
                Some(t) => merge.offer(Input::Frame(Stamped::new(log_time(t), f.frame))),
                None => merge.camera.unmapped += 1,
            }
        }
        FrameTime::Sequence(_) | FrameTime::Unknown => {
            let matched = matcher.frame(f, now);
            offer_matched(merge, matched);
        }
    }
}

/// Nanoseconds of the companion's monotonic clock from `start` to `at`.
fn nanos_since(start: Instant, at: Instant) -> i64 {
    i64::try_from(at.saturating_duration_since(start).as_nanos()).unwrap_or(i64::MAX)
}

/// A `TIMESYNC` (`tc1` 0: a request), to a system and component (0: any).
fn timesync_message(tc1: i64, ts1: i64, target_system: u32, target_component: u8) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1,
        ts1,
        target_system: u8::try_from(target_system).unwrap_or(0),
        target_component,
    })
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Runs the service on a live link until the link goes quiet, the duration is reached or a
/// signal comes; the recording and the report are finished on every one of those paths.
pub fn run(opts: &LiveOptions) -> Result<LiveReport> {
    let wall0 = Instant::now();
    let cfg = &opts.config;
    std::fs::create_dir_all(&opts.out).map_err(|e| ServiceError::output(&opts.out, e))?;
    let mut camera: Option<Box<dyn FrameSource>> = match &opts.camera_dir {
        Some(d) => Some(Box::new(
            DirectorySource::with_times(d, opts.frame_times)
                .map_err(|e| ServiceError::input(d, e))?,
        )),
        None => None,
    };
    let mut matcher = TriggerMatcher::new(Duration::from_secs_f64(
        cfg.live.frame_reorder_window_s.max(0.0),
    ));
    let vision_on = cfg.vision.enabled && camera.is_some();
    let (nav_map, locator) = if vision_on {
        let path = nav_map_path(cfg.vision.map.as_deref(), None);
        let locator = nav_locator(
            &path,
            &cfg.vision.map_bands,
            cfg.vision.map_structure_bands.as_ref(),
            cfg.vision.map_pixel_m,
            vision::service_locate_config(&cfg.vision),
        )?
        .locator;
        (
            Some(std::fs::canonicalize(&path).unwrap_or(path)),
            Some(locator),
        )
    } else {
        (None, None)
    };
    let geometry = locator.as_ref().map(|l| MapGeometry {
        crs: l.grid().crs,
        ground_alt_m: cfg.vision.ground_alt_m,
    });
    let link: Link = link::open(&opts.connect)?;
    let headers = Arc::new(Headers::default());
    let recording = opts.out.join("inputs.mcap");
    let csv = Some(opts.out.join("trajectory.csv"));
    let arrivals = Arc::new(Arrivals::default());
    let out_report = Arc::new(Mutex::new(OutputReport::default()));
    let gps_clock: Arc<Mutex<Option<GpsClock>>> = Arc::new(Mutex::new(None));
    let about = BTreeMap::from([
        ("connect".to_string(), opts.connect.clone()),
        (
            "config".to_string(),
            toml::to_string(cfg).unwrap_or_default(),
        ),
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
    ]);

    let (in_tx, in_rx) = bounded::<Input>(1024);
    let (rec_tx, rec_rx) = bounded::<Input>(1 << 16);
    let (out_tx, out_rx) = bounded::<Output>(4096);
    let (req_tx, req_rx) = bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = bounded::<VisionResult>(64);
    let (mav_tx, mav_rx) = bounded::<Received>(4096);
    let rx_stop = Arc::new(AtomicBool::new(false));
    let fifo = Arc::new(FifoGranted::default());
    {
        let (l, s, f, rt) = (link.clone(), rx_stop.clone(), fifo.clone(), opts.realtime);
        std::thread::Builder::new()
            .name("mavlink-rx".into())
            .spawn(move || {
                ask_fifo(rt, RX_PRIORITY, &f.receiver);
                link::receive(l, mav_tx, s)
            })
            .map_err(|e| ServiceError::Worker {
                thread: "mavlink-rx",
                what: e.to_string(),
            })?;
    }
    let ins_cfg = cfg.clone();
    let jitter = cfg.faults.vision_jitter_max_ms;
    let mut merge = Merge::new(in_tx, rec_tx, arrivals.clone(), &cfg.live);
    let mut clock = ClockSync::default();
    let mut timesync = Timesync::default();
    let mut converter = Converter::default();

    let (ins, outs, record, ended) = std::thread::scope(|s| {
        let vision_thread = locator.map(|locator| {
            std::thread::Builder::new()
                .name("vision".into())
                .spawn_scoped(s, move || vision::worker(locator, req_rx, res_tx, jitter))
        });
        let rec_path = recording.clone();
        let rec_map = nav_map.clone();
        let record_thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn_scoped(s, move || {
                recorder(&rec_path, rec_map.as_deref(), about, rec_rx)
            });
        let sink_opts = SinkOptions {
            autopilot: opts.autopilot,
            rate_hz: opts.rate_hz,
        };
        let sink = AutopilotSink::new(
            link.clone(),
            headers.clone(),
            sink_opts,
            arrivals.clone(),
            out_report.clone(),
            gps_clock.clone(),
        );
        let out_fifo = fifo.clone();
        let output_thread = std::thread::Builder::new()
            .name("output".into())
            .spawn_scoped(s, move || {
                ask_fifo(opts.realtime, OUTPUT_PRIORITY, &out_fifo.output);
                let sink: Box<dyn NavSink> = Box::new(sink);
                output::writer(out_rx, csv, Some(sink))
            });
        let ins_arrivals = arrivals.clone();
        let ins_fifo = fifo.clone();
        let ins_thread =
            std::thread::Builder::new()
                .name("ins".into())
                .spawn_scoped(s, move || {
                    ask_fifo(opts.realtime, INS_PRIORITY, &ins_fifo.ins);
                    let mut link = ThreadLink::new(req_tx, res_rx);
                    let mut nav = NavLoop::new(ins_cfg, Pacing::Replay, geometry, Some(out_tx));
                    for input in in_rx {
                        if let Input::Imu(m) = &input {
                            ins_arrivals.ins_took(m.t, Instant::now());
                        }
                        if !nav.handle(input, &mut link) {
                            break;
                        }
                    }
                    (nav.finish(&mut link), link.match_ms)
                });

        // The merge, on this thread.
        ask_fifo(opts.realtime, MERGE_PRIORITY, &fifo.merge);
        if let Some(o) = opts.origin {
            merge.forward(Input::Origin(o));
        }
        if let Some(c) = &opts.calibration {
            merge.forward(Input::Calibration(c.clone()));
        }
        let mut origin_sent = opts.origin.is_some();
        let mut last_seq: HashMap<(u32, u8), u8> = HashMap::new();
        let mut last_rx = Instant::now();
        let mut silent = false;
        let mut last_heartbeat: Option<Instant> = None;
        let mut last_frame: Option<Instant> = None;
        let mut stalled = false;
        let mut first_imu: Option<TimeNs> = None;
        let mut autopilot_id: Option<u32> = None;
        let ended = loop {
            if opts.stop.load(Ordering::Relaxed) {
                break "interrupted by a signal".to_string();
            }
            let now = Instant::now();
            if last_heartbeat.is_none_or(|h| now - h >= Duration::from_secs(1)) {
                last_heartbeat = Some(now);
                let _ = link.send(&headers.next(), &heartbeat());
                let ts1 = timesync.request(nanos_since(wall0, Instant::now()));
                let _ = link.send(
                    &headers.next(),
                    &timesync_message(0, ts1, autopilot_id.unwrap_or(0), 0),
                );
            }
            let item = mav_rx.recv_timeout(Duration::from_millis(5));
            let now = Instant::now();
            let quiet = (now - last_rx).as_secs_f64();
            match item {
                Ok(Received::Message { at, header, msg }) => {
                    if silent {
                        tracing::warn!("link back after {quiet:.1} s");
                    }
                    silent = false;
                    merge.link.longest_silence_s = merge.link.longest_silence_s.max(quiet);
                    last_rx = at;
                    merge.link.messages += 1;
                    *merge
                        .link
                        .by_name
                        .entry(mavlink::Message::message_name(msg.as_ref()).to_string())
                        .or_insert(0) += 1;
                    let key = (header.system_id, header.component_id);
                    if let Some(prev) = last_seq.insert(key, header.sequence) {
                        merge.link.sequence_gaps += sequence_gap(prev, header.sequence);
                    }
                    match msg.as_ref() {
                        MavMessage::HEARTBEAT(h)
                            if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                                && autopilot_id != Some(header.system_id) =>
                        {
                            autopilot_id = Some(header.system_id);
                            headers.set_system(header.system_id);
                            tracing::info!(
                                "autopilot {:?}, system {}",
                                h.autopilot,
                                header.system_id
                            );
                        }
                        MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                            // The autopilot's request: answered with this side's mapping of its
                            // clock, so the stamps orthonav sends (autopilot time) and its clock
                            // agree for the autopilot's own timesync.
                            let offset_ns =
                                timesync.offset_ns().or(clock.offset_us().map(|o| o * 1000));
                            if let Some(o) = offset_ns {
                                let tc1 = nanos_since(wall0, at) - o;
                                let answer = timesync_message(
                                    tc1.max(1),
                                    ts.ts1,
                                    header.system_id,
                                    header.component_id,
                                );
                                let _ = link.send(&headers.next(), &answer);
                                timesync.answered_request();
                            }
                        }
                        MavMessage::TIMESYNC(ts) => {
                            timesync.answer(ts.ts1, ts.tc1, nanos_since(wall0, at));
                        }
                        MavMessage::SYSTEM_TIME(t) => {
                            if let Ok(mut g) = gps_clock.lock() {
                                *g = GpsClock::from_system_time(t.time_unix_usec, t.time_boot_ms);
                            }
                            matcher.system_time(t.time_unix_usec, t.time_boot_ms);
                        }
                        MavMessage::CAMERA_TRIGGER(c) => {
                            let matched = matcher.trigger(
                                TriggerMessage::CameraTrigger,
                                c.time_usec,
                                u64::from(c.seq),
                                at,
                            );
                            offer_matched(&mut merge, matched);
                        }
                        MavMessage::CAMERA_FEEDBACK(c) => {
                            let matched = matcher.trigger(
                                TriggerMessage::CameraFeedback,
                                c.time_usec,
                                u64::from(c.img_idx),
                                at,
                            );
                            offer_matched(&mut merge, matched);
                        }
                        _ => {}
                    }
                    let Some(c) = converter.convert(&msg) else {
                        continue;
                    };
                    let stamp_us = c.stamp_us();
                    if stamp_us >= EPOCH_THRESHOLD_US {
                        merge.link.invalid += 1;
                        continue;
                    }
                    let since_start_us = (at - wall0).as_micros() as i64;
                    clock.observe(since_start_us, stamp_us);
                    let t = log_time(stamp_us);
                    match c {
                        Converted::Imu(_, sample) => {
                            let offset_us = companion_offset_us(&timesync, &clock);
                            let matched = matcher.pair(now);
                            offer_matched(&mut merge, matched);
                            if let Some(cam) = camera.as_mut() {
                                for f in cam.poll() {
                                    last_frame = Some(now);
                                    if stalled {
                                        stalled = false;
                                        send_status(
                                            &link,
                                            &headers,
                                            MavSeverity::MAV_SEVERITY_INFO,
                                            "orthonav: camera frames again",
                                        );
                                    }
                                    place_frame(f, now, wall0, offset_us, &mut matcher, &mut merge);
                                }
                            }
                            let f0 = *first_imu.get_or_insert(t);
                            if opts
                                .duration_s
                                .is_some_and(|d| t > f0 + TimeNs::from_secs_f64(d))
                            {
                                break "the requested duration was reached".to_string();
                            }
                            merge.imu(Stamped::new(t, sample), at, now);
                        }
                        Converted::Baro(_, b) => merge.offer(Input::Baro(Stamped::new(t, b))),
                        Converted::Gps(_, g) => {
                            if !origin_sent {
                                origin_sent = true;
                                merge.forward(Input::Origin(LogOrigin {
                                    lat_deg: g.lat_deg,
                                    lon_deg: g.lon_deg,
                                    alt_m: g.alt_m,
                                    ground_alt_m: cfg.vision.ground_alt_m,
                                }));
                            }
                            merge.offer(Input::Gps(Stamped::new(t, g)));
                        }
                    }
                }
                Ok(Received::Unknown) => merge.link.unknown += 1,
                Ok(Received::Malformed(e)) => {
                    merge.link.malformed += 1;
                    if merge.link.malformed <= 5 {
                        tracing::warn!("malformed MAVLink frame: {e}");
                    }
                }
                Ok(Received::Closed(why)) => break format!("the link closed: {why}"),
                Err(RecvTimeoutError::Disconnected) => break "the link closed".to_string(),
                Err(RecvTimeoutError::Timeout) => {
                    // Counted from the first message: the autopilot may start after orthonav.
                    if quiet >= opts.idle_exit_s && merge.link.messages > 0 {
                        break format!("nothing received for {quiet:.1} s");
                    }
                    if quiet >= opts.link_drop_s && !silent && merge.link.messages > 0 {
                        silent = true;
                        merge.link.link_drops += 1;
                        tracing::warn!("link silent for {quiet:.1} s");
                    }
                    let offset_us = companion_offset_us(&timesync, &clock);
                    let matched = matcher.pair(now);
                    offer_matched(&mut merge, matched);
                    if let Some(cam) = camera.as_mut() {
                        for f in cam.poll() {
                            last_frame = Some(now);
                            place_frame(f, now, wall0, offset_us, &mut matcher, &mut merge);
                        }
                    }
                }
            }
            if let Some(lf) = last_frame
                && !stalled
                && !silent
                && (now - lf).as_secs_f64() >= opts.camera_stall_s
            {
                stalled = true;
                merge.camera.stalls += 1;
                send_status(
                    &link,
                    &headers,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "orthonav: camera stalled",
                );
            }
            if merge.closed {
                break "the INS thread stopped".to_string();
            }
        };
        tracing::info!("live run ended: {ended}");
        if fifo.merge.load(Ordering::Relaxed) {
            back_to_normal();
        }
        rx_stop.store(true, Ordering::Relaxed);
        merge.release_until(TimeNs(i64::MAX));
        merge.camera.errors = camera.as_ref().map_or(0, |c| c.errors());
        matcher.finish();
        merge.camera.triggers = matcher.report.clone();
        let Merge {
            in_tx,
            rec_tx,
            link: link_report,
            camera: camera_report,
            ..
        } = merge;
        drop(in_tx);
        drop(rec_tx);
        let ins = threads::join(ins_thread);
        let outs = threads::join(output_thread);
        let record = threads::join(record_thread);
        if let Some(Ok(h)) = vision_thread {
            match h.join() {
                Err(p) => tracing::error!("vision thread panicked: {}", panic_text(p)),
                Ok(Some(fault)) => {
                    tracing::error!("vision stopped: the map is unreadable: {fault}")
                }
                Ok(None) => {}
            }
        }
        (ins, outs, record, (ended, link_report, camera_report))
    });
    let (ended, mut link_report, camera_report) = ended;
    link_report.imu_message = converter.imu;
    link_report.baro_message = converter.baro;
    link_report.other_streams = converter.other_streams;
    link_report.invalid += converter.invalid;
    link_report.gps_no_fix = converter.gps_no_fix;
    let (summary, match_ms) = ins.map_err(|what| ServiceError::Worker {
        thread: "ins",
        what,
    })?;
    let outs: OutputSummary = outs.map_err(|what| ServiceError::Worker {
        thread: "output",
        what,
    })??;
    let record = record.map_err(|what| ServiceError::Worker {
        thread: "recorder",
        what,
    })?;
    let wall_s = wall0.elapsed().as_secs_f64();
    let stopped = (!ended.starts_with("nothing received")
        && !ended.starts_with("the requested duration"))
    .then(|| ended.clone());
    let aided = summary.aided_horizontal();
    let gps_aided_horizontal_rms_m = (aided.count > 0).then_some(aided.rms);
    let mut service = build_report(&recording, &summary, &outs, &match_ms, wall_s, stopped, 0);
    service.nav_map = nav_map.map(|p| p.display().to_string());
    let clock_report = {
        let mut c = clock.report();
        c.timesync = timesync.report(c.offset_s);
        c
    };
    let output_report = out_report.lock().map(|r| r.clone()).unwrap_or_default();
    let report = LiveReport {
        connect: opts.connect.clone(),
        autopilot: opts.autopilot,
        recording: recording.display().to_string(),
        ended,
        timing: TimingReport::of(&output_report, &clock_report),
        link: link_report,
        camera: camera_report,
        clock: clock_report,
        output: output_report,
        realtime: RealtimeReport {
            requested: opts.realtime,
            fifo_granted: [
                ("receiver", &fifo.receiver),
                ("merge", &fifo.merge),
                ("ins", &fifo.ins),
                ("output", &fifo.output),
            ]
            .iter()
            .filter(|(_, g)| g.load(Ordering::Relaxed))
            .map(|(n, _)| n.to_string())
            .collect(),
        },
        record,
        gps_aided_horizontal_rms_m,
        service,
    };
    let p = opts.out.join("report.json");
    let text =
        serde_json::to_string_pretty(&report).map_err(|e| ServiceError::output(&p, e.into()))?;
    std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
    if let Some(e) = &report.record.error {
        return Err(ServiceError::output(
            &recording,
            std::io::Error::other(e.clone()),
        ));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_replay::{BaroSample, CameraFrame, ImageFormat, ImuSample};
    use std::path::Path;

    /// A merge as `run` builds it from the configuration text `toml`.
    fn merge_of(toml: &str) -> (Merge, crossbeam_channel::Receiver<Input>) {
        let cfg = ServiceConfig::from_toml_str(toml, Path::new("cfg.toml")).unwrap();
        let (in_tx, in_rx) = bounded(64);
        let (rec_tx, _rec_rx) = bounded(64);
        let m = Merge::new(in_tx, rec_tx, Arc::new(Arrivals::default()), &cfg.live);
        (m, in_rx)
    }

    fn merge() -> (Merge, crossbeam_channel::Receiver<Input>) {
        merge_of("[live]\nframe_reorder_window_s = 0.05")
    }

    fn ms(t: i64) -> TimeNs {
        TimeNs(t * 1_000_000)
    }

    fn imu(t: i64) -> Stamped<ImuSample> {
        Stamped::new(
            ms(t),
            ImuSample {
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, 0.0, -9.8],
            },
        )
    }

    fn frame(t: i64) -> Input {
        Input::Frame(Stamped::new(
            ms(t),
            CameraFrame {
                format: ImageFormat::Png,
                width: 1,
                height: 1,
                data: vec![],
            },
        ))
    }

    #[test]
    fn the_stream_handed_on_never_goes_back() {
        let (mut m, rx) = merge();
        // No reorder window: a frame behind the stream is late.
        m.window = TimeNs(0);
        let now = Instant::now();
        m.imu(imu(5), now, now);
        // A baro sample ahead of the IMU waits for the IMU sample that reaches it.
        m.offer(Input::Baro(Stamped::new(
            ms(12),
            BaroSample {
                pressure_alt_m: 1.0,
            },
        )));
        m.offer(frame(8));
        m.imu(imu(10), now, now);
        // A frame exposed before what was handed on is late; a baro 1 ms behind is restamped.
        m.offer(frame(9));
        m.offer(Input::Baro(Stamped::new(
            ms(9),
            BaroSample {
                pressure_alt_m: 2.0,
            },
        )));
        m.imu(imu(15), now, now);
        // An IMU sample older than the last is out of order.
        m.imu(imu(14), now, now);
        drop(m.in_tx.clone());
        let got: Vec<(char, Option<TimeNs>)> = rx
            .try_iter()
            .map(|i| {
                let c = match &i {
                    Input::Imu(_) => 'i',
                    Input::Baro(_) => 'b',
                    Input::Frame(_) => 'f',
                    _ => '?',
                };
                (c, i.stamp())
            })
            .collect();
        assert_eq!(
            got,
            vec![
                ('i', Some(ms(5))),
                ('f', Some(ms(8))),
                ('i', Some(ms(10))),
                ('b', Some(ms(10))),
                ('b', Some(ms(12))),
                ('i', Some(ms(15))),
            ]
        );
        assert_eq!(m.camera.late, 1);
        assert_eq!(m.link.aiding_restamped, 1);
        assert_eq!(m.link.out_of_order, 1);
    }

    #[test]
    fn a_late_frame_within_the_window_is_handed_on_at_its_exposure() {
        let (mut m, rx) = merge();
        let now = Instant::now();
        m.imu(imu(100), now, now);
        // 40 ms behind, within the 50 ms window: handed on now, its exposure kept.
        m.offer(frame(60));
        // Exposed before the last frame handed on: out of order.
        m.offer(frame(40));
        // 80 ms behind: beyond the window, dropped.
        m.imu(imu(200), now, now);
        m.offer(frame(120));
        let got: Vec<Option<TimeNs>> = rx.try_iter().map(|i| i.stamp()).collect();
        assert_eq!(got, vec![Some(ms(100)), Some(ms(60)), Some(ms(200))]);
        assert_eq!(
            (m.camera.reordered, m.camera.late, m.camera.out_of_order),
            (1, 1, 1)
        );
    }

    #[test]
    fn the_configured_reorder_window_decides_which_late_frames_are_fused() {
        // A frame 80 ms behind the stream: within the default 0.2 s window, beyond 0.05 s.
        let late_by_80_ms = |toml: &str| {
            let (mut m, rx) = merge_of(toml);
            let now = Instant::now();
            m.imu(imu(200), now, now);
            m.offer(frame(120));
            let got: Vec<Option<TimeNs>> = rx.try_iter().map(|i| i.stamp()).collect();
            (got, m.camera.reordered, m.camera.late)
        };
        assert_eq!(
            late_by_80_ms(""),
            (vec![Some(ms(200)), Some(ms(120))], 1, 0)
        );
        assert_eq!(
            late_by_80_ms("[live]\nframe_reorder_window_s = 0.05"),
            (vec![Some(ms(200))], 0, 1)
        );
    }
}
