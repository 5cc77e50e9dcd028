//! Tracker accuracy against a reference track (`throw,t_us,x_px,y_px`, as in the field
//! recordings): detection per throw and position RMSE.

use crate::sampling::TrackPoint;
use std::collections::BTreeMap;

/// One throw of the reference track.
#[derive(Debug, Clone, PartialEq)]
pub struct RefTrack {
    /// Throw number.
    pub throw: u32,
    /// `(t_us, x, y)`, time-ordered.
    pub points: Vec<(i64, f64, f64)>,
}

impl RefTrack {
    /// The reference position at `t_us`, linearly interpolated, inside the throw's span.
    pub fn at(&self, t_us: i64) -> Option<(f64, f64)> {
        let i = self.points.partition_point(|p| p.0 <= t_us);
        if i == 0 || i == self.points.len() && self.points.last().is_none_or(|p| p.0 != t_us) {
            return None;
        }
        let a = self.points[i - 1];
        let Some(&b) = self.points.get(i) else {
            return Some((a.1, a.2));
        };
        let f = (t_us - a.0) as f64 / (b.0 - a.0).max(1) as f64;
        Some((a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2)))
    }

    fn span(&self) -> (i64, i64) {
        (
            self.points.first().map_or(0, |p| p.0),
            self.points.last().map_or(0, |p| p.0),
        )
    }
}

/// Parses a reference track CSV (header `throw,t_us,x_px,y_px`); one error line per problem.
pub fn parse_reference(text: &str) -> Result<Vec<RefTrack>, String> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == "throw,t_us,x_px,y_px" => {}
        _ => return Err("expected the header `throw,t_us,x_px,y_px`".into()),
    }
    let mut by_throw: BTreeMap<u32, Vec<(i64, f64, f64)>> = BTreeMap::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = || format!("line {}: `{line}` is not throw,t_us,x_px,y_px", i + 1);
        if f.len() != 4 {
            return Err(bad());
        }
        let throw = f[0].parse::<u32>().map_err(|_| bad())?;
        let t = f[1].parse::<i64>().map_err(|_| bad())?;
        let (x, y) = (
            f[2].parse::<f64>().map_err(|_| bad())?,
            f[3].parse::<f64>().map_err(|_| bad())?,
        );
        evcatch_runtime::limits::check_track_point(x, y)
            .map_err(|m| format!("line {}: {m}", i + 1))?;
        by_throw.entry(throw).or_default().push((t, x, y));
    }
    Ok(by_throw
        .into_iter()
        .map(|(throw, mut points)| {
            points.sort_by_key(|p| p.0);
            RefTrack { throw, points }
        })
        .collect())
}

/// The verdict of one recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackEval {
    /// Throws in the reference.
    pub throws: usize,
    /// Throws matched by exactly one trajectory.
    pub detected_once: usize,
    /// Throws no trajectory matched.
    pub missed: Vec<u32>,
    /// Throws matched by more than one trajectory.
    pub split: Vec<u32>,
    /// Trajectories that match no throw.
    pub spurious: usize,
    /// Root-mean-square position error over samples inside a throw's span, px.
    pub rmse_px: f64,
    /// Samples the RMSE is over.
    pub samples: usize,
}

/// Matches trajectories to throws by time overlap and measures the position error.
pub fn evaluate(points: &[TrackPoint], refs: &[RefTrack]) -> TrackEval {
    let mut by_traj: BTreeMap<u32, Vec<&TrackPoint>> = BTreeMap::new();
    for p in points {
        by_traj.entry(p.trajectory).or_default().push(p);
    }
    let mut matched: BTreeMap<u32, usize> = BTreeMap::new();
    let (mut spurious, mut sq, mut n) = (0, 0.0, 0usize);
    for pts in by_traj.values() {
        let best = refs
            .iter()
            .map(|r| {
                let (a, b) = r.span();
                (r, pts.iter().filter(|p| (a..=b).contains(&p.t_us)).count())
            })
            .max_by_key(|(_, k)| *k);
        match best {
            // Most of the trajectory must lie inside the throw for it to count as that throw.
            Some((r, k)) if k * 2 > pts.len() => {
                *matched.entry(r.throw).or_default() += 1;
                for p in pts {
                    if let Some((x, y)) = r.at(p.t_us) {
                        sq += (p.x - x).powi(2) + (p.y - y).powi(2);
                        n += 1;
                    }
                }
            }
            _ => spurious += 1,
        }
    }
    let missed = refs
        .iter()
        .filter(|r| !matched.contains_key(&r.throw))
        .map(|r| r.throw)
        .collect();
    let split = matched
        .iter()
        .filter(|(_, k)| **k > 1)
        .map(|(t, _)| *t)
        .collect();
    TrackEval {
        throws: refs.len(),
        detected_once: matched.values().filter(|k| **k == 1).count(),
        missed,
        split,
        spurious,
        rmse_px: if n > 0 {
            (sq / n as f64).sqrt()
        } else {
            f64::NAN
        },
        samples: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tp(traj: u32, t_us: i64, x: f64, y: f64) -> TrackPoint {
        TrackPoint {
            trajectory: traj,
            t_us,
            dt_us: 0,
            x,
            y,
            first: false,
            end: false,
        }
    }

    #[test]
    fn matches_by_time_and_measures_rmse_against_interpolated_reference() {
        let refs =
            parse_reference("throw,t_us,x_px,y_px\n0,0,0,0\n0,100,10,0\n1,1000,0,0\n1,1100,0,10\n")
                .expect("parses");
        let pts = vec![
            tp(1, 50, 5.0, 3.0),
            tp(1, 100, 10.0, 4.0),
            tp(2, 500, 0.0, 0.0),
            tp(3, 1050, 0.0, 5.0),
        ];
        let e = evaluate(&pts, &refs);
        assert_eq!((e.throws, e.detected_once, e.spurious), (2, 2, 1));
        assert!(e.missed.is_empty() && e.split.is_empty());
        // Errors: 3, 4, 0 → RMSE sqrt(25/3).
        assert!((e.rmse_px - (25.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(e.samples, 3);
    }

    #[test]
    fn bad_reference_lines_are_one_clear_error() {
        assert!(parse_reference("x\n").is_err());
        let e = parse_reference("throw,t_us,x_px,y_px\n0,1,2\n").expect_err("short line");
        assert!(e.contains("line 2"));
        assert!(parse_reference("throw,t_us,x_px,y_px\n0,1,NaN,2\n").is_err());
    }
}
