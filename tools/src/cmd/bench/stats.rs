//! Latency statistics over per-iteration samples.

/// Summary of a latency sample, ns.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Summary {
    /// Number of samples.
    pub n: usize,
    /// Median.
    pub p50_ns: f64,
    /// 99th percentile.
    pub p99_ns: f64,
    /// Mean (what iceoryx2's own benchmark prints).
    pub mean_ns: f64,
}

/// Summarises `v` (sorted in place). Percentiles by nearest rank.
pub fn summarize(v: &mut [f64]) -> Summary {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let rank = |p: f64| v[((p * n as f64).ceil() as usize).clamp(1, n.max(1)) - 1];
    Summary {
        n,
        p50_ns: if n == 0 { f64::NAN } else { rank(0.50) },
        p99_ns: if n == 0 { f64::NAN } else { rank(0.99) },
        mean_ns: if n == 0 {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / n as f64
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        let s = summarize(&mut v);
        assert_eq!(
            (s.n, s.p50_ns, s.p99_ns, s.mean_ns),
            (100, 50.0, 99.0, 50.5)
        );
    }
}
