//! The ATCC's time base (docs/autopilot-integration.md, "Time base").
//!
//! Each companion's mission clock is its own (process time, or the array frames'
//! time in SITL): a follower that reads its leader's stamps on its own clock
//! extrapolates the leader by however far apart the two processes started. So an
//! ATCC is stamped in UNIX time when the autopilot gives it — SYSTEM_TIME's
//! `time_unix_usec` (ArduPilot's RTC, from GPS; 0 until it has one) against its
//! `time_boot_ms` — at the instant of the position it carries (GLOBAL_POSITION_INT's
//! `time_boot_ms`), with ATCC flag bit 6 set. A receiver that has UNIX time too
//! reads the stamp on its own mission clock exactly; otherwise (no GPS time on either
//! side, or an older sender stamping its mission clock) it estimates each sender's
//! offset as the least (receive − stamp) over the last [`SENDER_WINDOW_S`], which
//! folds the fastest radio delivery into the offset.

use std::collections::{HashMap, VecDeque};

use mavlink::dialects::ardupilotmega::SYSTEM_TIME_DATA;

/// Window of the per-sender offset estimate, s.
pub const SENDER_WINDOW_S: f64 = 10.0;
/// A UNIX − mission offset that moves by more than this is a clock step (taken at
/// once); smaller moves are smoothed, s.
const STEP_S: f64 = 0.5;
/// Smoothing of the UNIX − mission offset per own position sample.
const SMOOTHING: f64 = 0.05;
/// 2001-09-09 in ms: a SYSTEM_TIME below it is not UNIX time.
const UNIX_MIN_MS: u64 = 1_000_000_000_000;

/// How a leader's stamp was put on the own clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockSource {
    /// Both on UNIX time from their autopilots.
    Unix,
    /// The sender's offset estimated from its ATCCs' arrival times.
    Estimated,
}

#[derive(Debug, Clone, Default)]
struct SenderOffset {
    /// (receive time, receive − stamp), own mission clock, s.
    deltas: VecDeque<(f64, f64)>,
}

impl SenderOffset {
    fn push(&mut self, recv_s: f64, delta_s: f64) -> f64 {
        while self
            .deltas
            .front()
            .is_some_and(|(t, _)| recv_s - t > SENDER_WINDOW_S || *t > recv_s)
        {
            self.deltas.pop_front();
        }
        self.deltas.push_back((recv_s, delta_s));
        self.deltas
            .iter()
            .map(|(_, d)| *d)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The own UNIX time mapping and the other senders' clock offsets.
#[derive(Debug, Clone, Default)]
pub struct TimeBase {
    /// UNIX time − autopilot boot time, s (from SYSTEM_TIME).
    boot_to_unix_s: Option<f64>,
    /// UNIX time − own mission time, s (own positions on both clocks).
    unix_minus_mission_s: Option<f64>,
    /// Per (sender, UNIX stamps?): the two kinds never share an estimate.
    senders: HashMap<(u8, bool), SenderOffset>,
}

impl TimeBase {
    /// The autopilot's SYSTEM_TIME (ignored while it has no UNIX time).
    pub fn on_system_time(&mut self, st: &SYSTEM_TIME_DATA) {
        if st.time_unix_usec / 1000 < UNIX_MIN_MS {
            return;
        }
        self.boot_to_unix_s =
            Some(st.time_unix_usec as f64 * 1e-6 - f64::from(st.time_boot_ms) * 1e-3);
    }

    /// An own position stamped `time_boot_ms` by the autopilot, taken in at mission
    /// time `now_s`.
    pub fn on_own_position(&mut self, time_boot_ms: u32, now_s: f64) {
        let Some(b) = self.boot_to_unix_s else { return };
        let sample = f64::from(time_boot_ms) * 1e-3 + b - now_s;
        self.unix_minus_mission_s = Some(match self.unix_minus_mission_s {
            Some(o) if (sample - o).abs() <= STEP_S => o + SMOOTHING * (sample - o),
            _ => sample,
        });
    }

    /// Whether ATCCs go out in UNIX time.
    pub fn has_unix(&self) -> bool {
        self.unix_minus_mission_s.is_some()
    }

    /// The stamp of an ATCC carrying the own position sampled at `time_boot_ms`
    /// (autopilot) and taken in at mission time `taken_s`: (ms, UNIX?).
    pub fn stamp_ms(&self, time_boot_ms: u32, taken_s: f64) -> (u64, bool) {
        match (self.boot_to_unix_s, self.unix_minus_mission_s) {
            (Some(b), Some(_)) => (
                ((f64::from(time_boot_ms) * 1e-3 + b) * 1e3).round() as u64,
                true,
            ),
            _ => ((taken_s.max(0.0) * 1e3).round() as u64, false),
        }
    }

    /// A sender's stamp (ms; UNIX when `unix`) received at own mission time
    /// `recv_s`, as own mission time.
    pub fn sender_time_s(
        &mut self,
        sysid: u8,
        stamp_ms: u64,
        unix: bool,
        recv_s: f64,
    ) -> (f64, ClockSource) {
        let stamp_s = stamp_ms as f64 * 1e-3;
        let est = self.senders.entry((sysid, unix)).or_default();
        let offset = est.push(recv_s, recv_s - stamp_s);
        match self.unix_minus_mission_s {
            Some(o) if unix => (stamp_s - o, ClockSource::Unix),
            _ => (stamp_s + offset, ClockSource::Estimated),
        }
    }

    /// The link to the autopilot dropped (it may have rebooted: a new boot time).
    pub fn on_disconnect(&mut self) {
        self.boot_to_unix_s = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const UNIX0_S: f64 = 1_765_000_000.0;

    fn st(unix_s: f64, boot_ms: u32) -> SYSTEM_TIME_DATA {
        SYSTEM_TIME_DATA {
            time_unix_usec: (unix_s * 1e6) as u64,
            time_boot_ms: boot_ms,
        }
    }

    /// Two companions started 3 s apart (mission clocks 3 s apart), their
    /// autopilots booted 2 s apart, GPS time on both: the leader's stamp of a
    /// position sampled at true time T reads as T on the follower's clock.
    #[test]
    fn unix_stamps_put_the_leader_on_the_followers_clock_however_they_started() {
        // True time τ; leader mission = τ, follower mission = τ − 3; leader boot
        // at τ = −10, follower boot at τ = −12; UNIX = UNIX0 + τ.
        let mut leader = TimeBase::default();
        let mut follower = TimeBase::default();
        for k in 0..100 {
            let tau = k as f64 * 0.02;
            leader.on_system_time(&st(UNIX0_S + tau, ((tau + 10.0) * 1e3) as u32));
            follower.on_system_time(&st(UNIX0_S + tau, ((tau + 12.0) * 1e3) as u32));
            // Positions taken in 10 ms after they were sampled.
            leader.on_own_position(((tau + 10.0) * 1e3).round() as u32, tau + 0.01);
            follower.on_own_position(((tau + 12.0) * 1e3).round() as u32, tau - 3.0 + 0.01);
        }
        // The leader's position sampled at τ = 2.0, sent, heard 80 ms later.
        let (ms, unix) = leader.stamp_ms(12_000, 2.01);
        assert!(unix);
        let (t, src) = follower.sender_time_s(1, ms, unix, 2.08 - 3.0);
        assert_eq!(src, ClockSource::Unix);
        // On the follower's clock the sample time τ = 2.0 is −1.0 (+ the 10 ms
        // intake delay both sides share).
        assert!((t - (-1.0 + 0.01)).abs() < 2e-3, "{t}");
        // Read the old way (the stamp as own mission time) the leader would be
        // 3 s older than it is.
        let (old_ms, _) = TimeBase::default().stamp_ms(12_000, 2.01);
        let naive_age = (2.08 - 3.0) - old_ms as f64 * 1e-3;
        assert!((naive_age - (-2.93)).abs() < 1e-6, "{naive_age}");
    }

    #[test]
    fn without_unix_time_each_senders_offset_is_estimated_from_arrivals() {
        let mut f = TimeBase::default();
        assert!(!f.has_unix());
        // A sender 3 s ahead of us, latencies 30..=80 ms, at 10 Hz.
        let mut last = (0.0, ClockSource::Unix);
        for k in 0..50 {
            let sent = 100.0 + k as f64 * 0.1;
            let lat = 0.03 + 0.05 * ((k * 7 % 11) as f64 / 10.0);
            let recv = sent - 3.0 + lat;
            last = f.sender_time_s(4, (sent * 1e3) as u64, false, recv);
        }
        let sent = 100.0 + 49.0 * 0.1;
        assert_eq!(last.1, ClockSource::Estimated);
        // On our clock the stamp is sent − 3 s plus the fastest latency (30 ms).
        assert!((last.0 - (sent - 3.0 + 0.03)).abs() < 1e-6, "{}", last.0);
        // A UNIX stamp with no own UNIX time is estimated the same way.
        let (_, src) = f.sender_time_s(5, 1_765_000_000_000, true, 10.0);
        assert_eq!(src, ClockSource::Estimated);
        // SYSTEM_TIME without GPS time (0) is not UNIX time.
        f.on_system_time(&SYSTEM_TIME_DATA {
            time_unix_usec: 0,
            time_boot_ms: 5000,
        });
        f.on_own_position(5000, 10.0);
        assert!(!f.has_unix());
    }
}
