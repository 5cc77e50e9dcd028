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
    let text = evcatch_runtime::input::read_to_string(path, evcatch_runtime::input::MAX_DATA_BYTES)
        .map_err(|e| format!("{}: {e}", path.display()))?;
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
        let at = |m: String| format!("{}: line {}: {m}", path.display(), i + 1);
        use evcatch_runtime::limits::{check_track_point, check_track_time};
        check_track_point(x, y)
            .and_then(|()| check_track_point(x, yf))
            .and_then(|()| check_track_time(t))
            .and_then(|()| check_track_time(tf))
            .map_err(at)?;
        let s = TrackInput {
            trajectory: traj,
            t_us: t,
            dt_us: dt,
            x_px: x,
            y_px: y,
            sampling: ipc_schema::Sampling::Events,
        };
        match out.last_mut() {
            Some(l) if l.trajectory == traj => {
                // One trajectory, one label, and its samples in time order.
                if (l.y_f_px, l.t_f_us) != (yf, tf) {
                    return Err(at(format!(
                        "trajectory {traj}'s label changes to ({yf}, {tf}) from ({}, {})",
                        l.y_f_px, l.t_f_us
                    )));
                }
                if l.samples.last().is_some_and(|p| t < p.t_us) {
                    return Err(at(format!("time goes backwards in trajectory {traj}")));
                }
                l.samples.push(s)
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn read(body: &str) -> Result<Vec<Labelled>, String> {
        let dir = std::env::temp_dir().join(format!("evcatch-labelled-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join(format!("{}.csv", body.len()));
        std::fs::write(&path, format!("{HEADER}\n{body}")).expect("write");
        let r = read_csv(&path);
        let _ = std::fs::remove_dir_all(&dir);
        r
    }

    #[test]
    fn a_labelled_csv_groups_trajectories_and_refuses_what_would_mislead_training() {
        let ok =
            read("1,0,0,10,20,150,500000\n1,5000,5000,20,22,150,500000\n2,9000,0,5,5,90,700000\n")
                .expect("valid");
        assert_eq!(ok.len(), 2);
        assert_eq!(
            (ok[0].samples.len(), ok[0].y_f_px, ok[1].t_f_us),
            (2, 150.0, 700_000)
        );
        // (rows, the line the error names, what it says)
        for (body, line, says) in [
            (
                "1,5000,0,10,20,150,500000\n1,0,0,20,22,150,500000\n",
                3,
                "backwards",
            ),
            (
                "1,0,0,10,20,150,500000\n1,5000,5000,20,22,151,500000\n",
                3,
                "label changes",
            ),
            ("1,0,0,10,20,1e30,500000\n", 2, "further outside"),
            ("1,9223372036854775000,0,10,20,150,500000\n", 2, "beyond"),
            ("1,0,0,10,20,150,-9223372036854775808\n", 2, "beyond"),
        ] {
            let e = read(body).expect_err(body);
            let named = e.contains(&format!("line {line}:"));
            assert!(named && e.contains(says), "{body:?}: {e}");
        }
    }
}
