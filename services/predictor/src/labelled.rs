//! Labelled trajectories — samples before the crossing plus where and when the crossing was —
//! and their CSV form (`evcatch dataset` writes it, training and `accuracy` read it).

use crate::endpoint::TrackInput;
use std::io::Write;
use std::path::Path;

/// One labelled trajectory of one sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    /// Trajectory id (unique in its file).
    pub trajectory: u32,
    /// Samples before the crossing, in order (`dt_us` = 0 on the first).
    pub samples: Vec<TrackInput>,
    /// Row at the crossing.
    pub y_f_px: f64,
    /// Time of the crossing, µs.
    pub t_f_us: i64,
}

/// Header of a dataset CSV.
pub const HEADER: &str = "trajectory,t_us,dt_us,x_px,y_px,y_f_px,t_f_us";

/// Writes labelled trajectories as CSV (renumbering trajectories from `first_id`).
pub fn write_csv(out: &mut impl Write, items: &[Labelled]) -> std::io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for l in items {
        for s in &l.samples {
            writeln!(
                out,
                "{},{},{},{:.3},{:.3},{:.3},{}",
                l.trajectory, s.t_us, s.dt_us, s.x_px, s.y_px, l.y_f_px, l.t_f_us
            )?;
        }
    }
    Ok(())
}

/// Reads a dataset CSV back; one error line naming the line on bad input.
pub fn read_csv(path: &Path) -> Result<Vec<Labelled>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines().enumerate();
    if lines.next().map(|(_, h)| h.trim()) != Some(HEADER) {
        return Err(format!(
            "{}: expected the header `{HEADER}`",
            path.display()
        ));
    }
    let mut out: Vec<Labelled> = vec![];
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = || {
            format!(
                "{}: line {}: `{line}` does not match `{HEADER}`",
                path.display(),
                i + 1
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 7 {
            return Err(bad());
        }
        let traj: u32 = f[0].trim().parse().map_err(|_| bad())?;
        let t: i64 = f[1].trim().parse().map_err(|_| bad())?;
        let dt: i64 = f[2].trim().parse().map_err(|_| bad())?;
        let (x, y, yf): (f64, f64, f64) = (
            f[3].trim().parse().map_err(|_| bad())?,
            f[4].trim().parse().map_err(|_| bad())?,
            f[5].trim().parse().map_err(|_| bad())?,
        );
        let tf: i64 = f[6].trim().parse().map_err(|_| bad())?;
        if !(x.is_finite() && y.is_finite() && yf.is_finite()) || dt < 0 {
            return Err(bad());
        }
        let s = TrackInput {
            trajectory: traj,
            t_us: t,
            dt_us: dt,
            x_px: x,
            y_px: y,
            sampling: ipc_schema::Sampling::Events,
        };
        match out.last_mut() {
            Some(l) if l.trajectory == traj => l.samples.push(s),
            _ => out.push(Labelled {
                trajectory: traj,
                samples: vec![s],
                y_f_px: yf,
                t_f_us: tf,
            }),
        }
    }
    Ok(out)
}
