//! The training loss curve: a log-y line chart.

use crate::chart::{Chart, Rgb};
use std::path::Path;

/// One line of a chart: its label, its colour and its points.
pub type Series<'a> = (&'a str, Rgb, Vec<(f64, f64)>);

/// Draws `series` (name, colour, points) on a log-y chart of `w`×`h` pixels and writes a PNG.
pub fn line_chart(path: &Path, series: &[Series<'_>], w: usize, h: usize) -> Result<(), String> {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.2.iter().copied())
        .filter(|p| p.1 > 0.0 && p.1.is_finite() && p.0.is_finite())
        .collect();
    if pts.is_empty() {
        return Err("nothing to plot".into());
    }
    let fold = |f: fn(&(f64, f64)) -> f64| {
        pts.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| {
                (a.0.min(v), a.1.max(v))
            })
    };
    let mut c = Chart::new(w, h, fold(|p| p.0), fold(|p| p.1), true);
    c.axes();
    c.labels("loss", "epoch", "");
    for (name, colour, s) in series {
        c.line(s, *colour);
        c.legend(name, *colour);
    }
    c.save(path)
}
