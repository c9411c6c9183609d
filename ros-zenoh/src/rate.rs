//! The bridge's bound on how often it publishes.

/// At most one event per interval on average, by the generic cell rate
/// algorithm: each event admitted books the next slot one interval after
/// its own (or after the slot it was due, if it came early), and an event
/// may come up to one interval before its slot. So a source at the bound's
/// own rate passes whole despite its jitter (a late event and the on-time
/// one after it both pass), a faster one is cut to the bound, and a stall
/// never turns into a burst: after it the schedule restarts from the
/// event, not from the missed slots, so at most two go out back to back.
#[derive(Debug, Clone, Copy)]
pub struct RateLimit {
    interval_ns: u64,
    /// The theoretical arrival time of the next event.
    next_ns: Option<u64>,
}

impl RateLimit {
    /// At most `max_hz` per second; 0 or less, or not finite: no bound.
    pub fn new(max_hz: f64) -> RateLimit {
        let interval_ns = if max_hz.is_finite() && max_hz > 0.0 {
            (1e9 / max_hz) as u64
        } else {
            0
        };
        RateLimit {
            interval_ns,
            next_ns: None,
        }
    }

    /// Whether an event at `now_ns` (a monotonic clock) may go out; if so
    /// it books the next slot. In any window of `w` ns at most
    /// `w / interval + 2` events pass.
    pub fn admit(&mut self, now_ns: u64) -> bool {
        let tolerance = self.interval_ns;
        match self.next_ns {
            Some(next) if now_ns.saturating_add(tolerance) < next => false,
            next => {
                self.next_ns = Some(next.unwrap_or(now_ns).max(now_ns) + self.interval_ns);
                true
            }
        }
    }
}
