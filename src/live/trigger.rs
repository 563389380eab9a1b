//! Frames whose names carry no exposure time, matched to the autopilot's camera trigger messages:
//! `CAMERA_TRIGGER` (PX4, ArduPilot: `time_usec`, `seq`) or `CAMERA_FEEDBACK` (ArduPilot:
//! `time_usec`, `img_idx`), whichever kind arrives first (the other is counted, not mixed in).
//!
//! The rule: a frame whose name carries the camera's sequence number takes the time of the
//! trigger with that number (`seq`, or `img_idx` modulo 2¹⁶); a frame whose name says nothing
//! takes the oldest trigger not yet taken, in order of arrival. A trigger's `time_usec` is
//! autopilot boot time (the log clock, as the IMU's stamps) or, when it is that large, UNIX time,
//! mapped to boot time through the autopilot's `SYSTEM_TIME`. In order of arrival, a gap in the
//! triggers' numbers is a lost trigger: the frame that comes for it is dropped, not given the next
//! trigger's time; a trigger whose frame has not come within the reorder window is taken as one
//! the camera missed, so the frames after it are not shifted onto earlier triggers. Frames waiting
//! longer than the window for their trigger, and triggers no frame took, are counted; a frame
//! numbered before the oldest trigger kept is refused with a count.

use super::camera::{FrameTime, SourceFrame};
use super::timesync::EPOCH_THRESHOLD_US;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Which trigger message the run takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum TriggerMessage {
    /// `CAMERA_TRIGGER` (`seq`: 32 bits).
    CameraTrigger,
    /// `CAMERA_FEEDBACK` (`img_idx`: 16 bits).
    CameraFeedback,
}

impl TriggerMessage {
    /// The sequence numbers wrap at this.
    fn modulus(self) -> u64 {
        match self {
            TriggerMessage::CameraTrigger => 1 << 32,
            TriggerMessage::CameraFeedback => 1 << 16,
        }
    }
}

/// What the matching did (`camera.triggers` in the report).
#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct TriggerReport {
    /// The trigger message in use.
    pub message: Option<TriggerMessage>,
    /// Trigger messages of that kind received.
    pub triggers: u64,
    /// Trigger messages of the other kind, not used.
    pub other_kind: u64,
    /// Triggers stamped in UNIX time before any `SYSTEM_TIME` came to map them, not used.
    pub unmapped: u64,
    /// Triggers missing from the sequence numbers (lost on the link).
    pub lost: u64,
    /// Frames matched by their sequence number.
    pub matched_by_seq: u64,
    /// Frames matched in order of arrival.
    pub matched_in_order: u64,
    /// Frames that found no trigger: none came within the window, or theirs was lost.
    pub unmatched_frames: u64,
    /// Triggers no frame took.
    pub unmatched_triggers: u64,
    /// Frames numbered before the oldest trigger kept, refused.
    pub older_than_kept: u64,
}

/// One trigger, or the place of a lost one (`exposure_us` `None`).
#[derive(Debug, Clone, Copy)]
struct Kept {
    seq: u64,
    exposure_us: Option<u64>,
    received: Instant,
}

/// Triggers kept for frames numbered by sequence (at 5 Hz, 50 s of them).
const KEPT: usize = 256;

/// Pairs frames with trigger times.
#[derive(Debug)]
pub struct TriggerMatcher {
    window: Duration,
    kept: VecDeque<Kept>,
    waiting: VecDeque<(SourceFrame, Instant)>,
    last_seq: Option<u64>,
    unix_at_boot_us: Option<i64>,
    /// What was matched and what was not.
    pub report: TriggerReport,
}

/// A frame and its exposure, autopilot boot µs.
pub type Matched = (u64, SourceFrame);

impl TriggerMatcher {
    /// A matcher whose frames wait at most `window` for their trigger, and whose triggers wait
    /// as long for their frame when matched in order.
    pub fn new(window: Duration) -> TriggerMatcher {
        TriggerMatcher {
            window,
            kept: VecDeque::new(),
            waiting: VecDeque::new(),
            last_seq: None,
            unix_at_boot_us: None,
            report: TriggerReport::default(),
        }
    }

    /// The autopilot's `SYSTEM_TIME`: maps UNIX-time trigger stamps to boot time.
    pub fn system_time(&mut self, time_unix_usec: u64, time_boot_ms: u32) {
        if let Ok(unix) = i64::try_from(time_unix_usec)
            && time_unix_usec >= EPOCH_THRESHOLD_US
        {
            self.unix_at_boot_us = Some(unix - i64::from(time_boot_ms) * 1000);
        }
    }

    /// A trigger message received at `now`; the frames it completes.
    pub fn trigger(
        &mut self,
        kind: TriggerMessage,
        time_usec: u64,
        seq: u64,
        now: Instant,
    ) -> Vec<Matched> {
        match self.report.message {
            None => {
                tracing::info!("camera frames matched to {kind:?}");
                self.report.message = Some(kind);
            }
            Some(k) if k == kind => {}
            Some(_) => {
                self.report.other_kind += 1;
                return Vec::new();
            }
        }
        self.report.triggers += 1;
        let exposure_us = if time_usec >= EPOCH_THRESHOLD_US {
            let mapped = self
                .unix_at_boot_us
                .and_then(|b| u64::try_from(i64::try_from(time_usec).ok()? - b).ok());
            if mapped.is_none() {
                // Its place is kept: the frame that comes for it is dropped, not shifted.
                self.report.unmapped += 1;
            }
            mapped
        } else {
            Some(time_usec)
        };
        let m = kind.modulus();
        let seq = seq % m;
        // A gap in the numbers: the triggers between were lost; their places are kept so that
        // frames matched in order do not take the next trigger's time.
        if let Some(last) = self.last_seq {
            let gap = (seq + m - last) % m;
            if gap > 1 && gap < 64 {
                for k in 1..gap {
                    self.report.lost += 1;
                    self.keep(Kept {
                        seq: (last + k) % m,
                        exposure_us: None,
                        received: now,
                    });
                }
            }
        }
        self.last_seq = Some(seq);
        self.keep(Kept {
            seq,
            exposure_us,
            received: now,
        });
        self.pair(now)
    }

    fn keep(&mut self, k: Kept) {
        if self.kept.len() >= KEPT
            && let Some(old) = self.kept.pop_front()
            && old.exposure_us.is_some()
        {
            self.report.unmatched_triggers += 1;
        }
        self.kept.push_back(k);
    }

    /// A frame without an exposure time (its [`FrameTime`] is a sequence number or nothing),
    /// appeared at `now`; the frames matched now (this one, or none while it waits).
    pub fn frame(&mut self, f: SourceFrame, now: Instant) -> Vec<Matched> {
        self.waiting.push_back((f, now));
        self.pair(now)
    }

    /// Matches what can be matched; drops what waited longer than the window.
    pub fn pair(&mut self, now: Instant) -> Vec<Matched> {
        let mut out = Vec::new();
        let mut still = VecDeque::new();
        while let Some((f, at)) = self.waiting.pop_front() {
            match f.time {
                FrameTime::Sequence(n) => match self.take_seq(n) {
                    SeqMatch::Exposure(t) => {
                        self.report.matched_by_seq += 1;
                        out.push((t, f));
                    }
                    SeqMatch::Lost => self.report.unmatched_frames += 1,
                    SeqMatch::Older => {
                        self.report.older_than_kept += 1;
                        if self.report.older_than_kept <= 5 {
                            tracing::warn!(
                                "frame {} numbered before the oldest trigger kept: refused",
                                f.name
                            );
                        }
                    }
                    SeqMatch::NotYet => still.push_back((f, at)),
                },
                _ => {
                    // In order of arrival: triggers whose frame did not come in time are
                    // taken as missed by the camera.
                    while self
                        .kept
                        .front()
                        .is_some_and(|k| now.duration_since(k.received) > self.window)
                    {
                        if self
                            .kept
                            .pop_front()
                            .is_some_and(|k| k.exposure_us.is_some())
                        {
                            self.report.unmatched_triggers += 1;
                        }
                    }
                    if !still.is_empty() {
                        // Frames in order: one waits, those after it wait too.
                        still.push_back((f, at));
                        continue;
                    }
                    match self.kept.pop_front() {
                        Some(Kept {
                            exposure_us: Some(t),
                            ..
                        }) => {
                            self.report.matched_in_order += 1;
                            out.push((t, f));
                        }
                        Some(Kept {
                            exposure_us: None, ..
                        }) => self.report.unmatched_frames += 1,
                        None => still.push_back((f, at)),
                    }
                }
            }
        }
        // Frames that waited too long for their trigger.
        while still
            .front()
            .is_some_and(|(_, at)| now.duration_since(*at) > self.window)
        {
            if let Some((f, _)) = still.pop_front() {
                self.report.unmatched_frames += 1;
                if self.report.unmatched_frames <= 5 {
                    tracing::warn!("frame {}: no trigger for it within the window", f.name);
                }
            }
        }
        self.waiting = still;
        out
    }

    fn take_seq(&mut self, n: u64) -> SeqMatch {
        let Some(kind) = self.report.message else {
            return SeqMatch::NotYet;
        };
        let m = kind.modulus();
        let n = n % m;
        if let Some(k) = self
            .kept
            .iter()
            .position(|k| k.seq == n)
            .and_then(|i| self.kept.remove(i))
        {
            return k.exposure_us.map_or(SeqMatch::Lost, SeqMatch::Exposure);
        }
        match self.kept.front() {
            // Behind the oldest kept, modulo the wrap: its trigger is gone.
            Some(oldest) if (oldest.seq + m - n) % m < m / 2 => SeqMatch::Older,
            _ => SeqMatch::NotYet,
        }
    }

    /// The end of the run: frames still waiting and triggers no frame took are counted.
    pub fn finish(&mut self) {
        self.report.unmatched_frames += self.waiting.len() as u64;
        self.waiting.clear();
        self.report.unmatched_triggers +=
            self.kept.iter().filter(|k| k.exposure_us.is_some()).count() as u64;
        self.kept.clear();
    }
}

enum SeqMatch {
    Exposure(u64),
    Lost,
    Older,
    NotYet,
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_replay::{CameraFrame, ImageFormat};

    fn frame(time: FrameTime, name: &str) -> SourceFrame {
        SourceFrame {
            time,
            frame: CameraFrame {
                format: ImageFormat::Png,
                width: 1,
                height: 1,
                data: vec![],
            },
            name: name.into(),
        }
    }

    fn times(m: &[Matched]) -> Vec<(u64, &str)> {
        m.iter().map(|(t, f)| (*t, f.name.as_str())).collect()
    }

    const FB: TriggerMessage = TriggerMessage::CameraFeedback;
    const TR: TriggerMessage = TriggerMessage::CameraTrigger;

    #[test]
    fn by_sequence_number_before_or_after_the_trigger_and_refused_when_older() {
        let t0 = Instant::now();
        let mut m = TriggerMatcher::new(Duration::from_millis(200));
        // The frame before its trigger waits for it; after it, it is matched at once.
        assert!(m.frame(frame(FrameTime::Sequence(11), "b"), t0).is_empty());
        assert_eq!(times(&m.trigger(FB, 1_000_000, 10, t0)), vec![]);
        assert_eq!(
            times(&m.trigger(FB, 1_200_000, 11, t0)),
            vec![(1_200_000, "b")]
        );
        assert_eq!(
            times(&m.frame(frame(FrameTime::Sequence(10), "a"), t0)),
            vec![(1_000_000, "a")]
        );
        // img_idx is 16 bits: a name numbered past it still matches.
        m.trigger(FB, 1_400_000, 12, t0);
        assert_eq!(
            times(&m.frame(frame(FrameTime::Sequence(65_536 + 12), "c"), t0)),
            vec![(1_400_000, "c")]
        );
        // Older than every trigger kept: refused; one whose trigger never comes: dropped.
        m.trigger(FB, 1_600_000, 13, t0);
        assert!(m.frame(frame(FrameTime::Sequence(3), "old"), t0).is_empty());
        assert_eq!(m.report.older_than_kept, 1);
        assert!(m.frame(frame(FrameTime::Sequence(20), "x"), t0).is_empty());
        assert!(m.pair(t0 + Duration::from_millis(300)).is_empty());
        m.finish();
        let r = &m.report;
        assert_eq!((r.matched_by_seq, r.unmatched_frames), (3, 1));
        assert_eq!(r.unmatched_triggers, 1, "13 was never taken");
        // The other kind is counted, not used.
        assert!(m.trigger(TR, 5, 1, t0).is_empty());
        assert_eq!(m.report.other_kind, 1);
    }

    #[test]
    fn in_order_of_arrival_lost_and_missed_triggers_shift_nothing() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut m = TriggerMatcher::new(Duration::from_millis(100));
        let f = |n: &str| frame(FrameTime::Unknown, n);
        m.trigger(TR, 1_000, 0, ms(0));
        assert_eq!(times(&m.frame(f("a"), ms(50))), vec![(1_000, "a")]);
        // Trigger 1 lost on the link: frame b, written for it, is dropped, not given 2's time.
        assert!(m.frame(f("b"), ms(250)).is_empty());
        assert_eq!(times(&m.trigger(TR, 3_000, 2, ms(400))), vec![]);
        assert_eq!(m.report.unmatched_frames, 1);
        assert_eq!(m.report.lost, 1);
        assert_eq!(times(&m.frame(f("c"), ms(450))), vec![(3_000, "c")]);
        // The camera missed trigger 3: by frame d's arrival it is stale and skipped.
        m.trigger(TR, 4_000, 3, ms(600));
        m.trigger(TR, 5_000, 4, ms(780));
        assert_eq!(times(&m.frame(f("d"), ms(810))), vec![(5_000, "d")]);
        assert_eq!(m.report.unmatched_triggers, 1);
        // Epoch stamps need SYSTEM_TIME first; the frame for one that could not be mapped is
        // dropped.
        assert!(m.trigger(TR, 1_767_225_601_000_000, 5, ms(900)).is_empty());
        assert_eq!(m.report.unmapped, 1);
        assert!(m.frame(f("e5"), ms(920)).is_empty());
        assert_eq!(m.report.unmatched_frames, 2);
        m.system_time(1_767_225_600_000_000, 0);
        m.trigger(TR, 1_767_225_601_500_000, 6, ms(1000));
        assert_eq!(times(&m.frame(f("e"), ms(1010))), vec![(1_500_000, "e")]);
        assert_eq!(m.report.matched_in_order, 4);
    }
}
