//! When the world may take its next physics step.
//!
//! Two clocks:
//! - **real time**: simulated time follows the wall clock times a speed-up
//!   factor; the world sleeps when it is ahead.
//! - **lockstep**: the world steps as fast as the CPU allows, but every
//!   registered [`Participant`] (e.g. a companion that must answer each array
//!   frame) gates the steps: step `n` runs only once every participant has
//!   allowed it. With no participants lockstep free-runs.
//!
//! The clock knows nothing of vehicles or sockets; the world asks it
//! [`Clock::wait_for_step`] before each step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How long a blocked world waits before looking at its stop flag again.
const POLL: Duration = Duration::from_millis(20);
/// Real time: if the world falls further behind the wall clock than this (the
/// CPU cannot keep up, or the process was suspended), it stops trying to catch
/// up and carries on from now, rather than running flat out for a long burst.
const MAX_LAG: Duration = Duration::from_millis(500);

/// A clock setting that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClockError {
    #[error("speed-up factor {0} is out of range: expected a finite number in (0, 1000]")]
    BadSpeedup(f64),
}

/// Which clock drives the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// Simulated seconds per wall-clock second.
    RealTime {
        speedup: f64,
    },
    Lockstep,
}

impl ClockMode {
    /// Real time at `speedup`, checked.
    pub fn real_time(speedup: f64) -> Result<Self, ClockError> {
        if speedup.is_finite() && speedup > 0.0 && speedup <= 1000.0 {
            Ok(Self::RealTime { speedup })
        } else {
            Err(ClockError::BadSpeedup(speedup))
        }
    }
}

/// Shared state of the participants that gate lockstep steps.
#[derive(Debug, Default)]
pub struct StepGate {
    state: Mutex<GateState>,
    changed: Condvar,
}

#[derive(Debug, Default)]
struct GateState {
    /// For each participant slot: the last step it allows, or `None` for a
    /// free slot.
    allowed: Vec<Option<u64>>,
    /// The last step the world has finished.
    done: u64,
}

impl StepGate {
    fn lock(&self) -> MutexGuard<'_, GateState> {
        // A participant that panicked while holding the lock leaves plain numbers
        // behind; they are still consistent.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Registers a participant. It allows the steps done so far; the world
    /// stops before the next one until the participant allows it.
    pub fn join(self: &Arc<Self>) -> Participant {
        let mut s = self.lock();
        let done = s.done;
        let slot = match s.allowed.iter().position(Option::is_none) {
            Some(i) => {
                s.allowed[i] = Some(done);
                i
            }
            None => {
                s.allowed.push(Some(done));
                s.allowed.len() - 1
            }
        };
        Participant {
            gate: Arc::clone(self),
            slot,
        }
    }

    /// Number of registered participants.
    pub fn participants(&self) -> usize {
        self.lock().allowed.iter().flatten().count()
    }

    /// The last step the world finished.
    pub fn steps_done(&self) -> u64 {
        self.lock().done
    }

    fn may_run(s: &GateState, step: u64) -> bool {
        s.allowed.iter().flatten().all(|&a| a >= step)
    }

    /// Blocks until `step` may run or `stop` is set; true if it may run.
    fn wait_until_allowed(&self, step: u64, stop: &AtomicBool) -> bool {
        let mut s = self.lock();
        loop {
            // Stop first: a free-running world must still notice it.
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            if Self::may_run(&s, step) {
                return true;
            }
            s = self
                .changed
                .wait_timeout(s, POLL)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn finish(&self, step: u64) {
        self.lock().done = step;
        self.changed.notify_all();
    }

    /// Blocks until the world has finished `step`, or `timeout` passes; true if
    /// it has.
    pub fn wait_done(&self, step: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut s = self.lock();
        while s.done < step {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            s = self
                .changed
                .wait_timeout(s, (deadline - now).min(POLL))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }
}

/// One party that gates lockstep steps; leaves the gate when dropped.
#[derive(Debug)]
pub struct Participant {
    gate: Arc<StepGate>,
    slot: usize,
}

impl Participant {
    /// Allows the world to run every step up to and including `step` (steps
    /// are numbered from 1; step n ends at simulated time n·dt).
    pub fn allow_through(&self, step: u64) {
        let mut s = self.gate.lock();
        if let Some(Some(a)) = s.allowed.get_mut(self.slot) {
            *a = (*a).max(step);
        }
        drop(s);
        self.gate.changed.notify_all();
    }

    /// Allows `n` more steps beyond those already allowed.
    pub fn allow_more(&self, n: u64) {
        let mut s = self.gate.lock();
        if let Some(Some(a)) = s.allowed.get_mut(self.slot) {
            *a = a.saturating_add(n);
        }
        drop(s);
        self.gate.changed.notify_all();
    }

    /// The last step the world finished.
    pub fn steps_done(&self) -> u64 {
        self.gate.steps_done()
    }
}

impl Drop for Participant {
    fn drop(&mut self) {
        let mut s = self.gate.lock();
        if let Some(a) = s.allowed.get_mut(self.slot) {
            *a = None;
        }
        drop(s);
        self.gate.changed.notify_all();
    }
}

/// Paces the world's steps.
#[derive(Debug)]
pub struct Clock {
    mode: ClockMode,
    dt_s: f64,
    gate: Arc<StepGate>,
    /// Real time: the wall instant and simulated time the pacing counts from.
    base: Option<(Instant, f64)>,
}

impl Clock {
    /// A clock for steps of `dt_s` simulated seconds.
    pub fn new(mode: ClockMode, dt_s: f64) -> Self {
        Self {
            mode,
            dt_s,
            gate: Arc::new(StepGate::default()),
            base: None,
        }
    }

    pub fn mode(&self) -> ClockMode {
        self.mode
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The gate that lockstep participants join.
    pub fn gate(&self) -> Arc<StepGate> {
        Arc::clone(&self.gate)
    }

    /// Blocks until step `step` (1-based, ending at simulated time `step·dt`)
    /// may run; false if `stop` was set meanwhile.
    pub fn wait_for_step(&mut self, step: u64, stop: &AtomicBool) -> bool {
        match self.mode {
            ClockMode::Lockstep => self.gate.wait_until_allowed(step, stop),
            ClockMode::RealTime { speedup } => {
                let sim_start_s = (step - 1) as f64 * self.dt_s;
                let now = Instant::now();
                let (wall0, sim0) = *self.base.get_or_insert((now, sim_start_s));
                let due = wall0 + Duration::from_secs_f64((sim_start_s - sim0).max(0.0) / speedup);
                if now > due + MAX_LAG {
                    tracing::warn!(
                        "the simulation is running {:.1} s behind real time; carrying on from now",
                        (now - due).as_secs_f64()
                    );
                    self.base = Some((now, sim_start_s));
                    return !stop.load(Ordering::Relaxed);
                }
                while Instant::now() < due {
                    if stop.load(Ordering::Relaxed) {
                        return false;
                    }
                    std::thread::sleep((due - Instant::now()).min(POLL));
                }
                !stop.load(Ordering::Relaxed)
            }
        }
    }

    /// Tells participants that `step` is finished.
    pub fn finish_step(&self, step: u64) {
        self.gate.finish(step);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speedup_out_of_range_is_refused() {
        assert!(ClockMode::real_time(0.0).is_err());
        assert!(ClockMode::real_time(f64::NAN).is_err());
        assert!(ClockMode::real_time(5000.0).is_err());
        let e = ClockMode::real_time(-1.0).unwrap_err();
        assert!(e.to_string().contains("(0, 1000]"), "{e}");
        assert_eq!(
            ClockMode::real_time(10.0),
            Ok(ClockMode::RealTime { speedup: 10.0 })
        );
    }

    #[test]
    fn lockstep_without_participants_free_runs() {
        let mut c = Clock::new(ClockMode::Lockstep, 0.0025);
        let stop = AtomicBool::new(false);
        for step in 1..=1000 {
            assert!(c.wait_for_step(step, &stop));
            c.finish_step(step);
        }
        assert_eq!(c.gate().steps_done(), 1000);
        // A free-running world still stops when asked.
        stop.store(true, Ordering::Relaxed);
        assert!(!c.wait_for_step(1001, &stop));
    }

    #[test]
    fn a_participant_holds_each_step_until_it_allows_it() {
        let mut c = Clock::new(ClockMode::Lockstep, 0.0025);
        let gate = c.gate();
        let p = gate.join();
        let stop = Arc::new(AtomicBool::new(false));
        let world_stop = Arc::clone(&stop);
        let world = std::thread::spawn(move || {
            let mut step = 1;
            while c.wait_for_step(step, &world_stop) {
                c.finish_step(step);
                step += 1;
            }
            step - 1
        });
        // Nothing runs until allowed.
        assert!(!gate.wait_done(1, Duration::from_millis(100)));
        p.allow_through(5);
        assert!(gate.wait_done(5, Duration::from_secs(5)));
        assert!(!gate.wait_done(6, Duration::from_millis(100)));
        assert_eq!(gate.steps_done(), 5);
        // A second participant that allows less holds the world at its step.
        let q = gate.join();
        p.allow_more(10);
        assert!(!gate.wait_done(6, Duration::from_millis(100)));
        q.allow_through(8);
        assert!(gate.wait_done(8, Duration::from_secs(5)));
        assert!(!gate.wait_done(9, Duration::from_millis(100)));
        // When a participant leaves, the others decide alone.
        drop(q);
        assert!(gate.wait_done(15, Duration::from_secs(5)));
        stop.store(true, Ordering::Relaxed);
        let last = world.join().expect("world thread");
        assert_eq!(last, 15);
    }

    #[test]
    fn real_time_paces_simulated_time_by_the_speedup() {
        // 0.2 s simulated at 4× must take about 50 ms of wall time; the bound is
        // loose (20–500 ms) for a loaded machine, yet fails if pacing is absent
        // (≈0 ms) or the factor is inverted (800 ms).
        let dt = 0.0025;
        let mut c = Clock::new(ClockMode::RealTime { speedup: 4.0 }, dt);
        let stop = AtomicBool::new(false);
        let t0 = Instant::now();
        for step in 1..=81 {
            assert!(c.wait_for_step(step, &stop));
            c.finish_step(step);
        }
        let wall = t0.elapsed();
        assert!(
            wall >= Duration::from_millis(20) && wall <= Duration::from_millis(500),
            "{wall:?}"
        );
    }
}
