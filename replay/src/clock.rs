//! The replay clock: the log's messages as one deterministic, time-ordered stream.
//!
//! Time here is log time only. Whoever paces the replay against a wall clock (real time × a speed
//! factor) does so outside this crate, from [`Tick::t`] and [`ReplayClock::elapsed`].

use crate::mcap_io::{LogError, LogMessage, LogReader, ReadStop};
use orthonav_filter::TimeNs;
use std::collections::VecDeque;
use std::path::Path;

/// One step of the clock: a message and the log time it happens at.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Log time of the message (its stamp).
    pub t: TimeNs,
    /// Log time since the previous tick (zero for the first and for equal stamps).
    pub dt: TimeNs,
    /// The message.
    pub msg: LogMessage,
}

/// The merged stream of a log in log-time order, ties in the order given (file order).
#[derive(Debug, Clone)]
pub struct ReplayClock {
    queue: VecDeque<LogMessage>,
    now: Option<TimeNs>,
    start: Option<TimeNs>,
    stop: Option<ReadStop>,
}

impl ReplayClock {
    /// A clock over `messages`, stably sorted by stamp.
    pub fn new(mut messages: Vec<LogMessage>) -> ReplayClock {
        messages.sort_by_key(LogMessage::t);
        let start = messages.first().map(LogMessage::t);
        ReplayClock {
            queue: messages.into(),
            now: None,
            start,
            stop: None,
        }
    }

    /// A clock over a log file. A message that fails to decode is an error; a damaged file is
    /// replayed up to the damage, which [`ReplayClock::read_stop`] reports.
    pub fn from_log(path: &Path) -> Result<ReplayClock, LogError> {
        let reader = LogReader::open(path)?;
        let mut it = reader.messages();
        let mut msgs = Vec::new();
        for m in it.by_ref() {
            msgs.push(m?);
        }
        let stop = it.stop().cloned();
        let mut clock = ReplayClock::new(msgs);
        clock.stop = stop;
        Ok(clock)
    }

    /// Keep only messages with `start ≤ t < end` (either bound optional).
    pub fn window(mut self, start: Option<TimeNs>, end: Option<TimeNs>) -> ReplayClock {
        self.queue
            .retain(|m| start.is_none_or(|s| m.t() >= s) && end.is_none_or(|e| m.t() < e));
        self.start = self.queue.front().map(LogMessage::t);
        self
    }

    /// Where reading the log stopped early, if it did.
    pub fn read_stop(&self) -> Option<&ReadStop> {
        self.stop.as_ref()
    }

    /// Log time of the last tick (`None` before the first).
    pub fn now(&self) -> Option<TimeNs> {
        self.now
    }

    /// Stamp of the first message.
    pub fn start(&self) -> Option<TimeNs> {
        self.start
    }

    /// Log time elapsed since the first message, at the last tick.
    pub fn elapsed(&self) -> TimeNs {
        match (self.now, self.start) {
            (Some(n), Some(s)) => n - s,
            _ => TimeNs::ZERO,
        }
    }

    /// Stamp of the next message, without consuming it.
    pub fn peek_time(&self) -> Option<TimeNs> {
        self.queue.front().map(LogMessage::t)
    }

    /// Messages not yet yielded.
    pub fn remaining(&self) -> usize {
        self.queue.len()
    }

    /// The next message.
    pub fn next_tick(&mut self) -> Option<Tick> {
        let msg = self.queue.pop_front()?;
        let t = msg.t();
        let dt = self.now.map_or(TimeNs::ZERO, |n| t - n);
        self.now = Some(t);
        Some(Tick { t, dt, msg })
    }

    /// Every message with stamp ≤ `t`, in order; the clock then stands at `t`'s last message.
    pub fn advance_to(&mut self, t: TimeNs) -> Vec<Tick> {
        let mut out = Vec::new();
        while self.peek_time().is_some_and(|n| n <= t) {
            if let Some(k) = self.next_tick() {
                out.push(k);
            }
        }
        out
    }
}

impl Iterator for ReplayClock {
    type Item = Tick;
    fn next(&mut self) -> Option<Tick> {
        self.next_tick()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{BaroSample, Stamped};

    fn baro(t: i64, v: f64) -> LogMessage {
        LogMessage::Baro(Stamped::new(TimeNs(t), BaroSample { pressure_alt_m: v }))
    }

    #[test]
    fn ticks_are_time_ordered_stable_and_repeatable() {
        let msgs = vec![baro(30, 0.0), baro(10, 1.0), baro(30, 2.0), baro(20, 3.0)];
        let a: Vec<Tick> = ReplayClock::new(msgs.clone()).collect();
        let b: Vec<Tick> = ReplayClock::new(msgs).collect();
        assert_eq!(a, b);
        let order: Vec<(i64, i64)> = a.iter().map(|k| (k.t.0, k.dt.0)).collect();
        assert_eq!(order, vec![(10, 0), (20, 10), (30, 10), (30, 0)]);
        assert_eq!(a[2].msg, baro(30, 0.0), "equal stamps keep input order");
        let mut c = ReplayClock::new(vec![baro(5, 0.0), baro(15, 0.0), baro(25, 0.0)])
            .window(Some(TimeNs(10)), None);
        assert_eq!(c.advance_to(TimeNs(20)).len(), 1);
        assert_eq!(c.elapsed(), TimeNs(0));
        assert_eq!(c.remaining(), 1);
    }
}
