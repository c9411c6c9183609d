//! Latency windows and nearest-rank quantiles, shared by the stages' stats,
//! the supervisor's live line and the run summary.

/// Window of recent durations with percentiles.
#[derive(Debug, Clone, Default)]
pub struct Window {
    values: Vec<u64>,
    next: usize,
}

impl Window {
    const CAP: usize = 512;

    /// Adds one value, overwriting the oldest when full.
    pub fn push(&mut self, v: u64) {
        if self.values.len() < Self::CAP {
            self.values.push(v);
        } else {
            self.values[self.next] = v;
            self.next = (self.next + 1) % Self::CAP;
        }
    }

    /// The `q`-quantile (0..=1) by nearest rank; 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        let mut v = self.values.clone();
        quantile_of(&mut v, q)
    }

    /// Empties the window.
    pub fn clear(&mut self) {
        self.values.clear();
        self.next = 0;
    }
}

/// Nearest-rank quantile of `v` (sorted in place); 0 when empty.
pub fn quantile_of(v: &mut [u64], q: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    let rank = ((q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let mut v: Vec<u64> = (1..=100).collect();
        assert_eq!(quantile_of(&mut v, 0.5), 50);
        assert_eq!(quantile_of(&mut v, 0.99), 99);
        assert_eq!(quantile_of(&mut v, 1.0), 100);
        assert_eq!(quantile_of(&mut [], 0.5), 0);
        let mut w = Window::default();
        for i in 0..2000 {
            w.push(i);
        }
        // Only the newest 512 values remain.
        assert_eq!(w.quantile(0.0), 1488);
    }
}
