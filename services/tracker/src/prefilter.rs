//! Event pre-filters like the lab's vPreProcess: a per-pixel refractory filter and a
//! spatio-temporal correlation filter, both optional.

use ipc_schema::Event;
use serde::Deserialize;

/// `[tracker.prefilter]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrefilterConfig {
    /// Drop an event when the same pixel fired with the same polarity less than this ago, µs
    /// (0 = off). Removes hot pixels and the bursts a pixel emits for one edge.
    pub refractory_us: i64,
    /// Drop an event when none of its 8 neighbours fired less than this ago, µs (0 = off).
    /// Removes isolated background activity.
    pub correlation_us: i64,
    /// The same test for detection only, µs (0 = off; default 1 ms): while no trajectory is
    /// tracked, an event none of whose neighbours fired less than this ago is not counted; a
    /// tracked ball sees every event. Background activity spread over the sensor inflates the
    /// spread of a detection batch until no batch is compact, while inside the tracking ROI it
    /// hardly matters. Detection then also waits for a ball entering the view to be clear of
    /// its border (`ComTracker::in_view`).
    pub detection_correlation_us: i64,
}

impl Default for PrefilterConfig {
    fn default() -> Self {
        PrefilterConfig {
            refractory_us: 0,
            correlation_us: 0,
            // On by default: on a noisy sensor (the fast split's) it lifted closed-loop
            // catches from 61 to 86 %, and on the clean split and the field it keeps or adds
            // the baseline's (README, Results).
            detection_correlation_us: DEFAULT_DETECTION_CORRELATION_US,
        }
    }
}

/// The default of `detection_correlation_us`, µs: a ball's edge fires its neighbours within
/// tens of µs, background activity (≈ 1 Hz a pixel) almost never within 1 ms.
pub const DEFAULT_DETECTION_CORRELATION_US: i64 = 1000;

impl PrefilterConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, v) in [
            ("refractory_us", self.refractory_us),
            ("correlation_us", self.correlation_us),
            ("detection_correlation_us", self.detection_correlation_us),
        ] {
            if !(0..=10_000_000).contains(&v) {
                return Err((k, format!("{v} is outside 0..=10000000")));
            }
        }
        Ok(())
    }
}

/// The filters' per-pixel memory.
#[derive(Debug, Clone)]
pub struct Prefilter {
    cfg: PrefilterConfig,
    width: usize,
    height: usize,
    /// Last time per pixel and polarity.
    last_pol: Vec<i64>,
    /// Last time per pixel, any polarity.
    last_any: Vec<i64>,
}

const NEVER: i64 = i64::MIN / 4;

impl Prefilter {
    /// Filters for a `width` × `height` sensor.
    pub fn new(cfg: PrefilterConfig, width: u16, height: u16) -> Self {
        let n = width as usize * height as usize;
        let sized = |on: bool, k: usize| if on { vec![NEVER; k] } else { Vec::new() };
        Prefilter {
            cfg,
            width: width as usize,
            height: height as usize,
            last_pol: sized(cfg.refractory_us > 0, 2 * n),
            last_any: sized(cfg.correlation_us > 0, n),
        }
    }

    /// True if any filter is on.
    pub fn is_active(&self) -> bool {
        self.cfg.refractory_us > 0 || self.cfg.correlation_us > 0
    }

    /// Whether to keep `e` (events outside the sensor are never kept).
    #[inline]
    pub fn keep(&mut self, e: &Event) -> bool {
        let (x, y) = (e.x as usize, e.y as usize);
        if x >= self.width || y >= self.height {
            return false;
        }
        let i = y * self.width + x;
        let mut keep = true;
        if self.cfg.refractory_us > 0 {
            let j = 2 * i + (e.polarity & 1) as usize;
            if e.t_us - self.last_pol[j] < self.cfg.refractory_us {
                keep = false;
            } else {
                self.last_pol[j] = e.t_us;
            }
        }
        if self.cfg.correlation_us > 0 {
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(self.width - 1));
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(self.height - 1));
            let mut support = false;
            'n: for yy in y0..=y1 {
                for xx in x0..=x1 {
                    if (xx, yy) != (x, y)
                        && e.t_us - self.last_any[yy * self.width + xx] < self.cfg.correlation_us
                    {
                        support = true;
                        break 'n;
                    }
                }
            }
            self.last_any[i] = e.t_us;
            keep &= support;
        }
        keep
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_us: i64, x: u16, y: u16, p: u8) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity: p,
            _pad: [0; 3],
        }
    }

    #[test]
    fn refractory_drops_repeats_of_one_pixel_and_polarity_only() {
        let mut f = Prefilter::new(
            PrefilterConfig {
                refractory_us: 50_000,
                correlation_us: 0,
                detection_correlation_us: 0,
            },
            10,
            10,
        );
        assert!(f.keep(&ev(0, 1, 1, 1)));
        assert!(!f.keep(&ev(10_000, 1, 1, 1)));
        assert!(f.keep(&ev(10_000, 1, 1, 0)), "other polarity");
        assert!(f.keep(&ev(10_000, 2, 1, 1)), "other pixel");
        assert!(f.keep(&ev(60_001, 1, 1, 1)), "after the period");
        assert!(!f.keep(&ev(0, 10, 1, 1)), "outside the sensor");
    }

    #[test]
    fn correlation_keeps_events_with_a_recent_neighbour() {
        let mut f = Prefilter::new(
            PrefilterConfig {
                refractory_us: 0,
                correlation_us: 50_000,
                detection_correlation_us: 0,
            },
            10,
            10,
        );
        assert!(!f.keep(&ev(0, 5, 5, 1)), "isolated");
        assert!(
            f.keep(&ev(1_000, 6, 6, 1)),
            "diagonal neighbour fired 1 ms ago"
        );
        assert!(!f.keep(&ev(200_000, 0, 0, 1)), "neighbours too old");
        assert!(
            f.keep(&ev(200_001, 0, 1, 0)),
            "corner pixel with a neighbour"
        );
    }
}
