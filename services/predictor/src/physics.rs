//! Physics-baseline end-point predictor: least-squares ballistic fits plus a closed-form
//! bounce model, extrapolated to the interception column.
//!
//! Image frame: x grows to the right, y grows downwards (row index), so gravity is +y.
//!
//! The trajectory is split into flight arcs at detected bounces. Over the last few arcs
//! (`fit_arcs`) two linear least-squares problems are solved from running moments, so a step
//! costs O(1) however long the trajectory is:
//! - vertical: one gravity shared by all arcs, each arc with its own launch height and speed,
//!   `y = a_k + b_k t + ½ g t²`;
//! - horizontal: one continuous line `x = x0 + v t` (optionally `+ ½ a t²`) whose slope may
//!   jump at each bounce (tangential loss), i.e. a ramp `d_k (t − t_k)` per bounce inside the
//!   window; samples are weighted by `exp(−age / horizontal_memory_s)` because the image speed
//!   of the ball drifts along the trajectory (lens distortion, perspective) more than a constant
//!   acceleration describes.
//!
//! Defaults were chosen on the 310 field throws (see the ignored `physics_ablation` test):
//! forgetting with 0.05 s beat equal weights (t error at 90 % of the track 2.8 ms vs 4.7 ms),
//! a fitted constant horizontal acceleration hurt early predictions (t error at 50 %: 15–21 ms
//! vs 9 ms), three arcs beat one at 33 Hz, and a fitted gravity was marginally better than a
//! fixed one.
//!
//! What the physics already tells us enters as Gaussian priors (pseudo-observations weighted by
//! `noise_px² / σ²`): gravity near `gravity_px_s2`, little horizontal acceleration, and right
//! after a bounce the new arc starting at the bounce row with `−restitution ×` the impact speed.
//! The priors keep the fit well posed when an arc has only one or two samples and fade out as
//! data arrives. The fitted state at the newest sample is then flown forward in closed form,
//! bouncing at the bounce row, until x reaches the interception column.

use serde::{Deserialize, Serialize};

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use evcatch_geometry::{InterceptionLine, SetupConfig};

/// Most arcs a fit may span; bounds the size of the normal equations.
const MAX_FIT_ARCS: usize = 4;
/// Most parameters of either fit: gravity offset + (height, speed) per arc.
const MAXP: usize = 1 + 2 * MAX_FIT_ARCS;
/// Bounces simulated at most during one extrapolation (a guard; the horizon ends it first).
const MAX_SIM_BOUNCES: usize = 64;
/// Samples an arc needs (and time it must span, s) before its bounce is used to learn the row.
const LEARN_MIN_SAMPLES: usize = 6;
const LEARN_MIN_SPAN_S: f64 = 0.010;
/// Weight of the configured bounce row, in observations, against learned ones; and the most
/// observations remembered, so the estimate keeps following a camera that moves.
const LEARN_MAX_COUNT: f64 = 8.0;
/// Horizontal speeds below this (px/s) are treated as "never arrives".
const MIN_VX_PX_S: f64 = 1.0;

/// Settings of the physics predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Gravity in the image, px/s² (+y is down); unset: 9.81 m/s² × `[setup] px_per_m`.
    pub gravity_px_s2: Option<f64>,
    /// Fit gravity from the track (with `gravity_px_s2` as prior) instead of fixing it.
    pub fit_gravity: bool,
    /// Prior standard deviation of the fitted gravity, px/s².
    pub gravity_sigma_px_s2: f64,
    /// Time the fit window must span before gravity is fitted, s.
    pub gravity_fit_min_span_s: f64,
    /// Fit a constant horizontal acceleration (drag, camera tilt) with prior mean 0.
    pub fit_horizontal_accel: bool,
    /// Prior standard deviation of the horizontal acceleration, px/s².
    pub horizontal_accel_sigma_px_s2: f64,
    /// Time constant of the horizontal fit's forgetting, s (0 = equal weights): the image speed
    /// drifts along the trajectory (lens, perspective), so recent samples matter more.
    pub horizontal_memory_s: f64,
    /// Normal restitution at a bounce: v_y ← −e·v_y.
    pub restitution: f64,
    /// Prior standard deviation of the restitution (bounce to bounce spread).
    pub restitution_sigma: f64,
    /// Tangential loss at a bounce: v_x ← (1 − loss)·v_x.
    pub tangential_loss: f64,
    /// Prior standard deviation of the tangential loss.
    pub tangential_loss_sigma: f64,
    /// Row of the ball centre at a bounce, px; refined by learning. Unset: `[setup]`'s table
    /// row less one ball radius.
    pub bounce_row_px: Option<f64>,
    /// Prior standard deviation of the row at which a new arc starts, px.
    pub bounce_row_sigma_px: f64,
    /// Learn the bounce row from observed bounces (kept across `reset`).
    pub learn_bounce_row: bool,
    /// A local maximum of y counts as a bounce only within this distance of the bounce row, px.
    pub bounce_window_px: f64,
    /// y must have fallen and then risen by this much around a bounce, px (noise hysteresis).
    pub bounce_hysteresis_px: f64,
    /// Standard deviation of the track positions, px; scales the priors against the data.
    pub noise_px: f64,
    /// Flight arcs (the current one and those before it) used by the fits, 1..=4.
    pub fit_arcs: usize,
    /// Horizontal speed assumed before a fit is possible, px/s.
    pub default_vx_px_s: f64,
    /// Longest extrapolation, s; beyond it the prediction is cut off.
    pub max_horizon_s: f64,
    /// Most samples kept; older ones are dropped (half at a time).
    pub max_samples: usize,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            gravity_px_s2: None,
            fit_gravity: true,
            gravity_sigma_px_s2: 100.0,
            gravity_fit_min_span_s: 0.1,
            fit_horizontal_accel: false,
            horizontal_accel_sigma_px_s2: 200.0,
            horizontal_memory_s: 0.05,
            restitution: 0.75,
            restitution_sigma: 0.08,
            tangential_loss: 0.08,
            tangential_loss_sigma: 0.05,
            bounce_row_px: None,
            bounce_row_sigma_px: 3.0,
            learn_bounce_row: true,
            bounce_window_px: 20.0,
            bounce_hysteresis_px: 3.0,
            noise_px: 0.7,
            fit_arcs: 3,
            default_vx_px_s: 600.0,
            max_horizon_s: 5.0,
            max_samples: 4096,
        }
    }
}

impl PhysicsConfig {
    /// These settings with the values left to the lab (gravity, bounce row) filled in from
    /// `setup`: what a predictor of this lab runs, written out.
    pub fn resolved(&self, setup: &SetupConfig) -> Self {
        PhysicsConfig {
            gravity_px_s2: Some(self.gravity_px_s2.unwrap_or_else(|| setup.gravity_px_s2())),
            bounce_row_px: Some(self.bounce_row_px.unwrap_or_else(|| setup.bounce_row_px())),
            ..self.clone()
        }
    }

    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, v, lo, hi) in [
            ("gravity_px_s2", self.gravity_px_s2.unwrap_or(1e3), 1.0, 1e5),
            ("gravity_sigma_px_s2", self.gravity_sigma_px_s2, 1e-3, 1e5),
            (
                "gravity_fit_min_span_s",
                self.gravity_fit_min_span_s,
                0.0,
                100.0,
            ),
            (
                "horizontal_accel_sigma_px_s2",
                self.horizontal_accel_sigma_px_s2,
                1e-3,
                1e5,
            ),
            ("horizontal_memory_s", self.horizontal_memory_s, 0.0, 100.0),
            ("restitution", self.restitution, 0.0, 1.0),
            ("restitution_sigma", self.restitution_sigma, 1e-4, 10.0),
            ("tangential_loss", self.tangential_loss, 0.0, 0.99),
            (
                "tangential_loss_sigma",
                self.tangential_loss_sigma,
                1e-4,
                10.0,
            ),
            (
                "bounce_row_px",
                self.bounce_row_px.unwrap_or(0.0),
                -1e4,
                1e4,
            ),
            ("bounce_row_sigma_px", self.bounce_row_sigma_px, 1e-3, 1e4),
            ("bounce_window_px", self.bounce_window_px, 0.0, 1e4),
            ("bounce_hysteresis_px", self.bounce_hysteresis_px, 0.0, 1e4),
            ("noise_px", self.noise_px, 1e-3, 100.0),
            ("default_vx_px_s", self.default_vx_px_s, 1.0, 1e6),
            ("max_horizon_s", self.max_horizon_s, 1e-3, 60.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        if !(1..=MAX_FIT_ARCS).contains(&self.fit_arcs) {
            return Err((
                "fit_arcs",
                format!("{} is outside 1..={MAX_FIT_ARCS}", self.fit_arcs),
            ));
        }
        if !(16..=1_000_000).contains(&self.max_samples) {
            return Err((
                "max_samples",
                format!("{} is outside 16..=1000000", self.max_samples),
            ));
        }
        Ok(())
    }
}

/// One accepted sample; time is kept in µs so re-basing the clock is exact.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t_us: i64,
    x: f64,
    y: f64,
}

/// Running sums over an arc: Σtᵘ (u ≤ 4) and Σy·tᵘ (u ≤ 2), t in s from the origin, for the
/// vertical fit; the same with forgetting weights (Σw·tᵘ, Σw·x·tᵘ) for the horizontal fit.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    t: [f64; 5],
    y: [f64; 3],
    tw: [f64; 5],
    xw: [f64; 3],
}

impl Moments {
    fn add(&mut self, t: f64, x: f64, y: f64, w: f64) {
        let mut p = 1.0;
        for u in 0..5 {
            self.t[u] += p;
            self.tw[u] += w * p;
            if u < 3 {
                self.y[u] += y * p;
                self.xw[u] += w * x * p;
            }
            p *= t;
        }
    }

    fn decay(&mut self, f: f64) {
        self.tw
            .iter_mut()
            .chain(self.xw.iter_mut())
            .for_each(|v| *v *= f);
    }

    fn count(&self) -> f64 {
        self.t[0]
    }
}

/// What was known when an arc's opening bounce was detected; feeds the priors of the arc.
#[derive(Debug, Clone, Copy)]
struct BounceInfo {
    /// Bounce time, s from the origin.
    t_b: f64,
    /// Row the arc is assumed to start from.
    row: f64,
    /// Column at the bounce, from the previous arc's fit.
    x_b: f64,
    /// Horizontal speed arriving at the bounce.
    vx_in: f64,
    /// Vertical speed arriving at the bounce (> 0 is down), if the fit gave a downward one.
    vy_in: Option<f64>,
    /// The previous arc's vertical polynomial [c0, c1, c2] in t, for learning the row.
    old_y: [f64; 3],
    /// Whether this bounce already taught the bounce row.
    learned: bool,
}

/// A flight arc: samples from `start` up to the next arc's start.
#[derive(Debug, Clone, Copy)]
struct Arc {
    start: usize,
    m: Moments,
    bounce: Option<BounceInfo>,
}

/// The fitted motion of the current arc as polynomials in t (s from the origin).
#[derive(Debug, Clone, Copy)]
struct Fit {
    x: [f64; 3],
    y: [f64; 3],
    /// Gravity to fly on with (the fitted value, kept within a plausible band).
    g: f64,
    /// Horizontal acceleration to fly on with.
    ax: f64,
}

fn poly(c: &[f64; 3], t: f64) -> f64 {
    c[0] + t * (c[1] + t * c[2])
}

fn dpoly(c: &[f64; 3], t: f64) -> f64 {
    c[1] + 2.0 * c[2] * t
}

/// Normal equations of a small linear least-squares problem, built without allocation.
struct Normal {
    n: usize,
    a: [[f64; MAXP]; MAXP],
    r: [f64; MAXP],
}

impl Normal {
    fn new(n: usize) -> Self {
        Normal {
            n,
            a: [[0.0; MAXP]; MAXP],
            r: [0.0; MAXP],
        }
    }

    /// Adds the samples of one arc. `basis[p]` is parameter p's basis function there, as a
    /// polynomial in t (zero when the parameter does not act on the arc); `z[u]` = Σ target·tᵘ.
    fn add_arc(&mut self, basis: &[[f64; 3]; MAXP], tm: &[f64; 5], z: &[f64; 3]) {
        for (p, bp) in basis.iter().enumerate().take(self.n) {
            if bp.iter().all(|&c| c == 0.0) {
                continue;
            }
            for (q, bq) in basis.iter().enumerate().take(self.n) {
                let mut s = 0.0;
                for (u, bu) in bp.iter().enumerate() {
                    for (v, bv) in bq.iter().enumerate() {
                        s += bu * bv * tm[u + v];
                    }
                }
                self.a[p][q] += s;
            }
            self.r[p] += bp[0] * z[0] + bp[1] * z[1] + bp[2] * z[2];
        }
    }

    /// Adds the pseudo-observation Σ h_p·θ_p = z with weight w.
    fn add_prior(&mut self, h: &[(usize, f64)], z: f64, w: f64) {
        if !(w.is_finite() && w > 0.0 && z.is_finite()) {
            return;
        }
        for &(p, hp) in h {
            for &(q, hq) in h {
                self.a[p][q] += w * hp * hq;
            }
            self.r[p] += w * hp * z;
        }
    }

    /// Gaussian elimination with partial pivoting; `None` when (nearly) singular.
    fn solve(&self) -> Option<[f64; MAXP]> {
        let n = self.n;
        let mut a = self.a;
        let mut r = self.r;
        let scale = (0..n).map(|i| a[i][i].abs()).fold(0.0, f64::max);
        if !(scale.is_finite() && scale > 0.0) {
            return None;
        }
        for c in 0..n {
            let piv = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
            if a[piv][c].abs() <= 1e-12 * scale {
                return None;
            }
            a.swap(c, piv);
            r.swap(c, piv);
            let pivot_row = a[c];
            for i in c + 1..n {
                let f = a[i][c] / pivot_row[c];
                for (aij, acj) in a[i][c..n].iter_mut().zip(&pivot_row[c..n]) {
                    *aij -= f * acj;
                }
                r[i] -= f * r[c];
            }
        }
        let mut th = [0.0; MAXP];
        for c in (0..n).rev() {
            let mut s = r[c];
            for j in c + 1..n {
                s -= a[c][j] * th[j];
            }
            th[c] = s / a[c][c];
        }
        th[..n].iter().all(|v| v.is_finite()).then_some(th)
    }
}

/// Physics-baseline predictor: ballistic least-squares fits with a bounce model.
#[derive(Debug, Clone)]
pub struct PhysicsPredictor {
    cfg: PhysicsConfig,
    samples: Vec<Sample>,
    arcs: Vec<Arc>,
    /// Time origin of the fits, µs (the first kept sample).
    t0_us: i64,
    trajectory: Option<u32>,
    /// Index of the smallest y (top of flight) of the current arc, and of the largest y after it.
    apex: usize,
    peak: usize,
    last: Option<EndPoint>,
    /// Bounce row learned from observed bounces, with the number of observations behind it.
    /// Both survive `reset`: the row is a property of the camera set-up, not of one throw.
    row: f64,
    row_count: f64,
    /// The lab's interception line; samples are mirrored about it so the flight runs towards
    /// growing columns whichever way the ball travels.
    line: InterceptionLine,
    /// Gravity prior and configured bounce row, px/s² and px (the config's, else the setup's).
    gravity: f64,
    bounce_row: f64,
}

impl PhysicsPredictor {
    /// A predictor with the given settings for the lab `setup` (call `PhysicsConfig::validate`
    /// first; out-of-range values are not checked again here, but never cause a panic or a NaN).
    pub fn new(cfg: PhysicsConfig, setup: &SetupConfig) -> Self {
        let cap = cfg.max_samples.clamp(16, 1_000_000);
        let bounce_row = cfg.bounce_row_px.unwrap_or_else(|| setup.bounce_row_px());
        PhysicsPredictor {
            row: bounce_row,
            line: setup.line(),
            gravity: cfg.gravity_px_s2.unwrap_or_else(|| setup.gravity_px_s2()),
            bounce_row,
            row_count: 1.0,
            samples: Vec::with_capacity(cap),
            arcs: Vec::with_capacity(16),
            t0_us: 0,
            trajectory: None,
            apex: 0,
            peak: 0,
            last: None,
            cfg,
        }
    }

    /// The settings in use.
    pub fn config(&self) -> &PhysicsConfig {
        &self.cfg
    }

    /// The bounce row in use, px (configured, then refined by observed bounces).
    pub fn bounce_row_px(&self) -> f64 {
        self.row
    }

    /// Bounces detected in the current trajectory.
    pub fn bounces(&self) -> usize {
        self.arcs.len().saturating_sub(1)
    }

    fn ts(&self, s: &Sample) -> f64 {
        (s.t_us - self.t0_us) as f64 * 1e-6
    }

    /// Weight of a sample in the horizontal fit, relative to the newest sample.
    fn x_weight(&self, t_us: i64) -> f64 {
        let newest = self.samples.last().map_or(t_us, |s| s.t_us);
        self.x_decay((newest - t_us) as f64 * 1e-6)
    }

    /// Forgetting factor over `dt` seconds. The image speed of the ball is not constant (lens,
    /// perspective), so recent samples say more about the speed to come; floored so a long
    /// silence cannot underflow the sums to zero.
    fn x_decay(&self, dt: f64) -> f64 {
        let m = self.cfg.horizontal_memory_s;
        if m > 0.0 {
            (-dt.max(0.0) / m).exp().max(1e-30)
        } else {
            1.0
        }
    }

    fn arc_moments(&self, from: usize, end: usize) -> Moments {
        let mut m = Moments::default();
        for s in &self.samples[from..end] {
            m.add(
                (s.t_us - self.t0_us) as f64 * 1e-6,
                s.x,
                s.y,
                self.x_weight(s.t_us),
            );
        }
        m
    }

    fn rebuild_moments(&mut self, arc: usize, end: usize) {
        self.arcs[arc].m = self.arc_moments(self.arcs[arc].start, end);
    }

    fn arc_end(&self, arc: usize) -> usize {
        self.arcs
            .get(arc + 1)
            .map_or(self.samples.len(), |a| a.start)
    }

    /// Drops the older half of the history and re-bases the clock, so memory stays bounded
    /// and the moments stay well conditioned on a never-ending track.
    fn compact(&mut self) {
        let drop = self.samples.len() / 2;
        if drop == 0 {
            return;
        }
        self.samples.drain(..drop);
        let new_t0 = self.samples.first().map_or(self.t0_us, |s| s.t_us);
        let shift = (new_t0 - self.t0_us) as f64 * 1e-6;
        self.t0_us = new_t0;
        // Arcs that ended before the cut go; the one straddling it starts at the cut.
        let mut kept: Vec<Arc> = Vec::with_capacity(self.arcs.len());
        for (k, a) in self.arcs.iter().enumerate() {
            let end = self.arcs.get(k + 1).map_or(usize::MAX, |n| n.start);
            if end <= drop {
                continue;
            }
            let mut a = *a;
            a.start = a.start.saturating_sub(drop);
            if let Some(b) = a.bounce.as_mut() {
                b.t_b -= shift;
                // The stored polynomial is in the old clock; not worth re-basing.
                b.learned = true;
            }
            kept.push(a);
        }
        self.arcs = kept;
        for k in 0..self.arcs.len() {
            let end = self.arc_end(k);
            self.rebuild_moments(k, end);
        }
        self.apex = self.apex.saturating_sub(drop);
        self.peak = self.peak.saturating_sub(drop).max(self.apex);
    }

    /// Solves both fits over the last `fit_arcs` arcs; `None` when too little data.
    fn fit(&self) -> Option<Fit> {
        let c = &self.cfg;
        let k_arcs = c.fit_arcs.clamp(1, MAX_FIT_ARCS).min(self.arcs.len());
        let first = self.arcs.len() - k_arcs;
        let win = &self.arcs[first..];
        let n: f64 = win.iter().map(|a| a.m.count()).sum();
        let t_lo = self.samples.get(win[0].start).map(|s| self.ts(s))?;
        let t_hi = self.samples.last().map(|s| self.ts(s))?;
        let span = t_hi - t_lo;
        // Without priors on the first arc, its two free parameters need data that spans time.
        if n < 3.0 || span <= 0.0 {
            return None;
        }
        let sig = c.noise_px.max(1e-6);
        let g0 = self.gravity;

        // Vertical: θ = [δg?, a_0, b_0, a_1, b_1, ...]; target y − ½ g0 t².
        let fit_g = c.fit_gravity && span >= c.gravity_fit_min_span_s;
        let off = usize::from(fit_g);
        let ny = off + 2 * k_arcs;
        let mut ne = Normal::new(ny);
        for (j, a) in win.iter().enumerate() {
            let mut basis = [[0.0; 3]; MAXP];
            if fit_g {
                basis[0] = [0.0, 0.0, 0.5];
            }
            basis[off + 2 * j] = [1.0, 0.0, 0.0];
            basis[off + 2 * j + 1] = [0.0, 1.0, 0.0];
            let m = &a.m;
            let z = [
                m.y[0] - 0.5 * g0 * m.t[2],
                m.y[1] - 0.5 * g0 * m.t[3],
                m.y[2] - 0.5 * g0 * m.t[4],
            ];
            ne.add_arc(&basis, &m.t, &z);
            if let Some(b) = a.bounce {
                let tb = b.t_b;
                let (ia, ib) = (off + 2 * j, off + 2 * j + 1);
                let w_pos = (sig / c.bounce_row_sigma_px).powi(2);
                let mut h = vec_h(&[(ia, 1.0), (ib, tb)]);
                if fit_g {
                    h.push((0, 0.5 * tb * tb));
                }
                ne.add_prior(&h, b.row - 0.5 * g0 * tb * tb, w_pos);
                if let Some(vin) = b.vy_in {
                    let w_vel = (sig / (c.restitution_sigma * vin).max(1e-6)).powi(2);
                    let mut h = vec_h(&[(ib, 1.0)]);
                    if fit_g {
                        h.push((0, tb));
                    }
                    ne.add_prior(&h, -c.restitution * vin - g0 * tb, w_vel);
                }
            }
        }
        if fit_g {
            ne.add_prior(&[(0, 1.0)], 0.0, (sig / c.gravity_sigma_px_s2).powi(2));
        }
        let th_y = ne.solve()?;
        let dg = if fit_g { th_y[0] } else { 0.0 };
        let g_fit = g0 + dg;
        let last_j = k_arcs - 1;
        let y = [
            th_y[off + 2 * last_j],
            th_y[off + 2 * last_j + 1],
            0.5 * g_fit,
        ];

        // Horizontal: θ = [x0, v, a?, d_1, ...]; ramps d_k (t − t_k) for bounces in the window.
        let fit_a = c.fit_horizontal_accel;
        let offx = 2 + usize::from(fit_a);
        let nx = offx + (k_arcs - 1);
        let mut ne = Normal::new(nx);
        for (j, a) in win.iter().enumerate() {
            let mut basis = [[0.0; 3]; MAXP];
            basis[0] = [1.0, 0.0, 0.0];
            basis[1] = [0.0, 1.0, 0.0];
            if fit_a {
                basis[2] = [0.0, 0.0, 0.5];
            }
            for (k, ak) in win.iter().enumerate().take(j + 1).skip(1) {
                let tb = ak.bounce.map_or_else(|| self.arc_t0(first + k), |b| b.t_b);
                basis[offx + k - 1] = [-tb, 1.0, 0.0];
            }
            ne.add_arc(&basis, &a.m.tw, &a.m.xw);
        }
        for (k, ak) in win.iter().enumerate() {
            let Some(b) = ak.bounce else { continue };
            let w_v = (sig / (c.tangential_loss_sigma * b.vx_in.abs()).max(1e-6)).powi(2);
            if k == 0 {
                // The bounce opening the window: its state carries over from the arc before.
                let tb = b.t_b;
                let mut hp = vec_h(&[(0, 1.0), (1, tb)]);
                let mut hv = vec_h(&[(1, 1.0)]);
                if fit_a {
                    hp.push((2, 0.5 * tb * tb));
                    hv.push((2, tb));
                }
                ne.add_prior(&hp, b.x_b, (sig / c.bounce_row_sigma_px).powi(2));
                ne.add_prior(&hv, (1.0 - c.tangential_loss) * b.vx_in, w_v);
            } else {
                ne.add_prior(&[(offx + k - 1, 1.0)], -c.tangential_loss * b.vx_in, w_v);
            }
        }
        if fit_a {
            ne.add_prior(
                &[(2, 1.0)],
                0.0,
                (sig / c.horizontal_accel_sigma_px_s2).powi(2),
            );
        }
        let th_x = ne.solve()?;
        let ax = if fit_a { th_x[2] } else { 0.0 };
        let mut x = [th_x[0], th_x[1], 0.5 * ax];
        for (k, ak) in win.iter().enumerate().skip(1) {
            let tb = ak.bounce.map_or_else(|| self.arc_t0(first + k), |b| b.t_b);
            let d = th_x[offx + k - 1];
            x[0] -= d * tb;
            x[1] += d;
        }
        // Flying on with an implausible gravity would throw the prediction far off; the band
        // is wide enough for lens and tilt effects.
        let g = g_fit.clamp(0.5 * g0, 1.5 * g0);
        Some(Fit { x, y, g, ax })
    }

    fn arc_t0(&self, arc: usize) -> f64 {
        self.arcs
            .get(arc)
            .and_then(|a| self.samples.get(a.start))
            .map_or(0.0, |s| self.ts(s))
    }

    /// Looks for a bounce at the current peak after the newest sample `i` was added.
    fn detect_bounce(&mut self, i: usize) {
        let (h, window, noise) = (
            self.cfg.bounce_hysteresis_px,
            self.cfg.bounce_window_px,
            self.cfg.noise_px,
        );
        let (Some(ya), Some(yp), Some(yi)) = (
            self.samples.get(self.apex).map(|s| s.y),
            self.samples.get(self.peak).map(|s| s.y),
            self.samples.get(i).map(|s| s.y),
        ) else {
            return;
        };
        let cur = self.arcs.len() - 1;
        let start = self.arcs[cur].start;
        let p = self.peak;
        if !(p > start && p < i && yp - ya >= h && yi <= yp - h) {
            return;
        }
        // The lowest sample is only as close to the bounce row as the sampling allows: the
        // ball bounced within one interval of it, at about the speed of the steps around it
        // (10 Hz: 50 px at 500 px/s, beyond the window; at event rate a few px).
        let reach = [p - 1, p + 1]
            .iter()
            .filter_map(|&k| self.samples.get(k))
            .map(|s| (s.y - yp).abs())
            .fold(0.0, f64::max);
        if yp < self.row - window.max(reach) {
            return;
        }
        // Which side of the bounce is the peak sample on? Fit the arc without it: if that
        // parabola says the ball would be well below the peak row, the ball had already
        // bounced when the peak sample was taken.
        self.rebuild_moments(cur, p);
        let Some(old) = self.fit() else {
            let end = self.samples.len();
            self.rebuild_moments(cur, end);
            return;
        };
        let ts_p = self.ts(&self.samples[p]);
        let post = poly(&old.y, ts_p) > yp + 2.0 * noise;
        let new_start = if post { p } else { p + 1 };
        let (lo, hi) = if post {
            (self.ts(&self.samples[p - 1]), ts_p)
        } else {
            (ts_p, self.ts(&self.samples[p + 1]))
        };
        self.rebuild_moments(cur, new_start);
        let old = self.fit().unwrap_or(old);
        // Bounce time: where the incoming parabola meets the bounce row, within the samples
        // that bracket the bounce.
        let row = self.row;
        let (a2, a1, a0) = (old.y[2], old.y[1], old.y[0] - row);
        let disc = a1 * a1 - 4.0 * a2 * a0;
        let t_b = if a2 > 0.0 && disc >= 0.0 {
            (-a1 + disc.sqrt()) / (2.0 * a2)
        } else {
            ts_p
        };
        let t_b = if t_b.is_finite() {
            t_b.clamp(lo, hi)
        } else {
            ts_p
        };
        let vy = dpoly(&old.y, t_b);
        let bounce = BounceInfo {
            t_b,
            row,
            x_b: poly(&old.x, t_b),
            vx_in: dpoly(&old.x, t_b),
            vy_in: (vy > 0.0 && vy.is_finite()).then_some(vy),
            old_y: old.y,
            learned: false,
        };
        let m = self.arc_moments(new_start, self.samples.len());
        self.arcs.push(Arc {
            start: new_start,
            m,
            bounce: Some(bounce),
        });
        // Restart the apex/peak search inside the new arc.
        self.apex = new_start;
        self.peak = new_start;
        for k in new_start..self.samples.len() {
            self.track_extremes(k);
        }
    }

    fn track_extremes(&mut self, k: usize) {
        let y = self.samples[k].y;
        if y < self.samples[self.apex].y {
            self.apex = k;
            self.peak = k;
        } else if y > self.samples[self.peak].y {
            self.peak = k;
        }
    }

    /// Once the arc after a bounce has enough data, the two arcs' crossing tells the row.
    fn learn_row(&mut self, fit: &Fit) {
        if !self.cfg.learn_bounce_row {
            return;
        }
        let cur = self.arcs.len() - 1;
        let Some(b) = self.arcs[cur].bounce else {
            return;
        };
        if b.learned || self.arcs[cur].m.count() < LEARN_MIN_SAMPLES as f64 {
            return;
        }
        let span = self.samples.last().map_or(0.0, |s| self.ts(s)) - b.t_b;
        if span < LEARN_MIN_SPAN_S {
            return;
        }
        if let Some(bb) = self.arcs[cur].bounce.as_mut() {
            bb.learned = true;
        }
        let d = [
            fit.y[0] - b.old_y[0],
            fit.y[1] - b.old_y[1],
            fit.y[2] - b.old_y[2],
        ];
        let t_x = if d[2].abs() < 1e-9 {
            -d[0] / d[1]
        } else {
            let disc = d[1] * d[1] - 4.0 * d[2] * d[0];
            if disc < 0.0 {
                return;
            }
            let r1 = (-d[1] + disc.sqrt()) / (2.0 * d[2]);
            let r2 = (-d[1] - disc.sqrt()) / (2.0 * d[2]);
            if (r1 - b.t_b).abs() < (r2 - b.t_b).abs() {
                r1
            } else {
                r2
            }
        };
        if !(t_x.is_finite() && (t_x - b.t_b).abs() < 0.02) {
            return;
        }
        let row_obs = poly(&b.old_y, t_x);
        if !(row_obs.is_finite() && (row_obs - self.bounce_row).abs() <= self.cfg.bounce_window_px)
        {
            return;
        }
        self.row_count = (self.row_count + 1.0).min(LEARN_MAX_COUNT);
        self.row += (row_obs - self.row) / self.row_count;
    }

    /// The prediction before any fit is possible: straight on at the default speed.
    fn default_prediction(&self, s: &Sample) -> EndPoint {
        let dx = self.line.column_px - s.x;
        let dt = if dx > 0.0 {
            (dx / self.cfg.default_vx_px_s).min(self.cfg.max_horizon_s)
        } else {
            0.0
        };
        EndPoint {
            y_f_px: s.y,
            t_f_us: s.t_us.saturating_add(secs_to_us(dt)),
        }
    }

    /// Flies the fitted state at the newest sample forward to the interception column.
    fn extrapolate(&self, fit: &Fit, s: &Sample) -> EndPoint {
        let c = &self.cfg;
        let t_n = self.ts(s);
        let xc = self.line.column_px;
        let row = self.row;
        let g = fit.g;
        let (mut x, mut vx, ax) = (poly(&fit.x, t_n), dpoly(&fit.x, t_n), fit.ax);
        let (mut y, mut vy) = (poly(&fit.y, t_n), dpoly(&fit.y, t_n));
        if !(x.is_finite() && vx.is_finite() && y.is_finite() && vy.is_finite()) {
            return self.default_prediction(s);
        }
        if x >= xc {
            // Already across (the track may end a little past the column): step back along
            // the current arc.
            let tau = if vx > MIN_VX_PX_S {
                ((xc - x) / vx).max(-0.1)
            } else {
                0.0
            };
            let yf = (y + vy * tau + 0.5 * g * tau * tau).min(row.max(y));
            return EndPoint {
                y_f_px: yf,
                t_f_us: s.t_us.saturating_add(secs_to_us(tau)),
            };
        }
        let mut t = 0.0;
        let mut rolling = false;
        // Below this take-off speed the hop is under half a pixel: the ball rolls.
        let v_roll = (g * 1.0).sqrt();
        for _ in 0..=MAX_SIM_BOUNCES {
            let left = c.max_horizon_s - t;
            if left <= 0.0 || vx <= MIN_VX_PX_S {
                break;
            }
            let tau_x = time_to_reach(xc - x, vx, ax).unwrap_or(f64::INFINITY);
            let tau_b = if rolling {
                f64::INFINITY
            } else {
                time_to_row(row - y, vy, g)
            };
            if tau_x <= tau_b && tau_x <= left {
                let yf = if rolling {
                    row
                } else {
                    y + vy * tau_x + 0.5 * g * tau_x * tau_x
                };
                return EndPoint {
                    y_f_px: yf,
                    t_f_us: s.t_us.saturating_add(secs_to_us(t + tau_x)),
                };
            }
            if tau_b > left {
                break;
            }
            x += vx * tau_b + 0.5 * ax * tau_b * tau_b;
            vx = (vx + ax * tau_b) * (1.0 - c.tangential_loss);
            let v_imp = (vy + g * tau_b).max(0.0);
            y = row;
            vy = -c.restitution * v_imp;
            t += tau_b;
            if -vy < v_roll {
                rolling = true;
                vy = 0.0;
            }
        }
        // Never arrives within the horizon: report where the ball is at the horizon's end.
        let yf = if y.is_finite() { y.min(row) } else { s.y };
        EndPoint {
            y_f_px: yf,
            t_f_us: s.t_us.saturating_add(secs_to_us(c.max_horizon_s)),
        }
    }
}

fn vec_h(h: &[(usize, f64)]) -> Vec<(usize, f64)> {
    let mut v = Vec::with_capacity(3);
    v.extend_from_slice(h);
    v
}

fn secs_to_us(s: f64) -> i64 {
    if s.is_finite() {
        (s * 1e6).round().clamp(-1e15, 1e15) as i64
    } else {
        0
    }
}

/// First τ ≥ 0 with vx·τ + ½·ax·τ² = dx (dx > 0), or `None` if the ball stops short.
fn time_to_reach(dx: f64, vx: f64, ax: f64) -> Option<f64> {
    if dx <= 0.0 {
        return Some(0.0);
    }
    if ax.abs() < 1e-9 {
        return (vx > 0.0).then(|| dx / vx);
    }
    let disc = vx * vx + 2.0 * ax * dx;
    if disc < 0.0 {
        return None;
    }
    // The numerically stable form of the smaller positive root.
    let tau = 2.0 * dx / (vx + disc.sqrt());
    (tau.is_finite() && tau >= 0.0).then_some(tau)
}

/// Time until the centre, now `dy` above the row (dy = row − y) and moving at vy (down > 0),
/// comes down onto the row; 0 if it is at or below the row and moving down.
fn time_to_row(dy: f64, vy: f64, g: f64) -> f64 {
    // ½gτ² + vyτ − dy = 0; the later root is the downward crossing.
    let disc = vy * vy + 2.0 * g * dy;
    if disc < 0.0 {
        return 0.0;
    }
    let tau = (-vy + disc.sqrt()) / g;
    if tau.is_finite() { tau.max(0.0) } else { 0.0 }
}

impl EndPointPredictor for PhysicsPredictor {
    fn reset(&mut self) {
        self.samples.clear();
        self.arcs.clear();
        self.trajectory = None;
        self.apex = 0;
        self.peak = 0;
        self.last = None;
    }

    fn step(&mut self, s: &TrackInput) -> EndPoint {
        if self.trajectory.is_some_and(|id| id != s.trajectory) {
            self.reset();
        }
        let fallback = |me: &Self| {
            me.last.unwrap_or(EndPoint {
                y_f_px: if s.y_px.is_finite() { s.y_px } else { me.row },
                t_f_us: s.t_us,
            })
        };
        if !(s.x_px.is_finite() && s.y_px.is_finite()) {
            return fallback(self);
        }
        if self.samples.last().is_some_and(|l| s.t_us < l.t_us) {
            return fallback(self);
        }
        self.trajectory = Some(s.trajectory);
        if self.samples.len() >= self.cfg.max_samples.max(16) {
            self.compact();
        }
        let smp = Sample {
            t_us: s.t_us,
            x: self.line.forward_x(s.x_px),
            y: s.y_px,
        };
        if self.samples.is_empty() {
            self.t0_us = s.t_us;
            self.arcs.clear();
            self.arcs.push(Arc {
                start: 0,
                m: Moments::default(),
                bounce: None,
            });
            self.apex = 0;
            self.peak = 0;
        }
        let f = self.x_decay(
            self.samples
                .last()
                .map_or(0.0, |l| (smp.t_us - l.t_us) as f64 * 1e-6),
        );
        self.arcs.iter_mut().for_each(|a| a.m.decay(f));
        self.samples.push(smp);
        let i = self.samples.len() - 1;
        let t = self.ts(&smp);
        if let Some(a) = self.arcs.last_mut() {
            a.m.add(t, smp.x, smp.y, 1.0);
        }
        self.track_extremes(i);
        self.detect_bounce(i);
        let ep = match self.fit() {
            Some(f) => {
                self.learn_row(&f);
                self.extrapolate(&f, &smp)
            }
            None => self.default_prediction(&smp),
        };
        let ep = if ep.y_f_px.is_finite() {
            ep
        } else {
            self.default_prediction(&smp)
        };
        self.last = Some(ep);
        ep
    }

    fn model_id(&self) -> u64 {
        0
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A throw in closed form: ballistic arcs without drag, bounces at `row`.
    #[derive(Clone)]
    struct Throw {
        x0: f64,
        y0: f64,
        vx: f64,
        vy: f64,
        g: f64,
        row: f64,
        /// Restitution of the 1st, 2nd, … bounce.
        e: Vec<f64>,
        loss: f64,
    }

    #[derive(Clone, Copy)]
    struct State {
        t: f64,
        x: f64,
        y: f64,
        vx: f64,
        vy: f64,
    }

    impl Throw {
        /// The analytic arcs: start state of each arc, in order.
        fn arcs(&self) -> Vec<State> {
            let mut out = vec![State {
                t: 0.0,
                x: self.x0,
                y: self.y0,
                vx: self.vx,
                vy: self.vy,
            }];
            for &e in &self.e {
                let s = *out.last().unwrap();
                let tau = (-s.vy + (s.vy * s.vy + 2.0 * self.g * (self.row - s.y)).sqrt()) / self.g;
                let vy_imp = s.vy + self.g * tau;
                out.push(State {
                    t: s.t + tau,
                    x: s.x + s.vx * tau,
                    y: self.row,
                    vx: s.vx * (1.0 - self.loss),
                    vy: -e * vy_imp,
                });
            }
            out
        }

        fn at(&self, t: f64) -> (f64, f64) {
            let arcs = self.arcs();
            let s = arcs
                .iter()
                .rev()
                .find(|a| a.t <= t)
                .copied()
                .unwrap_or(arcs[0]);
            let tau = t - s.t;
            (
                s.x + s.vx * tau,
                s.y + s.vy * tau + 0.5 * self.g * tau * tau,
            )
        }

        /// Time (s) and row where the centre crosses column `xc`.
        fn crossing(&self, xc: f64) -> (f64, f64) {
            let arcs = self.arcs();
            for (k, s) in arcs.iter().enumerate() {
                let tau = (xc - s.x) / s.vx;
                let end = arcs.get(k + 1).map_or(f64::INFINITY, |n| n.t);
                if s.t + tau <= end {
                    return (s.t + tau, s.y + s.vy * tau + 0.5 * self.g * tau * tau);
                }
            }
            unreachable!()
        }

        /// Samples every `step_px` of motion (dense search), ending at the crossing.
        fn spatial(&self, step_px: f64, xc: f64) -> Vec<(f64, f64, f64)> {
            let (t_end, _) = self.crossing(xc);
            let mut out = Vec::new();
            let (mut lx, mut ly) = self.at(0.0);
            out.push((0.0, lx, ly));
            let mut t = 0.0;
            while t < t_end {
                t = (t + 10e-6).min(t_end);
                let (x, y) = self.at(t);
                if ((x - lx).powi(2) + (y - ly).powi(2)).sqrt() >= step_px || t >= t_end {
                    out.push((t, x, y));
                    (lx, ly) = (x, y);
                }
            }
            out
        }

        fn periodic(&self, dt: f64, xc: f64) -> Vec<(f64, f64, f64)> {
            let (t_end, _) = self.crossing(xc);
            let n = (t_end / dt) as usize;
            (0..=n)
                .map(|k| k as f64 * dt)
                .map(|t| (t, self.at(t).0, self.at(t).1))
                .collect()
        }
    }

    /// Deterministic uniform noise in [−a, a].
    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self, a: f64) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * a
        }
    }

    const T0_US: i64 = 1_000_000;

    fn input(traj: u32, t_s: f64, prev: Option<i64>, x: f64, y: f64) -> TrackInput {
        let t_us = T0_US + (t_s * 1e6).round() as i64;
        TrackInput {
            trajectory: traj,
            t_us,
            dt_us: prev.map_or(0, |p| t_us - p),
            x_px: x,
            y_px: y,
            sampling: ipc_schema::Sampling::Events,
        }
    }

    /// Feeds the samples, returning every prediction.
    fn run(p: &mut PhysicsPredictor, samples: &[(f64, f64, f64)]) -> Vec<EndPoint> {
        let mut prev = None;
        samples
            .iter()
            .map(|&(t, x, y)| {
                let s = input(1, t, prev, x, y);
                prev = Some(s.t_us);
                p.step(&s)
            })
            .collect()
    }

    fn one_bounce() -> Throw {
        // Launched up from row 100; bounces at ≈ 0.29 s near x 180; crosses x 290 rising.
        Throw {
            x0: 0.0,
            y0: 100.0,
            vx: 600.0,
            vy: -150.0,
            g: 1962.0,
            row: 217.0,
            e: vec![0.8],
            loss: 0.1,
        }
    }

    fn errors(ep: &EndPoint, truth: (f64, f64)) -> (f64, f64) {
        (
            (ep.y_f_px - truth.1).abs(),
            ((ep.t_f_us - T0_US) as f64 * 1e-6 - truth.0).abs(),
        )
    }

    #[test]
    fn physics_noiseless_one_bounce_matches_closed_form() {
        let th = one_bounce();
        let truth = th.crossing(290.0);
        let samples = th.spatial(2.0, 290.0);
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        let eps = run(&mut p, &samples);
        assert_eq!(p.bounces(), 1);
        // From 30 ms after the bounce on, the arc in flight determines the answer.
        let t_b = th.arcs()[1].t;
        for (k, ep) in eps
            .iter()
            .enumerate()
            .filter(|(k, _)| samples[*k].0 > t_b + 0.03)
        {
            let (ey, et) = errors(ep, truth);
            assert!(
                ey < 1.0 && et < 2e-3,
                "sample {k}: y error {ey:.3} px, t error {:.3} ms",
                et * 1e3
            );
        }
        // Before the bounce the prediction rests on the bounce model, still close here
        // because the priors are near the truth.
        let before = eps
            .iter()
            .zip(&samples)
            .rfind(|(_, s)| s.0 < t_b - 0.02)
            .unwrap()
            .0;
        let (ey, et) = errors(before, truth);
        assert!(
            ey < 15.0 && et < 5e-3,
            "before the bounce: {ey:.2} px, {:.2} ms",
            et * 1e3
        );
    }

    /// At 10 Hz the samples around a bounce are 50 ms from it: the lowest one is 25 px above
    /// the bounce row, beyond the 20 px window, yet the ball bounced. The bounce must be found
    /// (the window reaches as far as the ball moves between samples) and the arc after it
    /// predict the closed-form crossing.
    #[test]
    fn physics_sparse_sampling_finds_a_bounce_far_from_the_row() {
        let th = Throw {
            x0: 0.0,
            y0: 100.0,
            vx: 350.0,
            vy: -181.4,
            g: 1962.0,
            row: 217.0,
            e: vec![0.8],
            loss: 0.1,
        };
        let t_b = th.arcs()[1].t;
        assert!((t_b - 0.45).abs() < 2e-3, "bounce at {t_b}");
        let truth = th.crossing(290.0);
        let samples = th.periodic(0.1, 290.0);
        let lowest = samples.iter().map(|s| s.2).fold(f64::MIN, f64::max);
        let cfg = PhysicsConfig::default();
        assert!(
            lowest < 217.0 - cfg.bounce_window_px,
            "lowest sample at {lowest}"
        );
        let mut p = PhysicsPredictor::new(cfg, &SetupConfig::default());
        let eps = run(&mut p, &samples);
        assert_eq!(p.bounces(), 1);
        let (ey, et) = errors(eps.last().expect("predictions"), truth);
        assert!(ey < 2.0 && et < 5e-3, "{ey:.2} px, {:.2} ms", et * 1e3);
    }

    /// The same closed-form flight seen by a camera on the other side of the table (columns
    /// mirrored, the line at the mirrored column 14 of a 304-px sensor), with the table row and
    /// scale of the setup: the answers must be those of the left-to-right lab.
    #[test]
    fn physics_right_to_left_is_the_mirror_of_left_to_right() {
        let th = one_bounce();
        let truth = th.crossing(290.0);
        let samples = th.spatial(2.0, 290.0);
        let mut ltr = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        let rtl_setup = SetupConfig {
            interception_x_px: 14.0,
            direction: evcatch_geometry::Direction::RightToLeft,
            ..SetupConfig::default()
        };
        let mut rtl = PhysicsPredictor::new(PhysicsConfig::default(), &rtl_setup);
        let mirrored: Vec<(f64, f64, f64)> =
            samples.iter().map(|&(t, x, y)| (t, 304.0 - x, y)).collect();
        let a = run(&mut ltr, &samples);
        let b = run(&mut rtl, &mirrored);
        assert_eq!(rtl.bounces(), 1);
        for (k, (ea, eb)) in a.iter().zip(&b).enumerate() {
            assert!(
                (ea.y_f_px - eb.y_f_px).abs() < 1e-6 && (ea.t_f_us - eb.t_f_us).abs() <= 1,
                "sample {k}: {ea:?} vs {eb:?}"
            );
        }
        let (ey, _) = errors(b.last().expect("answers"), truth);
        assert!(ey < 1.0, "last answer {ey:.2} px off the closed form");
    }

    #[test]
    fn physics_noisy_spatial_sampling_converges() {
        let th = one_bounce();
        let truth = th.crossing(290.0);
        let mut noise = Lcg(7);
        let samples: Vec<_> = th
            .spatial(2.0, 290.0)
            .into_iter()
            .map(|(t, x, y)| (t, x + noise.uniform(0.7), y + noise.uniform(0.7)))
            .collect();
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        let eps = run(&mut p, &samples);
        let n = eps.len();
        let err_at = |f: f64| errors(&eps[((f * n as f64) as usize).min(n - 1)], truth);
        let (e25, e50, e75, e90) = (err_at(0.25), err_at(0.5), err_at(0.75), err_at(0.9));
        println!(
            "noisy one bounce: y err 25/50/75/90 % = {:.2} {:.2} {:.2} {:.2} px",
            e25.0, e50.0, e75.0, e90.0
        );
        assert!(e75.0 < 3.0 && e75.1 < 3e-3, "at 75 %: {:?}", e75);
        assert!(e90.0 < 2.0, "at 90 %: {:?}", e90);
        // Errors shrink as the trajectory progresses (mean over quarters, robust to noise).
        let q = |a: f64, b: f64| {
            let r = &eps[(a * n as f64) as usize..(b * n as f64) as usize];
            r.iter().map(|e| errors(e, truth).0).sum::<f64>() / r.len() as f64
        };
        let (q1, q4) = (q(0.0, 0.25), q(0.75, 1.0));
        assert!(
            q4 < q1 && q4 < 2.0,
            "first quarter {q1:.2} px, last quarter {q4:.2} px"
        );
    }

    #[test]
    fn physics_two_bounces() {
        // A slow, low throw that bounces twice before the column.
        let th = Throw {
            x0: 0.0,
            y0: 150.0,
            vx: 400.0,
            vy: 0.0,
            g: 1962.0,
            row: 217.0,
            e: vec![0.7, 0.7],
            loss: 0.06,
        };
        let arcs = th.arcs();
        let truth = th.crossing(290.0);
        assert!(
            arcs[2].x < 290.0 && truth.1 < 217.0,
            "the test throw must bounce twice, not three times, first"
        );
        for (name, samples) in [
            ("spatial", th.spatial(2.0, 290.0)),
            ("33 Hz", th.periodic(1.0 / 33.0, 290.0)),
        ] {
            let mut noise = Lcg(3);
            let samples: Vec<_> = samples
                .into_iter()
                .map(|(t, x, y)| (t, x + noise.uniform(0.5), y + noise.uniform(0.5)))
                .collect();
            let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
            let eps = run(&mut p, &samples);
            let k = samples.iter().position(|s| s.0 > arcs[2].t + 0.05).unwrap();
            let (ey, et) = errors(&eps[k], truth);
            println!(
                "two bounces, {name}: {} bounces seen, after the 2nd: {ey:.2} px, {:.2} ms",
                p.bounces(),
                et * 1e3
            );
            assert_eq!(p.bounces(), 2, "{name}");
            assert!(
                ey < 3.0 && et < 4e-3,
                "{name}: {ey:.2} px, {:.2} ms",
                et * 1e3
            );
        }
    }

    #[test]
    fn physics_bad_input_gives_finite_output() {
        let finite = |e: EndPoint| e.y_f_px.is_finite();
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        // NaN / inf before anything valid.
        assert!(finite(p.step(&TrackInput {
            trajectory: 1,
            t_us: 0,
            dt_us: 0,
            x_px: f64::NAN,
            y_px: 1.0,
            sampling: ipc_schema::Sampling::Events,
        })));
        assert!(finite(p.step(&TrackInput {
            trajectory: 1,
            t_us: 0,
            dt_us: 0,
            x_px: 1.0,
            y_px: f64::INFINITY,
            sampling: ipc_schema::Sampling::Events,
        })));
        // A single sample: straight on at the default speed.
        let e = p.step(&TrackInput {
            trajectory: 1,
            t_us: 1000,
            dt_us: 0,
            x_px: 50.0,
            y_px: 100.0,
            sampling: ipc_schema::Sampling::Events,
        });
        assert_eq!(e.y_f_px, 100.0);
        assert_eq!(e.t_f_us, 1000 + (240.0 / 600.0 * 1e6) as i64);
        // Time going backwards and NaN are skipped: the previous prediction comes back.
        assert_eq!(
            p.step(&TrackInput {
                trajectory: 1,
                t_us: 500,
                dt_us: -500,
                x_px: 60.0,
                y_px: 100.0,
                sampling: ipc_schema::Sampling::Events,
            }),
            e
        );
        assert_eq!(
            p.step(&TrackInput {
                trajectory: 1,
                t_us: 2000,
                dt_us: 0,
                x_px: f64::NAN,
                y_px: 100.0,
                sampling: ipc_schema::Sampling::Events,
            }),
            e
        );
        // All samples at the same time: zero span, no fit, no panic.
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        for k in 0..50 {
            let e = p.step(&TrackInput {
                trajectory: 2,
                t_us: 7,
                dt_us: 0,
                x_px: k as f64,
                y_px: 200.0 + k as f64,
                sampling: ipc_schema::Sampling::Events,
            });
            assert!(finite(e) && (7..=7 + 5_000_000).contains(&e.t_f_us));
        }
        // Garbage of every kind, mixed with valid but wild values.
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        let mut r = Lcg(11);
        let mut t = 0i64;
        for k in 0..3000 {
            t += (r.uniform(2000.0) + 1000.0) as i64;
            let v = match k % 7 {
                0 => f64::NAN,
                1 => 1e300,
                2 => -1e9,
                _ => r.uniform(400.0),
            };
            let e = p.step(&TrackInput {
                trajectory: 3,
                t_us: t,
                dt_us: 0,
                x_px: r.uniform(300.0) + 150.0,
                y_px: v,
                sampling: ipc_schema::Sampling::Events,
            });
            assert!(finite(e), "step {k}");
        }
        // A ball moving left never arrives: the horizon caps the answer.
        let mut p = PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default());
        let mut e = EndPoint {
            y_f_px: 0.0,
            t_f_us: 0,
        };
        for k in 0..20 {
            e = p.step(&TrackInput {
                trajectory: 4,
                t_us: k * 3000,
                dt_us: 3000,
                x_px: 100.0 - k as f64,
                y_px: 100.0,
                sampling: ipc_schema::Sampling::Events,
            });
        }
        assert!(finite(e) && e.t_f_us <= 19 * 3000 + 5_000_000);
    }

    #[test]
    fn physics_long_run_is_bounded() {
        let cfg = PhysicsConfig::default();
        let cap = cfg.max_samples;
        let mut p = PhysicsPredictor::new(cfg, &SetupConfig::default());
        let mut r = Lcg(5);
        let started = std::time::Instant::now();
        // A ball bouncing in place, slowly drifting right: 10,000 samples at 1 ms.
        for k in 0..10_000i64 {
            let t = k as f64 * 1e-3;
            let phase = (t % 0.4) - 0.2;
            let y = 217.0 - 40.0 + 0.5 * 1962.0 * phase * phase + r.uniform(0.7);
            let e = p.step(&TrackInput {
                trajectory: 9,
                t_us: k * 1000,
                dt_us: 1000,
                x_px: 10.0 + t,
                y_px: y,
                sampling: ipc_schema::Sampling::Events,
            });
            assert!(e.y_f_px.is_finite());
            assert!(p.samples.len() <= cap && p.samples.capacity() <= cap.next_power_of_two());
        }
        assert!(p.arcs.len() < 100, "{} arcs", p.arcs.len());
        assert!(
            started.elapsed().as_secs_f64() < 20.0,
            "took {:?}",
            started.elapsed()
        );
    }

    #[test]
    fn physics_config_defaults_validate_and_deserialize() {
        assert!(PhysicsConfig::default().validate().is_ok());
        let c: PhysicsConfig = serde_json::from_str(r#"{"restitution": 0.8}"#).unwrap();
        assert_eq!(c.restitution, 0.8);
        assert!(serde_json::from_str::<PhysicsConfig>(r#"{"restitutoin": 0.8}"#).is_err());
        let bad = PhysicsConfig {
            fit_arcs: 9,
            ..PhysicsConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().0, "fit_arcs");
        let bad = PhysicsConfig {
            noise_px: f64::NAN,
            ..PhysicsConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().0, "noise_px");
        assert_eq!(
            PhysicsPredictor::new(PhysicsConfig::default(), &SetupConfig::default()).model_id(),
            0
        );
    }

    /// One throw of a field recording: samples and its true crossing.
    struct FieldThrow {
        samples: Vec<(i64, f64, f64)>,
        t_cross_us: i64,
        y_cross: f64,
    }

    fn read_csv(path: &std::path::Path) -> Option<Vec<Vec<f64>>> {
        let text = std::fs::read_to_string(path).ok()?;
        Some(
            text.lines()
                .skip(1)
                .filter(|l| !l.trim().is_empty())
                .map(|l| l.split(',').filter_map(|v| v.trim().parse().ok()).collect())
                .collect(),
        )
    }

    /// Sessions of throws from `field-NN.{track,truth}.csv`, or `None` if the folder is missing.
    fn field_sessions() -> Option<Vec<Vec<FieldThrow>>> {
        let dir = std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../shared/field/recordings"
        ));
        if !dir.is_dir() {
            return None;
        }
        let mut sessions = Vec::new();
        for n in 0..100 {
            let Some(track) = read_csv(&dir.join(format!("field-{n:02}.track.csv"))) else {
                continue;
            };
            let Some(truth) = read_csv(&dir.join(format!("field-{n:02}.truth.csv"))) else {
                continue;
            };
            let throws = truth
                .iter()
                .filter(|r| r.len() >= 4)
                .map(|r| FieldThrow {
                    samples: track
                        .iter()
                        .filter(|s| s.len() >= 4 && s[0] == r[0])
                        .map(|s| (s[1] as i64, s[2], s[3]))
                        .collect(),
                    t_cross_us: r[2] as i64,
                    y_cross: r[3],
                })
                .filter(|t| !t.samples.is_empty())
                .collect();
            sessions.push(throws);
        }
        Some(sessions)
    }

    const FRACTIONS: [f64; 4] = [0.25, 0.5, 0.75, 0.9];

    /// Mean |y error| (px) and |t error| (ms) at each fraction of the samples, and throw count.
    fn field_errors(
        sessions: &[Vec<FieldThrow>],
        cfg: &PhysicsConfig,
        noise_px: f64,
        period_us: i64,
    ) -> ([f64; 4], [f64; 4], usize) {
        let (mut ey, mut et, mut n) = ([0.0; 4], [0.0; 4], 0);
        let mut r = Lcg(42);
        for session in sessions {
            // One predictor per session: the learned bounce row carries from throw to throw.
            let mut p = PhysicsPredictor::new(cfg.clone(), &SetupConfig::default());
            for (id, th) in session.iter().enumerate() {
                p.reset();
                // Optionally thin the track to one sample per `period_us` (a frame-rate tracker).
                let mut kept: Vec<(i64, f64, f64)> = Vec::new();
                for &s in &th.samples {
                    if kept.last().is_none_or(|l| s.0 - l.0 >= period_us) {
                        kept.push(s);
                    }
                }
                let th = FieldThrow {
                    samples: kept,
                    t_cross_us: th.t_cross_us,
                    y_cross: th.y_cross,
                };
                let len = th.samples.len();
                let at: Vec<usize> = FRACTIONS
                    .iter()
                    .map(|f| ((f * len as f64).ceil() as usize).clamp(1, len) - 1)
                    .collect();
                let mut prev = None;
                for (k, &(t, x, y)) in th.samples.iter().enumerate() {
                    let (x, y) = (x + r.uniform(noise_px), y + r.uniform(noise_px));
                    let e = p.step(&TrackInput {
                        trajectory: id as u32,
                        t_us: t,
                        dt_us: prev.map_or(0, |p| t - p),
                        x_px: x,
                        y_px: y,
                        sampling: ipc_schema::Sampling::Events,
                    });
                    prev = Some(t);
                    for (j, &a) in at.iter().enumerate() {
                        if a == k {
                            ey[j] += (e.y_f_px - th.y_cross).abs();
                            et[j] += (e.t_f_us - th.t_cross_us).abs() as f64 * 1e-3;
                        }
                    }
                }
                n += 1;
            }
        }
        let n_f = n.max(1) as f64;
        (ey.map(|v| v / n_f), et.map(|v| v / n_f), n)
    }

    #[test]
    fn physics_field_recordings() {
        let Some(sessions) = field_sessions() else {
            println!("skipped: no field recordings folder");
            return;
        };
        let (ey, et, n) = field_errors(&sessions, &PhysicsConfig::default(), 0.0, 0);
        println!("field, {n} throws: mean |y_F − y_cross| px, |t_F − t_cross| ms");
        for (j, f) in FRACTIONS.iter().enumerate() {
            println!(
                "  at {:>2.0} %: {:6.2} px {:7.2} ms",
                f * 100.0,
                ey[j],
                et[j]
            );
        }
        assert!(n > 0);
        assert!(ey.iter().chain(&et).all(|v| v.is_finite()));
        assert!(
            ey[3] < 10.0 && et[3] < 20.0,
            "at 90 %: {:.2} px, {:.2} ms",
            ey[3],
            et[3]
        );
    }

    /// The measurements behind the defaults: `cargo test -p evcatch-predictor physics_ablation
    /// -- --ignored --nocapture`.
    #[test]
    #[ignore = "measurement, not a check"]
    fn physics_ablation() {
        let Some(sessions) = field_sessions() else {
            println!("skipped: no field recordings folder");
            return;
        };
        let d = PhysicsConfig::default();
        let variants: Vec<(&str, PhysicsConfig)> = vec![
            ("default", d.clone()),
            (
                "fixed gravity",
                PhysicsConfig {
                    fit_gravity: false,
                    ..d.clone()
                },
            ),
            (
                "equal x weights",
                PhysicsConfig {
                    horizontal_memory_s: 0.0,
                    ..d.clone()
                },
            ),
            (
                "x memory 0.03 s",
                PhysicsConfig {
                    horizontal_memory_s: 0.03,
                    ..d.clone()
                },
            ),
            (
                "x memory 0.1 s",
                PhysicsConfig {
                    horizontal_memory_s: 0.1,
                    ..d.clone()
                },
            ),
            (
                "x accel, sigma 30",
                PhysicsConfig {
                    fit_horizontal_accel: true,
                    horizontal_accel_sigma_px_s2: 30.0,
                    ..d.clone()
                },
            ),
            (
                "x accel, sigma 200",
                PhysicsConfig {
                    fit_horizontal_accel: true,
                    ..d.clone()
                },
            ),
            (
                "x accel, equal weights",
                PhysicsConfig {
                    fit_horizontal_accel: true,
                    horizontal_memory_s: 0.0,
                    ..d.clone()
                },
            ),
            (
                "fit_arcs 1",
                PhysicsConfig {
                    fit_arcs: 1,
                    ..d.clone()
                },
            ),
            (
                "fit_arcs 2",
                PhysicsConfig {
                    fit_arcs: 2,
                    ..d.clone()
                },
            ),
            (
                "no row learning",
                PhysicsConfig {
                    learn_bounce_row: false,
                    ..d.clone()
                },
            ),
            (
                "tangential loss 0.05",
                PhysicsConfig {
                    tangential_loss: 0.05,
                    ..d.clone()
                },
            ),
        ];
        for (noise, period) in [(0.0, 0), (0.7, 0), (0.7, 30_000)] {
            println!(
                "field tracks + uniform ±{noise} px noise, period {period} µs: y px at 25/50/75/90 % | t ms"
            );
            for (name, cfg) in &variants {
                let (ey, et, _) = field_errors(&sessions, cfg, noise, period);
                println!(
                    "  {name:<22} {:6.2} {:6.2} {:6.2} {:6.2} | {:6.2} {:6.2} {:6.2} {:6.2}",
                    ey[0], ey[1], ey[2], ey[3], et[0], et[1], et[2], et[3]
                );
            }
        }
    }
}
