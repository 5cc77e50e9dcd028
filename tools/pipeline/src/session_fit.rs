//! What a lab's recorded throws say about its geometry and its bounces: the core of `evcatch
//! setup`. From full-rate ball tracks (one per throw, in flight order, in image pixels) it
//! finds each flight arc between bounces, fits each arc's parabola (the vertical motion) and
//! line (the horizontal one), and reads off the image gravity (and so the scale, since gravity
//! is 9.81 m/s²), the row where the ball bounces (and so the table row), the restitution and
//! the tangential loss of each bounce, as mean and spread.
//!
//! Pure and deterministic; tested against throws flown in closed form.

use evcatch_geometry::setup::GRAVITY_MPS2;

/// One position of a track: time (µs), column and row (px).
pub type TrackPoint3 = (i64, f64, f64);

/// A fitted flight arc: `y = a + b·t + c·t²` and `x = p + q·t`, t in s from `t0_us`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcFit {
    /// Time origin, µs.
    pub t0_us: i64,
    /// First and last sample times, µs.
    pub span_us: (i64, i64),
    /// Vertical polynomial [a, b, c].
    pub y: [f64; 3],
    /// Horizontal line [p, q].
    pub x: [f64; 2],
    /// Samples fitted.
    pub n: usize,
    /// RMS residual of the vertical fit, px.
    pub rms_px: f64,
}

impl ArcFit {
    fn t(&self, t_us: i64) -> f64 {
        (t_us - self.t0_us) as f64 * 1e-6
    }
    /// Row at `t_us`.
    pub fn y_at(&self, t_us: i64) -> f64 {
        let t = self.t(t_us);
        self.y[0] + t * (self.y[1] + t * self.y[2])
    }
    /// Vertical speed at `t_us`, px/s (+ is down).
    pub fn vy_at(&self, t_us: i64) -> f64 {
        self.y[1] + 2.0 * self.y[2] * self.t(t_us)
    }
    /// Image gravity of the arc, px/s².
    pub fn gravity(&self) -> f64 {
        2.0 * self.y[2]
    }
}

/// One bounce between two fitted arcs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BounceFit {
    /// When the two parabolas meet, µs.
    pub t_us: i64,
    /// Row of the ball centre there, px.
    pub row_px: f64,
    /// −v_out / v_in of the vertical speed.
    pub restitution: f64,
    /// 1 − |v_x out| / |v_x in|.
    pub tangential_loss: f64,
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub sd: f64,
    /// Values behind it.
    pub n: usize,
}

impl Spread {
    fn of(v: &[f64]) -> Option<Spread> {
        if v.is_empty() {
            return None;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        Some(Spread {
            mean: m,
            sd,
            n: v.len(),
        })
    }
}

/// What a session says.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SessionFit {
    /// Image gravity, px/s² (median over arcs).
    pub gravity_px_s2: f64,
    /// Image scale, px/m: gravity over 9.81 m/s².
    pub px_per_m: f64,
    /// Row of the ball centre at a bounce, px (median over bounces).
    pub bounce_row_px: f64,
    /// Restitution of the bounces.
    pub restitution: Spread,
    /// Tangential loss of the bounces.
    pub tangential_loss: Spread,
    /// Arcs and bounces used.
    pub arcs: usize,
    /// Bounces used.
    pub bounces: usize,
}

/// Why a session says too little.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few arcs long enough to fit.
    #[error("only {0} flight arcs long enough to fit a parabola (need at least 3)")]
    TooFewArcs(usize),
    /// No bounce seen between two fitted arcs.
    #[error("no bounce was seen between two fitted flight arcs")]
    NoBounce,
}

/// Shortest arc fitted, s, and fewest samples.
const MIN_ARC_S: f64 = 0.06;
const MIN_ARC_SAMPLES: usize = 12;
/// Samples dropped on either side of a bounce (the tracker's centroid lags through it), s.
const BOUNCE_GUARD_S: f64 = 0.012;

/// Least squares of `y` on [1, t, t²] (`deg` = 2) or [1, t] (`deg` = 1); `None` if singular.
fn polyfit(ts: &[f64], ys: &[f64], deg: usize) -> Option<[f64; 3]> {
    let k = deg + 1;
    // The normal equations, augmented with the right-hand side in column 3.
    let mut a = [[0.0f64; 4]; 3];
    for (&t, &y) in ts.iter().zip(ys) {
        let p = [1.0, t, t * t, y];
        for (row, &pi) in a.iter_mut().zip(&p).take(k) {
            for (cell, &pj) in row.iter_mut().zip(&p).take(k) {
                *cell += pi * pj;
            }
            row[3] += pi * y;
        }
    }
    // Gauss–Jordan with partial pivoting.
    for c in 0..k {
        let piv = (c..k).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, piv);
        let pivot = a[c];
        for (r, row) in a.iter_mut().enumerate().take(k) {
            if r != c {
                let f = row[c] / pivot[c];
                for (x, p) in row.iter_mut().zip(&pivot).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut out = [0.0; 3];
    for (i, (o, row)) in out.iter_mut().zip(&a).enumerate().take(k) {
        *o = row[3] / row[i];
    }
    Some(out)
}

/// Indices where a track bounces: a row maximum where the vertical motion turns from down to
/// up within a few samples, sharply (a parabola's apex turns the other way and smoothly).
pub fn bounce_indices(track: &[TrackPoint3]) -> Vec<usize> {
    let n = track.len();
    let mut out = vec![];
    if n < 5 {
        return out;
    }
    // Vertical speed over ~8 ms on either side.
    let speed = |from: usize, to: usize| {
        let dt = (track[to].0 - track[from].0) as f64 * 1e-6;
        if dt > 0.0 {
            (track[to].2 - track[from].2) / dt
        } else {
            0.0
        }
    };
    let w_us = 8_000;
    let mut i = 1;
    while i + 1 < n {
        let is_max = track[i].2 >= track[i - 1].2 && track[i].2 >= track[i + 1].2;
        if is_max {
            let before = (0..i).rev().find(|&k| track[i].0 - track[k].0 >= w_us);
            let after = (i + 1..n).find(|&k| track[k].0 - track[i].0 >= w_us);
            if let (Some(b), Some(a)) = (before, after) {
                let (vin, vout) = (speed(b, i), speed(i, a));
                // Down fast, then up fast: at least 100 px/s either way (a parabola's top
                // passes through 0 smoothly; this is a row maximum with a kink).
                if vin > 100.0 && vout < -100.0 {
                    out.push(i);
                    i = a;
                    continue;
                }
            }
        }
        i += 1;
    }
    out
}

/// Fits the arcs of one track, split at its bounces (an arc too short to fit is `None`).
pub fn fit_arcs(track: &[TrackPoint3]) -> Vec<Option<ArcFit>> {
    let bounces = bounce_indices(track);
    let mut edges = vec![0usize];
    edges.extend(&bounces);
    edges.push(track.len().saturating_sub(1));
    let guard_us = (BOUNCE_GUARD_S * 1e6) as i64;
    edges
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let (lo_t, hi_t) = (
                track[w[0]].0 + if k > 0 { guard_us } else { 0 },
                track[w[1]].0 - if k + 1 < edges.len() - 1 { guard_us } else { 0 },
            );
            let pts: Vec<&TrackPoint3> = track[w[0]..=w[1]]
                .iter()
                .filter(|p| p.0 >= lo_t && p.0 <= hi_t)
                .collect();
            if pts.len() < MIN_ARC_SAMPLES {
                return None;
            }
            let t0 = pts[0].0;
            let t1 = pts[pts.len() - 1].0;
            if ((t1 - t0) as f64) * 1e-6 < MIN_ARC_S {
                return None;
            }
            let ts: Vec<f64> = pts.iter().map(|p| (p.0 - t0) as f64 * 1e-6).collect();
            let ys: Vec<f64> = pts.iter().map(|p| p.2).collect();
            let xs: Vec<f64> = pts.iter().map(|p| p.1).collect();
            let y = polyfit(&ts, &ys, 2)?;
            let x = polyfit(&ts, &xs, 1)?;
            let rms = (ts
                .iter()
                .zip(&ys)
                .map(|(t, v)| (y[0] + t * (y[1] + t * y[2]) - v).powi(2))
                .sum::<f64>()
                / ts.len() as f64)
                .sqrt();
            Some(ArcFit {
                t0_us: t0,
                span_us: (t0, t1),
                y,
                x: [x[0], x[1]],
                n: pts.len(),
                rms_px: rms,
            })
        })
        .collect()
}

/// The bounce between two consecutive fitted arcs: where their parabolas meet (between the
/// end of the first and the start of the second).
pub fn bounce_between(a: &ArcFit, b: &ArcFit) -> Option<BounceFit> {
    let (lo, hi) = (a.span_us.1, b.span_us.0);
    if hi <= lo {
        return None;
    }
    // Bisection on the difference of the two parabolas over the gap.
    let d = |t: i64| a.y_at(t) - b.y_at(t);
    let (mut l, mut h) = (lo, hi);
    let t_us = if d(l).signum() == d(h).signum() {
        (lo + hi) / 2
    } else {
        for _ in 0..60 {
            let m = (l + h) / 2;
            if d(m).signum() == d(l).signum() {
                l = m
            } else {
                h = m
            }
        }
        (l + h) / 2
    };
    let (vin, vout) = (a.vy_at(t_us), b.vy_at(t_us));
    if !(vin > 0.0 && vout < 0.0) {
        return None;
    }
    let (vx_in, vx_out) = (a.x[1].abs(), b.x[1].abs());
    Some(BounceFit {
        t_us,
        row_px: 0.5 * (a.y_at(t_us) + b.y_at(t_us)),
        restitution: -vout / vin,
        tangential_loss: if vx_in > 1.0 {
            1.0 - vx_out / vx_in
        } else {
            f64::NAN
        },
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Fits a whole session: `tracks` are the full-rate tracks of its throws.
pub fn fit_session(tracks: &[Vec<TrackPoint3>]) -> Result<SessionFit, FitError> {
    let mut gravities = vec![];
    let mut bounces = vec![];
    for tr in tracks {
        let arcs = fit_arcs(tr);
        for a in arcs.iter().flatten() {
            // A long, well-fitted arc says most about gravity.
            if a.rms_px < 2.0 {
                gravities.push(a.gravity());
            }
        }
        for w in arcs.windows(2) {
            if let (Some(a), Some(b)) = (&w[0], &w[1])
                && let Some(bf) = bounce_between(a, b)
                && (0.05..=1.0).contains(&bf.restitution)
            {
                bounces.push(bf);
            }
        }
    }
    if gravities.len() < 3 {
        return Err(FitError::TooFewArcs(gravities.len()));
    }
    if bounces.is_empty() {
        return Err(FitError::NoBounce);
    }
    let g = median(gravities.clone());
    let rest: Vec<f64> = bounces.iter().map(|b| b.restitution).collect();
    let tang: Vec<f64> = bounces
        .iter()
        .map(|b| b.tangential_loss)
        .filter(|v| v.is_finite() && (-0.5..=0.9).contains(v))
        .collect();
    Ok(SessionFit {
        gravity_px_s2: g,
        px_per_m: g / GRAVITY_MPS2,
        bounce_row_px: median(bounces.iter().map(|b| b.row_px).collect()),
        restitution: Spread::of(&rest).ok_or(FitError::NoBounce)?,
        tangential_loss: Spread::of(&tang).unwrap_or(Spread {
            mean: 0.0,
            sd: 0.0,
            n: 0,
        }),
        arcs: gravities.len(),
        bounces: bounces.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A throw flown in closed form: gravity `g` px/s² (down), bounce row `row`, restitution
    /// `e`, tangential loss `l`, starting at (x0, y0) with (vx, vy) px/s, sampled every 1 ms.
    fn fly(g: f64, row: f64, e: f64, l: f64, start: (f64, f64, f64, f64)) -> Vec<TrackPoint3> {
        let (mut x, mut y, mut vx, mut vy) = start;
        let dt = 1e-5;
        let mut out = vec![];
        for step in 0..100_000 {
            if step % 100 == 0 {
                out.push(((step as f64 * dt * 1e6).round() as i64, x, y));
            }
            vy += g * dt;
            x += vx * dt;
            y += vy * dt;
            if y >= row && vy > 0.0 {
                y = row - (y - row);
                vy *= -e;
                vx *= 1.0 - l;
            }
            if step as f64 * dt > 0.9 {
                break;
            }
        }
        out
    }

    #[test]
    fn a_closed_form_session_gives_back_its_gravity_row_and_bounces() {
        let (g, row) = (1850.0, 145.0);
        let tracks: Vec<Vec<TrackPoint3>> = [(0.7, 0.05), (0.8, 0.1), (0.75, 0.08)]
            .iter()
            .enumerate()
            .map(|(k, &(e, l))| fly(g, row, e, l, (300.0, 40.0 + 10.0 * k as f64, -350.0, 0.0)))
            .collect();
        let f = fit_session(&tracks).expect("fits");
        assert!((f.gravity_px_s2 - g).abs() < 5.0, "{f:?}");
        assert!((f.px_per_m - g / 9.81).abs() < 0.6);
        assert!((f.bounce_row_px - row).abs() < 0.5, "{f:?}");
        assert!((f.restitution.mean - 0.75).abs() < 0.02, "{f:?}");
        assert!((f.tangential_loss.mean - 0.0767).abs() < 0.02, "{f:?}");
        assert!(f.restitution.sd > 0.02, "three different bounces: {f:?}");
    }

    #[test]
    fn a_session_without_bounces_or_arcs_is_refused() {
        assert_eq!(fit_session(&[]), Err(FitError::TooFewArcs(0)));
        // Flights that never reach the table: arcs but no bounce.
        let tracks: Vec<Vec<TrackPoint3>> = (0..3)
            .map(|_| fly(1962.0, 1e6, 0.7, 0.1, (0.0, 10.0, 300.0, -200.0)))
            .collect();
        assert_eq!(fit_session(&tracks), Err(FitError::NoBounce));
    }

    #[test]
    fn bounces_are_found_where_the_row_turns_sharply() {
        let t = fly(1962.0, 200.0, 0.7, 0.1, (0.0, 100.0, 300.0, -300.0));
        let b = bounce_indices(&t);
        assert!(!b.is_empty());
        for i in b {
            assert!((t[i].2 - 200.0).abs() < 2.0, "bounce at row {}", t[i].2);
        }
    }
}
