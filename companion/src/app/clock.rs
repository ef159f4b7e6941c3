//! The mission clock (v4 contracts): while array frames are flowing (one arrived in
//! the last second of wall time) time is the latest frame's time, so a lockstep run
//! is driven by simulated time and repeats exactly; otherwise it runs on the wall
//! clock from where the frames left it. It never goes backwards.
//!
//! Lockstep: once a lockstep frame has arrived, frame time rules until the RF
//! connection ends, however long the simulator takes to send the next frame (it
//! may be waiting for another vehicle, or be slowed by a loaded machine); wall
//! time would put this companion's periodic messages at steps that depend on
//! timing. A companion with an RF front-end also holds its clock at 0 from its
//! start until the first frame arrives (at most `--rf-first-frame-wait`, 5 s by
//! default; `sitl-bridge run` gives its companions as long as it gives them all to
//! connect), so a lockstep run starts from the same state whenever its processes
//! happened to start.
//!
//! Frame time comes from outside, so it is checked before it moves anything
//! (issue 12 §2). Each RF connection's frame times are mapped onto mission time by
//! an offset fixed at its first frame: none when that frame is at most
//! [`MAX_FRAME_SKEW_S`] ahead of the mission clock (a lockstep simulator, whose time
//! the clock takes exactly), otherwise the offset that makes the mapping continuous
//! (a receiver counting from its own boot, or a restarted simulator). After that a
//! frame is refused — and the clock left alone — when its mapped time is more than
//! [`MAX_FRAME_SKEW_S`] off the local monotonic clock's continuation of the last
//! accepted frame (free-running frames come at wall-clock pace), or, in lockstep
//! (simulated time may run faster or slower than the wall), more than
//! [`MAX_LOCKSTEP_STEP_S`] ahead of or [`MAX_FRAME_SKEW_S`] behind the last
//! accepted frame. Two consecutive refused frames that agree with each other
//! re-anchor the mapping (the receiver's clock stepped), so one bad stamp costs one
//! frame and a clock step two, and the mission clock never jumps.

use std::time::{Duration, Instant};

/// How long after the last array frame the clock keeps to frame time, wall.
pub const FRAMES_FLOWING_WINDOW: Duration = Duration::from_secs(1);
/// How far a frame's time may be off where the local monotonic clock says it
/// should be, s.
pub const MAX_FRAME_SKEW_S: f64 = 2.0;
/// How far one lockstep frame may move frame time past the last accepted one, s
/// (a frame period is 1/frame_hz; the SITL bridge sends 50 frames/s).
pub const MAX_LOCKSTEP_STEP_S: f64 = 60.0;

/// A frame whose time was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "array frame time {frame_s:.6} s refused: expected about {expected_s:.3} s on this link (± {MAX_FRAME_SKEW_S} s{})",
    if *lockstep { ", lockstep: up to 60 s ahead" } else { "" }
)]
pub struct FrameTimeRefused {
    /// The frame's own time, s.
    pub frame_s: f64,
    /// Where it should have been, on the frame's clock, s.
    pub expected_s: f64,
    pub lockstep: bool,
}

/// How one RF connection's frame times map onto mission time.
#[derive(Debug, Clone, Copy)]
struct Anchor {
    /// Frame time − mission time, s.
    offset_s: f64,
    /// (frame time s, wall instant) of the last accepted frame.
    last: (f64, Instant),
}

/// Mission time in seconds.
#[derive(Debug, Clone)]
pub struct MissionClock {
    start: Instant,
    /// (frame time s, wall instant it arrived) of the latest frame.
    last_frame: Option<(f64, Instant)>,
    /// Wall-clock time minus mission time when running on the wall clock, s.
    wall_offset_s: f64,
    last_s: f64,
    /// The latest frame was a lockstep frame: frame time rules until
    /// [`MissionClock::on_frames_lost`].
    lockstep: bool,
    /// Held at 0 until the first frame or this wall instant.
    hold_until: Option<Instant>,
    /// The current RF connection's mapping (None until its first frame).
    anchor: Option<Anchor>,
    /// The last refused frame (frame time s, wall, lockstep), a candidate for
    /// re-anchoring.
    refused: Option<(f64, Instant, bool)>,
}

impl MissionClock {
    /// A clock at 0 s now.
    pub fn new(now: Instant) -> Self {
        Self {
            start: now,
            last_frame: None,
            wall_offset_s: 0.0,
            last_s: 0.0,
            lockstep: false,
            hold_until: None,
            anchor: None,
            refused: None,
        }
    }

    /// A clock at 0 s now that stays at 0 until the first frame arrives or
    /// `grace` has passed, then runs on the wall clock from 0 (a companion with an
    /// RF front-end: its first frame may be a lockstep one).
    pub fn awaiting_first_frame(now: Instant, grace: Duration) -> Self {
        Self {
            hold_until: Some(now + grace),
            ..Self::new(now)
        }
    }

    /// An array frame of time `frame_s` (the frame's own clock) arrived at `wall`;
    /// `lockstep` as the frame's flag. A time that cannot be right (see the module
    /// documentation) is refused and moves nothing.
    pub fn on_frame(
        &mut self,
        frame_s: f64,
        wall: Instant,
        lockstep: bool,
    ) -> Result<(), FrameTimeRefused> {
        let refuse = |expected_s: f64| FrameTimeRefused {
            frame_s,
            expected_s,
            lockstep,
        };
        if !frame_s.is_finite() {
            return Err(refuse(f64::NAN));
        }
        let offset_s = match self.anchor {
            None => {
                let now = self.now_s(wall);
                let ahead = frame_s - now;
                if (0.0..=MAX_FRAME_SKEW_S).contains(&ahead) {
                    0.0
                } else {
                    ahead
                }
            }
            Some(a) => {
                let (last_s, last_wall) = a.last;
                let expected_s = if lockstep {
                    last_s
                } else {
                    last_s + wall.saturating_duration_since(last_wall).as_secs_f64()
                };
                let ok = if lockstep {
                    (-MAX_FRAME_SKEW_S..=MAX_LOCKSTEP_STEP_S).contains(&(frame_s - expected_s))
                } else {
                    (frame_s - expected_s).abs() <= MAX_FRAME_SKEW_S
                };
                if ok {
                    a.offset_s
                } else if self
                    .refused
                    .is_some_and(|(s, w, l)| l == lockstep && agrees(s, w, frame_s, wall, lockstep))
                {
                    // The sender's clock stepped: map it on from the last accepted
                    // frame, by the step between the two agreeing frames (lockstep)
                    // or the wall time since (free-running).
                    let (cand_s, _, _) = self.refused.unwrap_or((frame_s, wall, lockstep));
                    let step = if lockstep {
                        frame_s - cand_s
                    } else {
                        wall.saturating_duration_since(last_wall).as_secs_f64()
                    };
                    frame_s - (last_s - a.offset_s + step)
                } else {
                    self.refused = Some((frame_s, wall, lockstep));
                    return Err(refuse(expected_s));
                }
            }
        };
        self.refused = None;
        self.anchor = Some(Anchor {
            offset_s,
            last: (frame_s, wall),
        });
        self.last_frame = Some((frame_s - offset_s, wall));
        self.lockstep = lockstep;
        self.hold_until = None;
        Ok(())
    }

    /// The RF connection ended: a lockstep simulator is gone, so the wall clock
    /// takes over (after [`FRAMES_FLOWING_WINDOW`], from the last frame's time).
    pub fn on_frames_lost(&mut self, wall: Instant) {
        // The next connection's frames get their own mapping.
        self.anchor = None;
        self.refused = None;
        if self.lockstep {
            self.lockstep = false;
            if let Some((frame_s, _)) = self.last_frame {
                self.last_frame = Some((frame_s, wall));
            }
        }
    }

    /// Whether the clock is on frame time at `wall` (frames flowing, a lockstep
    /// simulator connected, or the start hold): periodic work then waits for
    /// frames instead of running on the wall clock.
    pub fn frames_flowing(&self, wall: Instant) -> bool {
        self.lockstep
            || self.holding(wall)
            || self
                .last_frame
                .is_some_and(|(_, at)| wall.saturating_duration_since(at) < FRAMES_FLOWING_WINDOW)
    }

    /// Whether everything the companion does follows the array frames at `wall`:
    /// lockstep, or the start hold (before the first frame, which may be a
    /// lockstep one).
    pub fn follows_frames(&self, wall: Instant) -> bool {
        self.lockstep || self.holding(wall)
    }

    /// Whether the clock is held at 0 waiting for the first frame at `wall`.
    pub fn in_start_hold(&self, wall: Instant) -> bool {
        self.holding(wall)
    }

    fn holding(&self, wall: Instant) -> bool {
        self.last_frame.is_none() && self.hold_until.is_some_and(|u| wall < u)
    }

    /// Mission time at `wall`, s (monotonic).
    pub fn now_s(&mut self, wall: Instant) -> f64 {
        let wall_s = wall.saturating_duration_since(self.start).as_secs_f64();
        if self.last_frame.is_none()
            && let Some(until) = self.hold_until
        {
            if wall < until {
                return self.last_s;
            }
            // The hold ran out: the wall clock runs on from 0 at its end.
            self.wall_offset_s = until.saturating_duration_since(self.start).as_secs_f64();
            self.hold_until = None;
        }
        let t = match self.last_frame {
            Some((frame_s, at))
                if self.lockstep || wall.saturating_duration_since(at) < FRAMES_FLOWING_WINDOW =>
            {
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

/// Whether a frame at (`s`, `w`) and the next at (`s2`, `w2`) are consistent with
/// each other: free-running frames advance with the wall clock, lockstep ones
/// forward by at most a lockstep step.
fn agrees(s: f64, w: Instant, s2: f64, w2: Instant, lockstep: bool) -> bool {
    let d = s2 - s;
    if lockstep {
        (0.0..=MAX_LOCKSTEP_STEP_S).contains(&d)
    } else {
        (d - w2.saturating_duration_since(w).as_secs_f64()).abs() <= MAX_FRAME_SKEW_S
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
        // Frames 1.5 s ahead of the clock (within the skew) arriving 0.1 s into
        // the run: the clock takes their time.
        let w1 = t0 + Duration::from_millis(100);
        c.on_frame(1.6, w1, false).expect("accepted");
        assert!(c.frames_flowing(w1));
        assert_eq!(c.now_s(w1 + Duration::from_millis(500)), 1.6);
        // Frames stop: 2 s after the last reading the wall clock runs on from 1.6 s.
        let w2 = w1 + Duration::from_millis(2500);
        assert!(!c.frames_flowing(w2));
        let t = c.now_s(w2);
        assert!((t - 3.6).abs() < 1e-6, "{t}");
        // A frame from an earlier time (a restarted simulator) never turns it back.
        assert!(c.on_frame(0.1, w2, false).is_err());
        assert!(c.now_s(w2) >= t);
    }

    #[test]
    fn a_receiver_counting_from_its_boot_is_mapped_on_without_a_jump() {
        let t0 = Instant::now();
        let mut c = MissionClock::new(t0);
        let w1 = t0 + Duration::from_millis(100);
        // Receiver up for a day.
        c.on_frame(86_400.0, w1, false).expect("accepted");
        assert!((c.now_s(w1) - 0.1).abs() < 1e-9);
        let w2 = w1 + Duration::from_millis(20);
        c.on_frame(86_400.02, w2, false).expect("accepted");
        assert!((c.now_s(w2) - 0.12).abs() < 1e-9);
    }

    #[test]
    fn a_frame_stamped_2_pow_62_us_is_refused_and_the_clock_runs_on() {
        let t0 = Instant::now();
        for lockstep in [false, true] {
            let mut c = MissionClock::awaiting_first_frame(t0, Duration::from_secs(5));
            let mut hb = Every::hz(1.0);
            let mut beats = 0;
            let mut refused = 0;
            for i in 1..=500u32 {
                let wall = t0 + Duration::from_millis(20 * u64::from(i));
                let frame_s = if i == 100 {
                    (1u64 << 62) as f64 / 1e6
                } else {
                    f64::from(i) * 0.02
                };
                if c.on_frame(frame_s, wall, lockstep).is_err() {
                    refused += 1;
                }
                let now = c.now_s(wall);
                assert!(now <= 10.0 + 1e-9, "clock moved to {now} s");
                beats += usize::from(hb.due(now));
            }
            assert_eq!(refused, 1, "lockstep {lockstep}");
            // 10 s of frames: heartbeats at 0, 1, …, 9 s (and 10 s).
            assert!(beats >= 10, "{beats} heartbeats, lockstep {lockstep}");
        }
    }

    #[test]
    fn a_stepped_sender_clock_costs_two_frames_and_no_jump() {
        let t0 = Instant::now();
        let mut c = MissionClock::new(t0);
        c.on_frame(0.0, t0, false).expect("first");
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        c.on_frame(0.02, at(20), false).expect("next");
        // The receiver's clock steps 1000 s forward.
        let e = c.on_frame(1000.04, at(40), false).expect_err("refused");
        assert!(e.to_string().contains("refused"), "{e}");
        c.on_frame(1000.06, at(60), false).expect("re-anchored");
        assert!((c.now_s(at(60)) - 0.06).abs() < 1e-9);
        c.on_frame(1000.08, at(80), false)
            .expect("on the new mapping");
        assert!((c.now_s(at(80)) - 0.08).abs() < 1e-9);
        // Not finite: refused.
        assert!(c.on_frame(f64::NAN, at(100), false).is_err());
    }

    #[test]
    fn lockstep_frame_time_rules_however_late_the_next_frame_until_the_link_ends() {
        let t0 = Instant::now();
        let mut c = MissionClock::new(t0);
        c.on_frame(1.5, t0, true).expect("accepted");
        // The simulator is busy for 10 s of wall time: still frame time.
        let late = t0 + Duration::from_secs(10);
        assert!(c.frames_flowing(late) && c.follows_frames(late));
        assert_eq!(c.now_s(late), 1.5);
        // The RF connection ends: the wall clock takes over a second later.
        c.on_frames_lost(late);
        assert!(!c.follows_frames(late));
        let after = late + Duration::from_millis(1500);
        assert!(!c.frames_flowing(after));
        let t = c.now_s(after);
        assert!((t - 3.0).abs() < 1e-6, "{t}");
    }

    #[test]
    fn the_start_hold_keeps_time_at_zero_until_the_first_frame_or_the_grace() {
        let t0 = Instant::now();
        let grace = Duration::from_secs(2);
        let mut c = MissionClock::awaiting_first_frame(t0, grace);
        let w = t0 + Duration::from_millis(1500);
        assert!(c.frames_flowing(w) && c.follows_frames(w));
        assert_eq!(c.now_s(w), 0.0);
        c.on_frame(0.02, w, true).expect("accepted");
        assert_eq!(c.now_s(w), 0.02);

        // No frame at all: the wall clock runs on from 0 once the grace is over.
        let mut c = MissionClock::awaiting_first_frame(t0, grace);
        let w = t0 + Duration::from_millis(2500);
        assert!(!c.frames_flowing(w) && !c.follows_frames(w));
        let t = c.now_s(w);
        assert!((t - 0.5).abs() < 1e-6, "{t}");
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
