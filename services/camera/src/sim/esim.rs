//! ESIM-style event generation: per-pixel log intensity against a per-pixel reference, with
//! contrast-threshold mismatch, event times interpolated linearly between render steps, a
//! refractory period, background activity and hot pixels.
//!
//! Only the pixels the ball touches during a step are rendered (the rest of the scene is
//! static, so it cannot produce signal events), which is what makes the simulator fast.

use ipc_schema::Event;
use rand::Rng;
use rand_distr::{Distribution, Normal, Poisson};
use serde::Deserialize;

/// Sensor model parameters.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EsimConfig {
    /// Mean ON contrast threshold (log intensity).
    pub contrast_on: f64,
    /// Mean OFF contrast threshold (log intensity).
    pub contrast_off: f64,
    /// Standard deviation of the per-pixel thresholds (mismatch).
    pub contrast_sigma: f64,
    /// Shortest time between two events of one pixel, µs.
    pub refractory_us: i64,
    /// Background activity per pixel, Hz.
    pub background_rate_hz: f64,
    /// Number of hot pixels.
    pub hot_pixels: u32,
    /// Event rate of each hot pixel, Hz.
    pub hot_pixel_rate_hz: f64,
    /// Largest image motion of the ball per render step, px (adaptive step).
    pub max_step_px: f64,
    /// Longest render step, µs.
    pub max_step_us: i64,
    /// Relative intensity of the ball (0–1].
    pub ball_intensity: f64,
    /// Relative intensity of the background (0–1].
    pub background_intensity: f64,
}

impl Default for EsimConfig {
    fn default() -> Self {
        EsimConfig {
            contrast_on: 0.25,
            contrast_off: 0.25,
            contrast_sigma: 0.03,
            refractory_us: 50,
            background_rate_hz: 0.05,
            hot_pixels: 4,
            hot_pixel_rate_hz: 200.0,
            max_step_px: 0.5,
            max_step_us: 2_000,
            ball_intensity: 0.9,
            background_intensity: 0.25,
        }
    }
}

/// Most events per second all hot pixels together may fire (a real sensor's whole bandwidth
/// is of this order).
const MAX_HOT_EVENTS_PER_S: f64 = 1e7;

impl EsimConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, v, lo, hi) in [
            ("contrast_on", self.contrast_on, 0.01, 5.0),
            ("contrast_off", self.contrast_off, 0.01, 5.0),
            ("contrast_sigma", self.contrast_sigma, 0.0, 1.0),
            // Per pixel: real sensors show 0.01–1 Hz; 100 Hz over a 640x480 sensor is 3·10⁷
            // events/s, more than the simulated camera renders in real time.
            ("background_rate_hz", self.background_rate_hz, 0.0, 100.0),
            ("hot_pixel_rate_hz", self.hot_pixel_rate_hz, 0.0, 1e6),
            ("max_step_px", self.max_step_px, 0.01, 10.0),
            ("ball_intensity", self.ball_intensity, 1e-3, 1.0),
            ("background_intensity", self.background_intensity, 1e-3, 1.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        if !(0..=100_000).contains(&self.refractory_us) {
            return Err((
                "refractory_us",
                format!("{} is outside 0..=100000", self.refractory_us),
            ));
        }
        if !(10..=100_000).contains(&self.max_step_us) {
            return Err((
                "max_step_us",
                format!("{} is outside 10..=100000", self.max_step_us),
            ));
        }
        if self.hot_pixels > 10_000 {
            return Err((
                "hot_pixels",
                format!("{} is more than 10000", self.hot_pixels),
            ));
        }
        // Each step's noise is held in memory at once: 10⁴ pixels at 10⁶ Hz asked 10 GB.
        let hot_rate = self.hot_pixels as f64 * self.hot_pixel_rate_hz;
        if hot_rate > MAX_HOT_EVENTS_PER_S {
            return Err((
                "hot_pixel_rate_hz",
                format!(
                    "{} hot pixels at {} Hz are {hot_rate:e} events/s, more than {MAX_HOT_EVENTS_PER_S:e}",
                    self.hot_pixels, self.hot_pixel_rate_hz
                ),
            ));
        }
        Ok(())
    }
}

/// The ball's image during a render: centre and radius, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Column of the centre.
    pub u: f64,
    /// Row of the centre.
    pub v: f64,
    /// Radius.
    pub r: f64,
}

/// The per-pixel state of the simulated sensor.
#[derive(Debug, Clone)]
pub struct EventSensor {
    cfg: EsimConfig,
    width: usize,
    height: usize,
    reference: Vec<f32>,
    c_on: Vec<f32>,
    c_off: Vec<f32>,
    last_us: Vec<i64>,
    hot: Vec<(u16, u16)>,
    log_bg: f64,
    step_events: Vec<Event>,
}

/// Fraction of pixel (x, y) covered by `d` (linear edge anti-aliasing).
fn coverage(d: &Disc, x: usize, y: usize) -> f64 {
    let dx = x as f64 + 0.5 - d.u;
    let dy = y as f64 + 0.5 - d.v;
    (d.r + 0.5 - (dx * dx + dy * dy).sqrt()).clamp(0.0, 1.0)
}

impl EventSensor {
    /// A sensor at rest looking at the empty background; thresholds and hot pixels are drawn
    /// from `rng` (so they are fixed per seed, like a real sensor's mismatch).
    pub fn new(cfg: EsimConfig, width: u16, height: u16, rng: &mut impl Rng) -> Self {
        let (w, h) = (width as usize, height as usize);
        let n = w * h;
        let draw = |mean: f64, rng: &mut dyn rand::RngCore| -> Vec<f32> {
            let normal = Normal::new(mean, cfg.contrast_sigma.max(1e-12)).ok();
            (0..n)
                .map(|_| {
                    let c = normal.map_or(mean, |d| d.sample(rng));
                    c.max(0.2 * mean) as f32
                })
                .collect()
        };
        let c_on = draw(cfg.contrast_on, rng);
        let c_off = draw(cfg.contrast_off, rng);
        let hot = (0..cfg.hot_pixels)
            .map(|_| (rng.random_range(0..width), rng.random_range(0..height)))
            .collect();
        let log_bg = cfg.background_intensity.ln();
        EventSensor {
            cfg,
            width: w,
            height: h,
            reference: vec![log_bg as f32; n],
            c_on,
            c_off,
            last_us: vec![i64::MIN / 2; n],
            hot,
            log_bg,
            step_events: Vec::with_capacity(4096),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EsimConfig {
        &self.cfg
    }

    fn log_intensity(&self, disc: Option<&Disc>, x: usize, y: usize) -> f64 {
        match disc {
            None => self.log_bg,
            Some(d) => {
                let c = coverage(d, x, y);
                if c <= 0.0 {
                    self.log_bg
                } else {
                    let bg = self.cfg.background_intensity;
                    (bg + (self.cfg.ball_intensity - bg) * c).ln()
                }
            }
        }
    }

    /// Renders the step from `t0_us` (ball `d0`) to `t1_us` (ball `d1`) and appends its
    /// events, sorted by time, to `out`.
    pub fn step(
        &mut self,
        t0_us: i64,
        t1_us: i64,
        d0: Option<Disc>,
        d1: Option<Disc>,
        rng: &mut impl Rng,
        out: &mut Vec<Event>,
    ) {
        let mut evs = std::mem::take(&mut self.step_events);
        evs.clear();
        let dt = (t1_us - t0_us) as f64;
        if let Some((x0, x1, y0, y1)) = self.roi(d0.as_ref(), d1.as_ref()) {
            for y in y0..y1 {
                for x in x0..x1 {
                    let l0 = self.log_intensity(d0.as_ref(), x, y);
                    let l1 = self.log_intensity(d1.as_ref(), x, y);
                    if l0 == l1 && (l1 - self.reference[y * self.width + x] as f64).abs() < 1e-9 {
                        continue;
                    }
                    self.pixel(x, y, l0, l1, t0_us, dt, &mut evs);
                }
            }
        }
        self.noise(t0_us, t1_us, rng, &mut evs);
        evs.sort_unstable_by_key(|e| e.t_us);
        out.extend_from_slice(&evs);
        self.step_events = evs;
    }

    fn roi(&self, a: Option<&Disc>, b: Option<&Disc>) -> Option<(usize, usize, usize, usize)> {
        let mut bb: Option<(f64, f64, f64, f64)> = None;
        for d in [a, b].into_iter().flatten() {
            let r = d.r + 2.0;
            let this = (d.u - r, d.u + r, d.v - r, d.v + r);
            bb = Some(match bb {
                None => this,
                Some(o) => (
                    o.0.min(this.0),
                    o.1.max(this.1),
                    o.2.min(this.2),
                    o.3.max(this.3),
                ),
            });
        }
        let (xa, xb, ya, yb) = bb?;
        let clamp = |v: f64, hi: usize| v.floor().clamp(0.0, hi as f64) as usize;
        let (x0, x1) = (clamp(xa, self.width), clamp(xb + 1.0, self.width));
        let (y0, y1) = (clamp(ya, self.height), clamp(yb + 1.0, self.height));
        (x0 < x1 && y0 < y1).then_some((x0, x1, y0, y1))
    }

    #[allow(clippy::too_many_arguments)]
    fn pixel(
        &mut self,
        x: usize,
        y: usize,
        l0: f64,
        l1: f64,
        t0_us: i64,
        dt: f64,
        evs: &mut Vec<Event>,
    ) {
        let i = y * self.width + x;
        let mut reference = self.reference[i] as f64;
        let (c_on, c_off) = (self.c_on[i] as f64, self.c_off[i] as f64);
        let slope = l1 - l0;
        let mut emit = |level: f64, polarity: u8, last: &mut i64| {
            // The time at which the linearly interpolated log intensity crossed `level`.
            let f = if slope.abs() > 1e-12 {
                ((level - l0) / slope).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let t = t0_us + (f * dt).round() as i64;
            if t - *last >= self.cfg.refractory_us {
                *last = t;
                evs.push(Event {
                    t_us: t,
                    x: x as u16,
                    y: y as u16,
                    polarity,
                    _pad: [0; 3],
                });
            }
        };
        let mut last = self.last_us[i];
        // The reference is stored as f32; the tolerance keeps a return to an earlier level
        // from losing its last event to rounding.
        const EPS: f64 = 1e-5;
        while l1 - reference >= c_on - EPS {
            reference += c_on;
            emit(reference, 1, &mut last);
        }
        while reference - l1 >= c_off - EPS {
            reference -= c_off;
            emit(reference, 0, &mut last);
        }
        self.last_us[i] = last;
        self.reference[i] = reference as f32;
    }

    fn noise(&mut self, t0_us: i64, t1_us: i64, rng: &mut impl Rng, evs: &mut Vec<Event>) {
        let dt_s = (t1_us - t0_us) as f64 * 1e-6;
        if t1_us <= t0_us {
            return;
        }
        let poisson = |lambda: f64, rng: &mut dyn rand::RngCore| -> u64 {
            if lambda <= 0.0 {
                0
            } else {
                Poisson::new(lambda).map_or(0, |p| p.sample(rng) as u64)
            }
        };
        let n_bg = poisson(
            self.cfg.background_rate_hz * (self.width * self.height) as f64 * dt_s,
            rng,
        );
        for _ in 0..n_bg {
            let x = rng.random_range(0..self.width) as u16;
            let y = rng.random_range(0..self.height) as u16;
            let t = rng.random_range(t0_us..t1_us);
            evs.push(Event {
                t_us: t,
                x,
                y,
                polarity: rng.random_range(0..2),
                _pad: [0; 3],
            });
        }
        for k in 0..self.hot.len() {
            let (x, y) = self.hot[k];
            for _ in 0..poisson(self.cfg.hot_pixel_rate_hz * dt_s, rng) {
                let t = rng.random_range(t0_us..t1_us);
                evs.push(Event {
                    t_us: t,
                    x,
                    y,
                    polarity: 1,
                    _pad: [0; 3],
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn quiet() -> EsimConfig {
        EsimConfig {
            contrast_sigma: 0.0,
            background_rate_hz: 0.0,
            hot_pixels: 0,
            refractory_us: 0,
            ..Default::default()
        }
    }

    #[test]
    fn a_static_scene_without_noise_produces_no_events() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let mut s = EventSensor::new(quiet(), 64, 48, &mut rng);
        let d = Disc {
            u: 20.0,
            v: 20.0,
            r: 5.0,
        };
        let mut out = vec![];
        s.step(0, 1000, Some(d), Some(d), &mut rng, &mut out);
        let first = out.len();
        out.clear();
        s.step(1000, 2000, Some(d), Some(d), &mut rng, &mut out);
        assert!(first > 0, "the ball appearing is a change");
        assert!(out.is_empty(), "no change, no events: {}", out.len());
    }

    #[test]
    fn event_count_and_times_follow_the_log_intensity_crossings() {
        // One pixel goes from background to fully covered by the ball in one step: the number
        // of ON events is floor(ln(ball/bg) / C), and event k fires where the linear ramp of
        // log intensity crosses k·C.
        let cfg = quiet();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(2);
        let mut s = EventSensor::new(cfg, 8, 8, &mut rng);
        let mut out = vec![];
        let big = Disc {
            u: 4.0,
            v: 4.0,
            r: 20.0,
        };
        s.step(0, 1000, None, Some(big), &mut rng, &mut out);
        let ramp = (cfg.ball_intensity / cfg.background_intensity).ln();
        let n = (ramp / cfg.contrast_on).floor() as usize;
        let px: Vec<&Event> = out.iter().filter(|e| e.x == 3 && e.y == 3).collect();
        assert_eq!(px.len(), n);
        for (k, e) in px.iter().enumerate() {
            let want = ((k + 1) as f64 * cfg.contrast_on / ramp * 1000.0).round() as i64;
            assert_eq!(e.t_us, want);
            assert_eq!(e.polarity, 1);
        }
        // Going back produces as many OFF events.
        out.clear();
        s.step(1000, 2000, Some(big), None, &mut rng, &mut out);
        assert_eq!(
            out.iter()
                .filter(|e| e.x == 3 && e.y == 3 && e.polarity == 0)
                .count(),
            n
        );
        assert!(out.windows(2).all(|w| w[0].t_us <= w[1].t_us), "sorted");
    }

    #[test]
    fn refractory_period_suppresses_bursts_and_noise_rate_is_as_configured() {
        let cfg = EsimConfig {
            refractory_us: 10_000,
            ..quiet()
        };
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let mut s = EventSensor::new(cfg, 8, 8, &mut rng);
        let mut out = vec![];
        s.step(
            0,
            1000,
            None,
            Some(Disc {
                u: 4.0,
                v: 4.0,
                r: 20.0,
            }),
            &mut rng,
            &mut out,
        );
        assert_eq!(out.iter().filter(|e| e.x == 3 && e.y == 3).count(), 1);

        let cfg = EsimConfig {
            background_rate_hz: 10.0,
            hot_pixels: 0,
            ..quiet()
        };
        let mut s = EventSensor::new(cfg, 100, 100, &mut rng);
        let mut out = vec![];
        for k in 0..100 {
            s.step(k * 10_000, (k + 1) * 10_000, None, None, &mut rng, &mut out);
        }
        // 10 Hz × 10⁴ pixels × 1 s = 10⁵ expected; Poisson sd ≈ 316.
        assert!((out.len() as f64 - 1e5).abs() < 2_000.0, "{}", out.len());
    }
}
