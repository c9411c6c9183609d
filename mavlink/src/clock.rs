//! The autopilot's clock on this machine's `CLOCK_MONOTONIC`: TIMESYNC
//! round trips (the offset at the middle of the best recent round trip,
//! uncertain by half of it) or the arrival time less a fixed latency.

use std::collections::VecDeque;

/// Round trips kept; the estimate is the one with the shortest.
const WINDOW: usize = 16;

/// One TIMESYNC round trip.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RoundTrip {
    /// Autopilot time − local time, ns.
    offset_ns: i64,
    /// Request sent → reply received, local ns.
    rtt_ns: u64,
}

/// The clock offset measured by TIMESYNC.
#[derive(Debug, Default, Clone)]
pub struct TimeSync {
    trips: VecDeque<RoundTrip>,
    /// Our requests' `ts1`, newest last, so a reply is matched to one.
    pending: VecDeque<i64>,
}

impl TimeSync {
    /// Remembers a request sent at `local_ns` (its `ts1`).
    pub fn sent(&mut self, local_ns: u64) -> i64 {
        let ts1 = local_ns as i64;
        if self.pending.len() == WINDOW {
            self.pending.pop_front();
        }
        self.pending.push_back(ts1);
        ts1
    }

    /// A reply (`tc1` = autopilot ns, `ts1` = our request's) that arrived at
    /// `now_ns`; `false` when it answers no request of ours.
    pub fn reply(&mut self, tc1: i64, ts1: i64, now_ns: u64) -> bool {
        let Some(i) = self.pending.iter().position(|&t| t == ts1) else {
            return false;
        };
        self.pending.drain(..=i);
        let now = now_ns as i64;
        if tc1 <= 0 || ts1 > now {
            return false;
        }
        let rtt = now - ts1;
        let trip = RoundTrip {
            offset_ns: tc1 - (ts1 + rtt / 2),
            rtt_ns: rtt as u64,
        };
        if self.trips.len() == WINDOW {
            self.trips.pop_front();
        }
        self.trips.push_back(trip);
        true
    }

    /// The best estimate: `(offset_ns, uncertainty_ns)`, the offset being
    /// autopilot time − local time; `None` before the first reply.
    pub fn estimate(&self) -> Option<(i64, u64)> {
        self.trips
            .iter()
            .min_by_key(|t| t.rtt_ns)
            .map(|t| (t.offset_ns, t.rtt_ns.div_ceil(2)))
    }

    /// How many round trips the estimate rests on.
    pub fn samples(&self) -> usize {
        self.trips.len()
    }

    /// Forgets every round trip (the autopilot rebooted: its clock jumped).
    pub fn reset(&mut self) {
        *self = TimeSync::default();
    }
}

/// How message times become local times (`mavlink.time`).
#[derive(Debug, Clone)]
pub enum Clock {
    /// Measured by TIMESYNC.
    Sync(TimeSync),
    /// Arrival time less a fixed latency, ns.
    Receipt(u64),
}

impl Clock {
    /// The local instant of a message stamped `time_boot_ms` by the
    /// autopilot that arrived at `arrival_ns`; `None` while TIMESYNC has
    /// no estimate yet.
    pub fn local_ns(&self, time_boot_ms: u32, arrival_ns: u64) -> Option<u64> {
        match self {
            Clock::Receipt(latency) => Some(arrival_ns.saturating_sub(*latency)),
            Clock::Sync(s) => {
                let (offset, _) = s.estimate()?;
                let t = i64::from(time_boot_ms) * 1_000_000 - offset;
                u64::try_from(t).ok()
            }
        }
    }

    /// The uncertainty of [`local_ns`](Self::local_ns), ns (the fixed
    /// latency is taken as exact).
    pub fn uncertainty_ns(&self) -> Option<u64> {
        match self {
            Clock::Receipt(_) => Some(0),
            Clock::Sync(s) => s.estimate().map(|(_, u)| u),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shortest_round_trip_wins_and_bounds_the_uncertainty() {
        // The autopilot's clock reads local + 5 s.
        let offset = 5_000_000_000i64;
        let mut s = TimeSync::default();
        assert_eq!(s.estimate(), None);
        // A slow trip (4 ms, the reply stamped 1 ms after sending).
        let ts1 = s.sent(1_000_000_000);
        assert!(s.reply(1_001_000_000 + offset, ts1, 1_004_000_000));
        let (o, u) = s.estimate().unwrap();
        assert_eq!(u, 2_000_000);
        assert!((o - offset).unsigned_abs() <= u, "{o}");
        // A fast symmetric one (200 µs).
        let ts1 = s.sent(2_000_000_000);
        assert!(s.reply(2_000_100_000 + offset, ts1, 2_000_200_000));
        assert_eq!(s.estimate(), Some((offset, 100_000)));
        // A reply to nothing we sent, and a repeated one, are ignored.
        assert!(!s.reply(1, 42, 3_000_000_000));
        assert!(!s.reply(2_000_100_000 + offset, ts1, 2_000_300_000));
        assert_eq!(s.samples(), 2);
        let clock = Clock::Sync(s);
        // time_boot_ms 5 100 ms is local 100 ms.
        assert_eq!(clock.local_ns(5_100, 0), Some(100_000_000));
        assert_eq!(clock.uncertainty_ns(), Some(100_000));
    }

    #[test]
    fn receipt_time_less_the_latency() {
        let c = Clock::Receipt(3_000_000);
        assert_eq!(c.local_ns(123, 10_000_000), Some(7_000_000));
        assert_eq!(Clock::Sync(TimeSync::default()).local_ns(1, 1), None);
    }
}
