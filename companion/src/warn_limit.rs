//! Rate-limited warnings: bad input from outside can arrive once per frame, and a
//! warning per frame fills the log (15.7 MB in two minutes of bad input). Each kind
//! of warning is written at most once per interval; the ones held back are counted
//! and the count goes into the next one written.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// The default interval between two warnings of one kind.
pub const WARN_INTERVAL: Duration = Duration::from_secs(1);

/// Per-kind warning limiter.
#[derive(Debug, Clone)]
pub struct WarnLimiter {
    interval: Duration,
    /// Kind → (last written, held back since).
    kinds: HashMap<&'static str, (Instant, u64)>,
}

impl Default for WarnLimiter {
    fn default() -> Self {
        Self::new(WARN_INTERVAL)
    }
}

impl WarnLimiter {
    pub fn new(interval: Duration) -> Self {
        WarnLimiter {
            interval,
            kinds: HashMap::new(),
        }
    }

    /// `Some(n)` when a warning of `kind` is due at `now` (`n` of its kind were held
    /// back since the last one written); `None`, and counted, otherwise.
    pub fn due(&mut self, kind: &'static str, now: Instant) -> Option<u64> {
        match self.kinds.get_mut(kind) {
            Some((last, held)) if now.saturating_duration_since(*last) < self.interval => {
                *held += 1;
                None
            }
            Some((last, held)) => {
                *last = now;
                Some(std::mem::take(held))
            }
            None => {
                self.kinds.insert(kind, (now, 0));
                Some(0)
            }
        }
    }
}

/// " (N more since the last warning)" for a count held back, or "".
pub fn held_back(n: u64) -> String {
    if n == 0 {
        String::new()
    } else {
        format!(" ({n} more like it since the last warning)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_warning_per_kind_per_interval_with_the_count_held_back() {
        let t0 = Instant::now();
        let mut w = WarnLimiter::new(Duration::from_secs(1));
        let at = |ms| t0 + Duration::from_millis(ms);
        assert_eq!(w.due("rf", at(0)), Some(0));
        // 999 bad frames in the rest of the second: none written, all counted.
        let written = (1..1000).filter(|i| w.due("rf", at(*i)).is_some()).count();
        assert_eq!(written, 0);
        // Another kind is not held back by the first.
        assert_eq!(w.due("param", at(500)), Some(0));
        assert_eq!(w.due("rf", at(1000)), Some(999));
        assert_eq!(w.due("rf", at(2500)), Some(0));
        assert_eq!(held_back(0), "");
        assert!(held_back(3).contains('3'));
    }
}
