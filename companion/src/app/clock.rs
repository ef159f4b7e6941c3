//! The mission clock (v4 contracts): while array frames are flowing (one arrived in
//! the last second of wall time) time is the latest frame's time, so a lockstep run
//! is driven by simulated time and repeats exactly; otherwise it runs on the wall
//! clock from where the frames left it. It never goes backwards.

use std::time::{Duration, Instant};

/// How long after the last array frame the clock keeps to frame time, wall.
pub const FRAMES_FLOWING_WINDOW: Duration = Duration::from_secs(1);

/// Mission time in seconds.
#[derive(Debug, Clone)]
pub struct MissionClock {
    start: Instant,
    /// (frame time s, wall instant it arrived) of the latest frame.
    last_frame: Option<(f64, Instant)>,
    /// Wall-clock time minus mission time when running on the wall clock, s.
    wall_offset_s: f64,
    last_s: f64,
}

impl MissionClock {
    /// A clock at 0 s now.
    pub fn new(now: Instant) -> Self {
        Self {
            start: now,
            last_frame: None,
            wall_offset_s: 0.0,
            last_s: 0.0,
        }
    }

    /// An array frame of time `frame_s` arrived at `wall`.
    pub fn on_frame(&mut self, frame_s: f64, wall: Instant) {
        if frame_s.is_finite() {
            self.last_frame = Some((frame_s, wall));
        }
    }

    /// Whether frames are flowing at `wall`.
    pub fn frames_flowing(&self, wall: Instant) -> bool {
        self.last_frame
            .is_some_and(|(_, at)| wall.saturating_duration_since(at) < FRAMES_FLOWING_WINDOW)
    }

    /// Mission time at `wall`, s (monotonic).
    pub fn now_s(&mut self, wall: Instant) -> f64 {
        let wall_s = wall.saturating_duration_since(self.start).as_secs_f64();
        let t = match self.last_frame {
            Some((frame_s, at)) if wall.saturating_duration_since(at) < FRAMES_FLOWING_WINDOW => {
                // Keep the wall-clock mapping continuous for when frames stop.
                self.wall_offset_s = wall_s - frame_s;
                frame_s
            }
            _ => wall_s - self.wall_offset_s,
        };
        self.last_s = self.last_s.max(t);
        self.last_s
    }

    /// The last time returned.
    pub fn last_s(&self) -> f64 {
        self.last_s
    }
}

/// A periodic job on the mission clock: due every `period_s`, keeping the average
/// rate when the clock advances in steps (frame time moves 20 ms at a time).
#[derive(Debug, Clone, Copy)]
pub struct Every {
    period_s: f64,
    next_s: Option<f64>,
}

impl Every {
    /// Every `period_s` seconds, first at the first poll.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            next_s: None,
        }
    }

    /// At `rate_hz` (clamped to 0.01 ..= 1000 Hz).
    pub fn hz(rate_hz: f64) -> Self {
        Self::new(1.0 / rate_hz.clamp(0.01, 1000.0))
    }

    /// Change the period; the next due time follows at once.
    pub fn set_hz(&mut self, rate_hz: f64) {
        let p = 1.0 / rate_hz.clamp(0.01, 1000.0);
        if let Some(n) = self.next_s.as_mut() {
            *n = *n - self.period_s + p;
        }
        self.period_s = p;
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// True when due at `now_s` (and schedules the next time).
    pub fn due(&mut self, now_s: f64) -> bool {
        match self.next_s {
            None => {
                self.next_s = Some(now_s + self.period_s);
                true
            }
            Some(n) if now_s + 1e-9 >= n => {
                // Fell behind by more than a period (a pause): restart from now.
                let next = n + self.period_s;
                self.next_s = Some(if next <= now_s {
                    now_s + self.period_s
                } else {
                    next
                });
                true
            }
            Some(_) => false,
        }
    }

    /// Forget the schedule: due at the next poll.
    pub fn reset(&mut self) {
        self.next_s = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_time_rules_while_frames_flow_then_wall_clock_continues() {
        let t0 = Instant::now();
        let mut c = MissionClock::new(t0);
        assert_eq!(c.now_s(t0), 0.0);
        // Frames at simulated 100 s arriving 0.1 s into the run.
        let w1 = t0 + Duration::from_millis(100);
        c.on_frame(100.0, w1);
        assert!(c.frames_flowing(w1));
        assert_eq!(c.now_s(w1 + Duration::from_millis(500)), 100.0);
        // Frames stop: 2 s later the wall clock runs on from 100 s.
        let w2 = w1 + Duration::from_millis(2500);
        assert!(!c.frames_flowing(w2));
        let t = c.now_s(w2);
        assert!((t - 102.0).abs() < 1e-6, "{t}");
        // A frame from an earlier time (a restarted simulator) never turns it back.
        c.on_frame(5.0, w2);
        assert!(c.now_s(w2) >= t);
    }

    #[test]
    fn every_keeps_20_hz_on_a_50_hz_frame_clock() {
        let mut e = Every::hz(20.0);
        let n = (0..500).filter(|&i| e.due(i as f64 * 0.02)).count();
        // 10 s of frames: 200 setpoints (±1 at the ends).
        assert!((199..=201).contains(&n), "{n}");
    }

    #[test]
    fn every_restarts_after_a_pause() {
        let mut e = Every::hz(1.0);
        assert!(e.due(0.0));
        assert!(!e.due(0.5));
        assert!(e.due(10.0));
        // Not a burst of nine catch-up calls.
        assert!(!e.due(10.5));
        assert!(e.due(11.0));
    }
}
