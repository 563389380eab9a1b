//! The cause of each deadline miss of `orthonav bench-loop`: the loop itself, another task of the
//! guest, or the host taking the core away.
//!
//! The INS core runs two threads of the bench: the reader, spinning until each release, and the
//! INS thread. Around every message it handles, the INS thread reads both threads' CPU clocks
//! (`CLOCK_THREAD_CPUTIME_ID`: the kernel does not count stolen time as run time) and run delays
//! (`/proc/<tid>/schedstat`), which cuts the core's time into segments:
//! - *idle*, the INS thread waiting for the next release: the reader's run delay is another guest
//!   task's time; the reader's wall time that it neither ran nor waited is the host's (it never
//!   sleeps when it spins; a sleeping reader's only after the due time its timer should have
//!   woken it by);
//! - *busy*, the INS thread handling a message: its run delay is another guest task's time; the
//!   time it neither ran nor waited is the host's, unless it blocked (a voluntary context switch:
//!   one of its own channels or locks), which is the loop's.
//!
//! A late step's window runs from its due time to its published state; [`platform_since`] sums
//! what the platform took of it and [`attribute`] names the cause. After the platform took the
//! core away, the loop works off the messages released meanwhile: that backlog is the loop's own
//! work but the platform's doing, and [`backlog_credit`] counts the part of it that, with every
//! release on time and each message taking the CPU time it took, would have been done before the
//! late step was due.

use crate::bench::realtime::SchedStat;
use serde::Serialize;

/// What made a step late.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// The loop: without the time the platform took, the step would still have been late (it ran
    /// longer than its budget, or waited on one of its own threads or a lock).
    Loop,
    /// Another task of the guest had the core while a bench thread was runnable.
    PlatformGuest,
    /// The host had the core: a bench thread was counted as running but its clock did not advance.
    PlatformHost,
}

/// A stretch of the INS core's time and what the platform took of it (ns since the trial started).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Segment {
    /// Start (ns).
    pub start_ns: u64,
    /// End (ns).
    pub end_ns: u64,
    /// Taken by another guest task (ns).
    pub guest_ns: u64,
    /// Taken by the host (ns).
    pub host_ns: u64,
    /// The INS thread's own work in it (ns): its CPU time, or its whole time off the core when it
    /// blocked.
    pub own_ns: u64,
}

/// One reading of a thread's clocks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ThreadReading {
    /// CPU time run (ns).
    pub cpu_ns: u64,
    /// Time runnable but waiting for the core (ns).
    pub wait_ns: u64,
}

/// How the reader waited for the release that ends an idle segment, for [`idle_segment`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReaderWait {
    /// It spun: it never leaves the core of its own accord.
    Spins,
    /// It slept on a timer set before the due time, and sent `overslept_ns` after the due time;
    /// the INS thread, blocked on the channel meanwhile, began `delivery_ns` after the send, having
    /// run and waited runnable `ins_busy_ns` in the segment.
    Sleeps {
        /// Sent time less due time (ns).
        overslept_ns: u64,
        /// The INS thread's start less the sent time (ns).
        delivery_ns: u64,
        /// The INS thread's CPU time and run delay in the segment (ns).
        ins_busy_ns: u64,
    },
}

/// The idle segment `[start_ns, end_ns]` from the reader's readings at its ends. `ins_cpu_ns`: the
/// INS thread's own CPU time in it (it finishes its bookkeeping while the reader waits), which is
/// not another task's; `reader_blocked_ns`: the reader's time blocked on the bench's own channels,
/// not the host's. A spinning reader's time off the core is the host's. A sleeping reader's is its
/// own sleep, except after the due time, when its timer should have woken it: there it is a late
/// wake-up, what cyclictest measures, counted as the host's (the hypervisor delivers the timer).
/// So is the INS thread's start after the send, less all it ran or waited runnable in the
/// segment (the lower bound: a thread woken at a higher priority on its own core starts at once).
pub fn idle_segment(
    (start_ns, end_ns): (u64, u64),
    before: ThreadReading,
    after: ThreadReading,
    ins_cpu_ns: u64,
    reader_blocked_ns: u64,
    reader: ReaderWait,
) -> Segment {
    let wall = end_ns.saturating_sub(start_ns);
    let waited = after.wait_ns.saturating_sub(before.wait_ns);
    let ran = after.cpu_ns.saturating_sub(before.cpu_ns);
    let guest_ns = waited.saturating_sub(ins_cpu_ns).min(wall);
    let off_core = wall
        .saturating_sub(ran + waited + reader_blocked_ns)
        .min(wall - guest_ns);
    let host_ns = match reader {
        ReaderWait::Spins => off_core,
        ReaderWait::Sleeps {
            overslept_ns,
            delivery_ns,
            ins_busy_ns,
        } => (off_core.min(overslept_ns) + delivery_ns.saturating_sub(ins_busy_ns))
            .min(wall - guest_ns),
    };
    Segment {
        start_ns,
        end_ns,
        guest_ns,
        host_ns,
        own_ns: ins_cpu_ns.min(wall),
    }
}

/// Splits an idle segment at the due time of the release that ends it (`due_ns`; the reader sent it
/// at `sent_ns`). The reader spins until the due time and sends at once, so whatever made it send
/// late after the due time was time off the core, the platform's: up to `sent_ns - due_ns` of the
/// segment's share falls after the due time, the rest before (each split between guest and host in
/// proportion). A segment the due time does not cut is returned whole, with an empty second.
pub fn split_at_release(s: Segment, due_ns: u64, sent_ns: u64) -> (Segment, Segment) {
    if due_ns <= s.start_ns || due_ns >= s.end_ns {
        return (s, Segment::default());
    }
    let taken = s.guest_ns + s.host_ns;
    let after = taken
        .min(sent_ns.saturating_sub(due_ns))
        .min(s.end_ns - due_ns);
    let guest_after = if taken == 0 {
        0
    } else {
        (after as u128 * s.guest_ns as u128 / taken as u128) as u64
    };
    // The INS thread's bookkeeping in an idle segment follows its previous step: before the due time.
    let before = Segment {
        start_ns: s.start_ns,
        end_ns: due_ns,
        guest_ns: s.guest_ns - guest_after,
        host_ns: s.host_ns - (after - guest_after),
        own_ns: s.own_ns,
    };
    let after = Segment {
        start_ns: due_ns,
        end_ns: s.end_ns,
        guest_ns: guest_after,
        host_ns: after - guest_after,
        own_ns: 0,
    };
    (before, after)
}

/// The busy segment `[start_ns, end_ns]` from the INS thread's readings at its ends; `blocked`:
/// the thread switched out voluntarily in it, so its time off the core is its own.
pub fn busy_segment(
    (start_ns, end_ns): (u64, u64),
    before: ThreadReading,
    after: ThreadReading,
    blocked: bool,
) -> Segment {
    let wall = end_ns.saturating_sub(start_ns);
    let waited = after.wait_ns.saturating_sub(before.wait_ns).min(wall);
    let ran = after.cpu_ns.saturating_sub(before.cpu_ns);
    let (host_ns, own_ns) = if blocked {
        (0, wall - waited)
    } else {
        (wall.saturating_sub(ran + waited), ran.min(wall))
    };
    Segment {
        start_ns,
        end_ns,
        guest_ns: waited,
        host_ns,
        own_ns,
    }
}

/// Of the loop's own work after `due_ns` on earlier messages (segments newest first, the late
/// step's own segment excluded), the part that, with every release on time, would have been done
/// before `due_ns`: all of it less `owed_ns`, the work the loop would still have owed at `due_ns`
/// on those messages even so. Only segments wholly after `due_ns` count (the lower bound).
pub fn backlog_credit(
    earlier_segments_newest_first: impl IntoIterator<Item = Segment>,
    due_ns: u64,
    owed_ns: u64,
) -> u64 {
    earlier_segments_newest_first
        .into_iter()
        .take_while(|s| s.start_ns >= due_ns)
        .map(|s| s.own_ns)
        .sum::<u64>()
        .saturating_sub(owed_ns)
}

/// What the platform took after `due_ns`, as (guest, host) ns, from segments newest first: it sums
/// them until one ends at or before `due_ns`. Of the segment across `due_ns` it counts only what
/// cannot have fallen before it (the lower bound, so that a loop miss is never excused).
pub fn platform_since(
    segments_newest_first: impl IntoIterator<Item = Segment>,
    due_ns: u64,
) -> (u64, u64) {
    let (mut guest, mut host) = (0u64, 0u64);
    for s in segments_newest_first {
        if s.end_ns <= due_ns {
            break;
        }
        let taken = s.guest_ns + s.host_ns;
        if s.start_ns >= due_ns || taken == 0 {
            guest += s.guest_ns;
            host += s.host_ns;
            if s.start_ns <= due_ns {
                break;
            }
            continue;
        }
        let before = due_ns - s.start_ns;
        let after = taken.saturating_sub(before).min(s.end_ns - due_ns);
        // Split in proportion to the segment's own shares.
        let g = (after as u128 * s.guest_ns as u128 / taken as u128) as u64;
        guest += g;
        host += after - g;
        break;
    }
    (guest, host)
}

/// A late step, for [`attribute`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissSample {
    /// From the step's due time (its sample's release) to its published state (ns).
    pub window_ns: u64,
    /// The step's deadline, the sample period over the speed (ns).
    pub deadline_ns: u64,
    /// Of the window, taken by other guest tasks (ns).
    pub guest_ns: u64,
    /// Of the window, taken by the host (ns).
    pub host_ns: u64,
    /// Of the window, the loop's work on a backlog the platform caused ([`backlog_credit`], ns).
    pub backlog_ns: u64,
}

/// The rule: the loop caused a miss when the window less what the platform took, and less the
/// backlog that taking caused, still exceeds the deadline; otherwise the platform did, the guest
/// or the host by which took more.
pub fn attribute(s: &MissSample) -> Cause {
    if s.window_ns
        .saturating_sub(s.guest_ns + s.host_ns + s.backlog_ns)
        > s.deadline_ns
    {
        Cause::Loop
    } else if s.host_ns >= s.guest_ns {
        Cause::PlatformHost
    } else {
        Cause::PlatformGuest
    }
}

/// One deadline miss, as in the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Miss {
    /// The IMU step's index in the trial.
    pub step: u64,
    /// Its due time, since the trial started (s).
    pub t_s: f64,
    /// Release → published state (µs).
    pub latency_us: f64,
    /// How far past the deadline (µs).
    pub lateness_us: f64,
    /// The step itself, the INS thread receiving the sample → published state (µs).
    pub step_us: f64,
    /// Of the latency, taken by other guest tasks (µs).
    pub guest_us: f64,
    /// Of the latency, taken by the host (µs).
    pub host_us: f64,
    /// Of the latency, the loop working off messages released while the platform had the core,
    /// which it would have handled before this step's due time otherwise (µs).
    pub backlog_us: f64,
    /// The cause.
    pub cause: Cause,
    /// The INS core's steal time in `/proc/stat` over the sampling interval around the miss (ms,
    /// 10 ms resolution; `None` without samples).
    pub proc_steal_ms: Option<f64>,
    /// The INS core's interrupt time (`irq` + `softirq`) in `/proc/stat` over the same interval
    /// (ms, 10 ms resolution): time the kernel may have charged to the loop's clock.
    pub proc_interrupt_ms: Option<f64>,
}

/// The misses of a trial by cause, and each of them.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Misses {
    /// Caused by the loop.
    #[serde(rename = "loop")]
    pub loop_: u64,
    /// Caused by another guest task.
    pub platform_guest: u64,
    /// Caused by the host.
    pub platform_host: u64,
    /// Every miss, in order (up to [`MissRecorder::new`]'s limit).
    pub events: Vec<Miss>,
    /// Misses counted but not listed (over the limit).
    pub unlisted: u64,
    /// Misses counted as `cyclictest` counts late wake-ups: one per stall, the steps released
    /// before the previous miss was published being that stall's (cyclictest skips the periods
    /// that passed while it was late), so the two counts compare.
    pub late_wakeups: u64,
    /// Of [`Misses::late_wakeups`], those whose first miss the platform caused.
    pub platform_late_wakeups: u64,
}

impl Misses {
    /// All misses.
    pub fn total(&self) -> u64 {
        self.loop_ + self.platform_guest + self.platform_host
    }
}

/// The INS thread's record of segments and misses; allocation-free once made.
pub struct MissRecorder {
    ring: Vec<Segment>,
    next: usize,
    len: usize,
    /// When the loop would have been free had every release come on time (ns).
    free_on_time_ns: u64,
    /// When the last late step was published (ns), to count late wake-ups by stall.
    last_miss_end_ns: Option<u64>,
    misses: Misses,
}

/// Segments kept for looking back from a late step: enough for a backlog of some hundred messages
/// after the core was taken away.
const RING: usize = 4096;

impl MissRecorder {
    /// Lists up to `max_listed` misses.
    pub fn new(max_listed: usize) -> Self {
        MissRecorder {
            ring: vec![Segment::default(); RING],
            next: 0,
            len: 0,
            free_on_time_ns: 0,
            last_miss_end_ns: None,
            misses: Misses {
                events: Vec::with_capacity(max_listed),
                ..Misses::default()
            },
        }
    }

    /// Records the next segment of the core's time.
    pub fn push(&mut self, s: Segment) {
        self.ring[self.next] = s;
        self.next = (self.next + 1) % RING;
        self.len = (self.len + 1).min(RING);
    }

    /// A message handled: its due time and the loop's own work on it since the previous one
    /// (ns). Call for every message, after [`MissRecorder::miss`] for a late step.
    pub fn handled(&mut self, due_ns: u64, own_ns: u64) {
        self.free_on_time_ns = self.free_on_time_ns.max(due_ns) + own_ns;
    }

    /// A late step: its index, due time, end (ns since the trial started), deadline and step time
    /// (ns). Call after pushing its busy segment.
    pub fn miss(
        &mut self,
        step: u64,
        due_ns: u64,
        end_ns: u64,
        deadline_ns: u64,
        step_ns: u64,
    ) -> Cause {
        let newest_first = (0..self.len).map(|i| self.ring[(self.next + RING - 1 - i) % RING]);
        let (guest_ns, host_ns) = platform_since(newest_first.clone(), due_ns);
        let owed_ns = self.free_on_time_ns.saturating_sub(due_ns);
        let backlog_ns = backlog_credit(newest_first.skip(1), due_ns, owed_ns);
        let window_ns = end_ns.saturating_sub(due_ns);
        let cause = attribute(&MissSample {
            window_ns,
            deadline_ns,
            guest_ns,
            host_ns,
            backlog_ns,
        });
        let m = &mut self.misses;
        match cause {
            Cause::Loop => m.loop_ += 1,
            Cause::PlatformGuest => m.platform_guest += 1,
            Cause::PlatformHost => m.platform_host += 1,
        }
        if self.last_miss_end_ns.is_none_or(|e| due_ns >= e) {
            m.late_wakeups += 1;
            if cause != Cause::Loop {
                m.platform_late_wakeups += 1;
            }
        }
        self.last_miss_end_ns = Some(end_ns);
        if m.events.len() < m.events.capacity() {
            m.events.push(Miss {
                step,
                t_s: due_ns as f64 * 1e-9,
                latency_us: window_ns as f64 * 1e-3,
                lateness_us: window_ns.saturating_sub(deadline_ns) as f64 * 1e-3,
                step_us: step_ns as f64 * 1e-3,
                guest_us: guest_ns as f64 * 1e-3,
                host_us: host_ns as f64 * 1e-3,
                backlog_us: backlog_ns as f64 * 1e-3,
                cause,
                proc_steal_ms: None,
                proc_interrupt_ms: None,
            });
        } else {
            m.unlisted += 1;
        }
        cause
    }

    /// The misses.
    pub fn finish(self) -> Misses {
        self.misses
    }
}

/// A thread's clocks, readable from any thread: its CPU clock and its scheduler statistics.
pub struct ThreadProbe {
    stat: SchedStat,
    clock: libc::clockid_t,
}

impl ThreadProbe {
    /// The calling thread's (`None` where the kernel has no scheduler statistics).
    pub fn of_current() -> Option<Self> {
        let stat = SchedStat::open()?;
        let mut clock: libc::clockid_t = 0;
        // SAFETY: pthread_self is the calling thread; the clock id is written into our variable.
        if unsafe { libc::pthread_getcpuclockid(libc::pthread_self(), &mut clock) } != 0 {
            return None;
        }
        Some(ThreadProbe { stat, clock })
    }

    /// Reads the thread's clocks now (no allocation).
    pub fn read(&self) -> Option<ThreadReading> {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes into the timespec we own; the clock id is a thread's CPU
        // clock, valid while the thread lives (the bench joins its threads after the run).
        if unsafe { libc::clock_gettime(self.clock, &mut ts) } != 0 {
            return None;
        }
        let s = self.stat.read()?;
        Some(ThreadReading {
            cpu_ns: ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64,
            wait_ns: s.wait_ns,
        })
    }
}

/// The steal time of `cpu` in the text of `/proc/stat` (ns), from its `cpuN` line's eighth field
/// (in clock ticks of `tick_ns`).
pub fn proc_stat_steal_ns(text: &str, cpu: usize, tick_ns: u64) -> Option<u64> {
    proc_stat_fields_ns(text, cpu, tick_ns, &[8])
}

/// The interrupt time of `cpu` in the text of `/proc/stat` (ns): its `irq` and `softirq` fields.
/// Without `CONFIG_IRQ_TIME_ACCOUNTING` the kernel charges this time to the thread it interrupted,
/// so it shows in the thread's clock as though the thread ran.
pub fn proc_stat_interrupt_ns(text: &str, cpu: usize, tick_ns: u64) -> Option<u64> {
    proc_stat_fields_ns(text, cpu, tick_ns, &[6, 7])
}

fn proc_stat_fields_ns(text: &str, cpu: usize, tick_ns: u64, fields: &[usize]) -> Option<u64> {
    let name = format!("cpu{cpu}");
    let line = text
        .lines()
        .find(|l| l.split_ascii_whitespace().next() == Some(name.as_str()))?;
    let mut sum = 0u64;
    for &f in fields {
        sum += line.split_ascii_whitespace().nth(f)?.parse::<u64>().ok()?;
    }
    Some(sum * tick_ns)
}

/// The length of a clock tick of `/proc/stat` (ns).
pub fn clock_tick_ns() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        1_000_000_000 / hz as u64
    } else {
        10_000_000
    }
}

/// A `/proc/stat` sample of one CPU: ns since the start, its steal and its interrupt time (ns).
pub type ProcSample = (u64, u64, u64);

/// Samples the steal and interrupt time of `cpu` from `/proc/stat` every `period` until `stop`.
/// Empty where the file cannot be read.
pub fn sample_steal(
    cpu: usize,
    start: std::time::Instant,
    period: std::time::Duration,
    capacity: usize,
    stop: &std::sync::atomic::AtomicBool,
) -> Vec<ProcSample> {
    let tick = clock_tick_ns();
    let read = || {
        let t = std::fs::read_to_string("/proc/stat").ok()?;
        Some((
            start.elapsed().as_nanos() as u64,
            proc_stat_steal_ns(&t, cpu, tick)?,
            proc_stat_interrupt_ns(&t, cpu, tick).unwrap_or(0),
        ))
    };
    let mut out = Vec::with_capacity(capacity);
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let Some(s) = read() else {
            break;
        };
        out.push(s);
        std::thread::sleep(period);
    }
    out.extend(read());
    out
}

/// The steal and the interrupt time over the smallest sampled interval that holds
/// `[from_ns, to_ns]` (ns), or `None`.
pub fn steal_over(samples: &[ProcSample], from_ns: u64, to_ns: u64) -> Option<(u64, u64)> {
    let a = samples.iter().rev().find(|s| s.0 <= from_ns)?;
    let b = samples.iter().find(|s| s.0 >= to_ns)?;
    Some((b.1.saturating_sub(a.1), b.2.saturating_sub(a.2)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn seg(start_ms: u64, end_ms: u64, guest_ms: u64, host_ms: u64) -> Segment {
        Segment {
            start_ns: start_ms * MS,
            end_ns: end_ms * MS,
            guest_ns: guest_ms * MS,
            host_ns: host_ms * MS,
            own_ns: 0,
        }
    }

    fn sample(window_ms: u64, guest_ms: u64, host_ms: u64) -> MissSample {
        MissSample {
            window_ns: window_ms * MS,
            deadline_ns: 5 * MS,
            guest_ns: guest_ms * MS,
            host_ns: host_ms * MS,
            backlog_ns: 0,
        }
    }

    #[test]
    fn a_long_step_with_nothing_taken_is_the_loops() {
        assert_eq!(attribute(&sample(7, 0, 0)), Cause::Loop);
        // The platform took 1 ms, but 6 ms of the window were still the bench's.
        assert_eq!(attribute(&sample(12, 1, 5)), Cause::Loop);
    }

    #[test]
    fn a_miss_the_platform_explains_is_the_platforms_by_the_larger_share() {
        assert_eq!(attribute(&sample(14, 0, 13)), Cause::PlatformHost);
        assert_eq!(attribute(&sample(9, 8, 0)), Cause::PlatformGuest);
        assert_eq!(attribute(&sample(9, 3, 2)), Cause::PlatformGuest);
        // Exactly the deadline left is not late by itself.
        assert_eq!(attribute(&sample(10, 0, 5)), Cause::PlatformHost);
    }

    #[test]
    fn segments_before_the_due_time_do_not_count() {
        // Newest first: busy [20, 21] took nothing; idle [10, 20] lost 9 ms to the host; a busy
        // segment before the due time (8 ms) lost 1 ms to a guest task.
        let segs = [seg(20, 21, 0, 0), seg(10, 20, 0, 9), seg(7, 10, 1, 0)];
        // Due at 8: the idle segment, after it, counts whole; of the one across it, its 1 ms
        // may have fallen in the 1 ms before 8, and counts for nothing.
        assert_eq!(platform_since(segs, 8 * MS), (0, 9 * MS));
        // Due at 15: of the idle segment's 9 ms, 5 may have fallen before 15: 4 count.
        assert_eq!(platform_since(segs, 15 * MS), (0, 4 * MS));
        // Due at 21: nothing after it.
        assert_eq!(platform_since(segs, 21 * MS), (0, 0));
    }

    #[test]
    fn a_straddling_segment_splits_its_share_in_proportion() {
        // 6 ms taken in [0, 10] (3 guest, 3 host), due at 4: at least 2 ms after it.
        let (g, h) = platform_since([seg(0, 10, 3, 3)], 4 * MS);
        assert_eq!((g, h), (MS, MS));
    }

    #[test]
    fn an_idle_segment_splits_at_the_due_time_by_the_reader_s_lateness() {
        // 8 ms taken by the host in [0, 10]; due at 4, sent at 9: 5 ms of it after the due time.
        let (b, a) = split_at_release(seg(0, 10, 0, 8), 4 * MS, 9 * MS);
        assert_eq!((b, a), (seg(0, 4, 0, 3), seg(4, 10, 0, 5)));
        // Sent on time: none of it after.
        let (_, a) = split_at_release(seg(0, 10, 2, 2), 4 * MS, 4 * MS);
        assert_eq!((a.guest_ns, a.host_ns), (0, 0));
        // Sent late, but only 1 ms was taken: that 1 ms at most (a guest task's).
        let (_, a) = split_at_release(seg(0, 10, 1, 0), 4 * MS, 9 * MS);
        assert_eq!((a.guest_ns, a.host_ns), (MS, 0));
        // A due time outside the segment leaves it whole.
        assert_eq!(
            split_at_release(seg(0, 10, 1, 0), 12 * MS, 13 * MS).0,
            seg(0, 10, 1, 0)
        );
        // Either way the split keeps the segment's share.
        let (b, a) = split_at_release(seg(0, 10, 3, 4), 2 * MS, 7 * MS);
        assert_eq!(
            (b.guest_ns + a.guest_ns, b.host_ns + a.host_ns),
            (3 * MS, 4 * MS)
        );
    }

    #[test]
    fn segments_from_readings() {
        let r = |cpu_ms: u64, wait_ms: u64| ThreadReading {
            cpu_ns: cpu_ms * MS,
            wait_ns: wait_ms * MS,
        };
        // The reader over 10 ms ran 3, waited 2 (of which 1 for the INS thread): 1 guest, 5 host.
        let spins = ReaderWait::Spins;
        let s = idle_segment((0, 10 * MS), r(0, 0), r(3, 2), MS, 0, spins);
        assert_eq!((s.guest_ns, s.host_ns), (MS, 5 * MS));
        // Of those 5 ms, 2 blocked on the bench's own queue are not the host's.
        let s = idle_segment((0, 10 * MS), r(0, 0), r(3, 2), MS, 2 * MS, spins);
        assert_eq!((s.guest_ns, s.host_ns), (MS, 3 * MS));
        // A sleeping reader's time off the core is its sleep, but for the wake-up after the
        // due time: on time, nothing is the host's; 2 ms late, those 2 ms are.
        let sleeps = |overslept_ms: u64, delivery_ms: u64| ReaderWait::Sleeps {
            overslept_ns: overslept_ms * MS,
            delivery_ns: delivery_ms * MS,
            ins_busy_ns: MS,
        };
        let s = idle_segment((0, 10 * MS), r(0, 0), r(3, 2), MS, 0, sleeps(0, 0));
        assert_eq!((s.guest_ns, s.host_ns), (MS, 0));
        let s = idle_segment((0, 10 * MS), r(0, 0), r(3, 2), MS, 0, sleeps(2, 0));
        assert_eq!((s.guest_ns, s.host_ns), (MS, 2 * MS));
        // Sent on time, but the INS thread started 4 ms later, of which it ran or waited 1.
        let s = idle_segment((0, 10 * MS), r(0, 0), r(3, 2), MS, 0, sleeps(0, 4));
        assert_eq!((s.guest_ns, s.host_ns), (MS, 3 * MS));
        // The INS thread over 10 ms ran 1, waited 4: 4 guest, 5 host; blocked: 4 guest, 0 host.
        let s = busy_segment((0, 10 * MS), r(0, 0), r(1, 4), false);
        assert_eq!((s.guest_ns, s.host_ns), (4 * MS, 5 * MS));
        let s = busy_segment((0, 10 * MS), r(0, 0), r(1, 4), true);
        assert_eq!((s.guest_ns, s.host_ns), (4 * MS, 0));
    }

    #[test]
    fn the_recorder_counts_and_lists_each_cause() {
        let mut rec = MissRecorder::new(2);
        // Step 0 due at 0: an idle segment of 12 ms lost to the host, then a 0.1 ms step.
        rec.push(seg(0, 12, 0, 12));
        rec.push(Segment {
            start_ns: 12 * MS,
            end_ns: 12 * MS + 100_000,
            ..Segment::default()
        });
        assert_eq!(
            rec.miss(0, 0, 12 * MS + 100_000, 5 * MS, 100_000),
            Cause::PlatformHost
        );
        // Step 1 due at 20: a 7 ms step with nothing taken.
        rec.push(seg(20, 27, 0, 0));
        assert_eq!(rec.miss(1, 20 * MS, 27 * MS, 5 * MS, 7 * MS), Cause::Loop);
        // Step 2 due at 30: a guest task took 6 ms of a 7 ms step; over the listing limit.
        rec.push(seg(30, 37, 6, 0));
        assert_eq!(
            rec.miss(2, 30 * MS, 37 * MS, 5 * MS, 7 * MS),
            Cause::PlatformGuest
        );
        let m = rec.finish();
        assert_eq!((m.loop_, m.platform_guest, m.platform_host), (1, 1, 1));
        assert_eq!(m.events.len(), 2);
        assert_eq!(m.unlisted, 1);
        assert_eq!(m.events[0].cause, Cause::PlatformHost);
        assert!((m.events[0].lateness_us - 7100.0).abs() < 1e-6);
        assert!((m.events[1].step_us - 7000.0).abs() < 1e-6);
    }

    #[test]
    fn the_backlog_after_a_stall_is_credited_less_what_was_owed_anyway() {
        let busy = |start_ms: u64, own_ms: u64| Segment {
            start_ns: start_ms * MS,
            end_ns: (start_ms + own_ms) * MS,
            own_ns: own_ms * MS,
            ..Segment::default()
        };
        // Newest first; due at 10: the two segments after it count, the one before does not.
        let segs = [busy(14, 1), busy(12, 2), busy(9, 1)];
        assert_eq!(backlog_credit(segs, 10 * MS, 0), 3 * MS);
        // The loop would have owed 1 ms of that at the due time anyway.
        assert_eq!(backlog_credit(segs, 10 * MS, MS), 2 * MS);
        assert_eq!(backlog_credit(segs, 10 * MS, 5 * MS), 0);
    }

    /// Feeds the recorder as the INS thread does: a step due every `period_ms`, starting at the
    /// later of its due time and the previous end, taking `own_ms`; the core taken by the host
    /// for `stall_ms` from 0. Returns the causes of the late steps, and the recorder's totals.
    fn run(period_us: u64, own_us: u64, stall_us: u64, steps: u64) -> (Vec<Cause>, Misses) {
        const US: u64 = 1_000;
        let mut rec = MissRecorder::new(64);
        let (mut end, mut causes) = (0u64, Vec::new());
        for k in 0..steps {
            let due = k * period_us * US;
            let start = due.max(end).max(stall_us * US);
            if start > end {
                // Idle until the release is handled: what falls in the stall is the host's.
                let host = (stall_us * US).min(start).saturating_sub(end);
                rec.push(Segment {
                    start_ns: end,
                    end_ns: start,
                    host_ns: host,
                    ..Segment::default()
                });
            }
            end = start + own_us * US;
            rec.push(Segment {
                start_ns: start,
                end_ns: end,
                own_ns: own_us * US,
                ..Segment::default()
            });
            if end - due > period_us * US {
                causes.push(rec.miss(k, due, end, period_us * US, own_us * US));
            }
            rec.handled(due, own_us * US);
        }
        (causes, rec.finish())
    }

    #[test]
    fn a_backlog_the_platform_caused_is_the_platforms_and_an_overload_is_the_loops() {
        // 4×: 1250 µs period, 300 µs steps, the host takes 10 ms. Eight releases wait; working
        // them off makes the later ones late by the loop's own time, which without the stall
        // would have come at each one's due time.
        let (causes, _) = run(1250, 300, 10_000, 40);
        assert!(causes.len() >= 8, "{causes:?}");
        assert!(
            causes.iter().all(|&c| c == Cause::PlatformHost),
            "{causes:?}"
        );
        // Steps longer than the period: late with the platform taking nothing, the loop's.
        let (causes, _) = run(1250, 1400, 0, 40);
        assert!(!causes.is_empty());
        assert!(causes.iter().all(|&c| c == Cause::Loop), "{causes:?}");
        // Both: after the stall, an overload still makes the loop's own misses.
        let (causes, _) = run(1250, 1300, 10_000, 60);
        assert_eq!(causes.last(), Some(&Cause::Loop));
    }

    #[test]
    fn one_stall_is_one_late_wakeup_as_cyclictest_counts_it() {
        // A 10 ms stall at 4× makes eight or more steps late, which cyclictest, skipping the
        // periods that passed while it slept, would count once.
        let (causes, m) = run(1250, 300, 10_000, 40);
        assert!(causes.len() >= 8, "{causes:?}");
        assert_eq!((m.late_wakeups, m.platform_late_wakeups), (1, 1));
        // Steps longer than the period chain into one overrun, as cyclictest's would.
        let (causes, m) = run(1250, 1400, 0, 40);
        assert_eq!(m.late_wakeups, 1, "{causes:?}");
        assert_eq!(m.platform_late_wakeups, 0);
    }

    #[test]
    fn stalls_apart_are_late_wakeups_apart() {
        let mut rec = MissRecorder::new(8);
        // Two 12 ms host stalls 100 ms apart, each followed by a 0.1 ms step.
        for (k, t) in [0u64, 100].into_iter().enumerate() {
            rec.push(seg(t, t + 12, 0, 12));
            rec.push(Segment {
                start_ns: (t + 12) * MS,
                end_ns: (t + 12) * MS + 100_000,
                ..Segment::default()
            });
            rec.miss(k as u64, t * MS, (t + 12) * MS + 100_000, 5 * MS, 100_000);
        }
        let m = rec.finish();
        assert_eq!(
            (m.platform_host, m.late_wakeups, m.platform_late_wakeups),
            (2, 2, 2)
        );
    }

    #[test]
    fn proc_stat_steal_is_the_eighth_field_of_the_cpu_line() {
        let text =
            "cpu  1 2 3 4 5 6 7 99 0 0\ncpu0 10 0 0 0 0 0 0 42 0 0\ncpu1 1 0 0 0 0 0 0 7 0 0\n";
        assert_eq!(proc_stat_steal_ns(text, 0, 10 * MS), Some(420 * MS));
        assert_eq!(proc_stat_steal_ns(text, 1, 10 * MS), Some(70 * MS));
        assert_eq!(proc_stat_steal_ns(text, 2, 10 * MS), None);
        assert_eq!(proc_stat_steal_ns("cpu0 1 2", 0, 1), None);
        assert_eq!(proc_stat_interrupt_ns(text, 0, 10 * MS), Some(0));
        let text = "cpu0 10 0 0 0 0 3 4 42 0 0\n";
        assert_eq!(proc_stat_interrupt_ns(text, 0, 10 * MS), Some(70 * MS));
    }

    #[test]
    fn steal_over_takes_the_interval_around_the_window() {
        let s = [(0, 0, 0), (50, 10, 1), (100, 30, 1), (150, 30, 5)];
        assert_eq!(steal_over(&s, 60, 90), Some((20, 0)));
        assert_eq!(steal_over(&s, 40, 120), Some((30, 5)));
        assert_eq!(steal_over(&s, 60, 200), None);
    }
}
