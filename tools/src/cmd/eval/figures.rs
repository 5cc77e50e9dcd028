//! The evaluation's figures: Fig. 3 (error along the trajectory, mean ± 1 std), Fig. 4
//! (t_conv against t̂_dec per throw) and Fig. 8 (success per sampling and strategy), for each
//! predictor.

use super::passes::Variant;
use super::report::{Curves, Dataset, LatestStart};
use super::{EVENT_SAMPLINGS, FRAME_SAMPLINGS, PREDICTORS, STRATEGIES};
use crate::chart::{Chart, PALETTE};
use std::path::Path;

const W: usize = 640;
const H: usize = 400;

/// Draws every figure into `dir`; returns how many were written.
pub fn draw(
    dir: &Path,
    sim: &Dataset,
    sim_curves: &Curves,
    field: Option<(&Dataset, &Curves)>,
    seed: LatestStart,
) -> Result<usize, String> {
    let mut n = 0;
    let all: Vec<&'static str> = EVENT_SAMPLINGS
        .iter()
        .chain(&FRAME_SAMPLINGS)
        .copied()
        .collect();
    for (tag, d, c, samplings) in [("sim", sim, sim_curves, all.as_slice())]
        .into_iter()
        .chain(field.map(|(d, c)| ("field", d, c, &EVENT_SAMPLINGS[..])))
    {
        for p in PREDICTORS {
            n += accuracy(
                &dir.join(format!("fig3_y_error_{tag}_{p}.png")),
                c,
                p,
                tag,
                true,
            )?;
            n += accuracy(
                &dir.join(format!("fig3_t_error_{tag}_{p}.png")),
                c,
                p,
                tag,
                false,
            )?;
            n += convergence(
                &dir.join(format!("fig4_tconv_tdec_{tag}_{p}.png")),
                d,
                p,
                tag,
                seed,
            )?;
            n += convergence(
                &dir.join(format!("fig4_tconv_tdec_robot_{tag}_{p}.png")),
                d,
                p,
                tag,
                LatestStart::Robot,
            )?;
            n += success(
                &dir.join(format!("fig8_success_{tag}_{p}.png")),
                d,
                p,
                tag,
                samplings,
            )?;
        }
    }
    Ok(n)
}

/// Fig. 3: |ŷ_F − y_F| (or |t̂_F − t_F|) against the percentage of the trajectory seen.
fn accuracy(
    path: &Path,
    curves: &Curves,
    p: &'static str,
    tag: &str,
    height: bool,
) -> Result<usize, String> {
    let pick = |q: &evcatch_predictor::accuracy::CurvePoint| {
        if height {
            (q.y_mean_px, q.y_std_px)
        } else {
            (q.t_mean_ms, q.t_std_ms)
        }
    };
    let top = EVENT_SAMPLINGS
        .iter()
        .filter_map(|s| curves.get(&(p, *s)))
        .flat_map(|c| {
            c.points
                .iter()
                .map(|q| (q.fraction, pick(q)))
                .filter(|(f, _)| *f >= 0.1)
                .map(|(_, (m, sd))| m + sd)
        })
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    if top <= 0.0 {
        return Ok(0);
    }
    let mut c = Chart::new(W, H, (0.0, 100.0), (0.0, top * 1.05), false);
    c.axes();
    let what = if height {
        "height error |y_F - y| (px)"
    } else {
        "time error |t_F - t| (ms)"
    };
    c.labels(
        &format!("{tag}: {p}, {what}, mean +/- 1 std"),
        "% of the trajectory seen",
        "",
    );
    for (k, s) in EVENT_SAMPLINGS.iter().enumerate() {
        let Some(cv) = curves.get(&(p, *s)) else {
            continue;
        };
        let pts: Vec<(f64, f64, f64)> = cv
            .points
            .iter()
            .map(|q| (q.fraction * 100.0, pick(q)))
            .map(|(x, (m, sd))| (x, (m - sd).max(0.0), m + sd))
            .collect();
        c.band(&pts, PALETTE[k]);
        c.line(
            &cv.points
                .iter()
                .map(|q| (q.fraction * 100.0, pick(q).0))
                .collect::<Vec<_>>(),
            PALETTE[k],
        );
        c.legend(&format!("{s} ({} traj.)", cv.trajectories), PALETTE[k]);
    }
    c.save(path)?;
    Ok(1)
}

/// Fig. 4: per throw, t_conv against t̂_dec (ms after the first prediction); above the diagonal
/// the prediction converged too late.
fn convergence(
    path: &Path,
    d: &Dataset,
    p: &'static str,
    tag: &str,
    def: LatestStart,
) -> Result<usize, String> {
    let data: Vec<_> = EVENT_SAMPLINGS
        .iter()
        .map(|s| (*s, d.convergence(p, s, def)))
        .collect();
    let top = data
        .iter()
        .flat_map(|(_, (pts, _, _))| pts.iter().map(|q| q.0.max(q.1)))
        .fold(0.0f64, f64::max);
    if top <= 0.0 {
        return Ok(0);
    }
    let top = top * 1.05;
    let mut c = Chart::new(W, H, (0.0, top), (0.0, top), false);
    c.axes();
    let which = match def {
        LatestStart::Seed { .. } => "seed's t_dec",
        LatestStart::Robot => "this robot's t_dec",
    };
    c.labels(
        &format!("{tag}: {p}, t_conv against {which} (above the line: too late)"),
        "t_dec (ms after the first sample)",
        "t_conv, ms",
    );
    c.line(&[(0.0, 0.0), (top, top)], [0, 0, 0]);
    for (k, (s, (pts, late, n))) in data.iter().enumerate() {
        c.points(pts, PALETTE[k]);
        c.legend(&format!("{s}: {late} of {n} late"), PALETTE[k]);
    }
    c.save(path)?;
    Ok(1)
}

/// Fig. 8: success rate per sampling, one bar per strategy.
fn success(
    path: &Path,
    d: &Dataset,
    p: &'static str,
    tag: &str,
    samplings: &[&'static str],
) -> Result<usize, String> {
    let mut c = Chart::new(W, H, (0.0, samplings.len() as f64), (0.0, 110.0), false);
    c.category_axes(samplings);
    c.labels(
        &format!("{tag}: {p}, interception success per sampling and strategy"),
        "",
        "%",
    );
    for (i, s) in samplings.iter().enumerate() {
        for (k, st) in STRATEGIES.iter().enumerate() {
            if let Some(r) = d.success(&Variant {
                predictor: p,
                sampling: s,
                strategy: *st,
            }) {
                let x0 = i as f64 + 0.12 + k as f64 * 0.26;
                c.bar(
                    x0,
                    x0 + 0.24,
                    r * 100.0,
                    PALETTE[k],
                    &format!("{:.0}", r * 100.0),
                );
            }
        }
    }
    for (k, st) in STRATEGIES.iter().enumerate() {
        c.legend(st.as_str(), PALETTE[k]);
    }
    c.save(path)?;
    Ok(1)
}
