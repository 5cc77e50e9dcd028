//! The track CSV `trajectory,t_us,x_px,y_px` (what `evcatch track` writes and `predict`,
//! `finetune --tracks` read), parsed into trajectories.
//!
//! Rows may come in any interleaving of trajectories (a file sorted by time mixes them): rows
//! are grouped by their trajectory id, in the order each id first appears. Within one
//! trajectory time must not go backwards; coordinates must be finite and inside the largest
//! supported sensor. Any bad row is an error naming its line: never a silently different track.

/// One row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRow {
    /// Data time, µs.
    pub t_us: i64,
    /// Column, px.
    pub x_px: f64,
    /// Row, px.
    pub y_px: f64,
}

/// The header's first columns (more columns after them are allowed and ignored).
pub const TRACK_HEADER: &str = "trajectory,t_us,x_px,y_px";

/// Parses the text of a track CSV into `(trajectory id, its rows in time order)`.
pub fn parse_track_csv(text: &str) -> Result<Vec<(u32, Vec<TrackRow>)>, String> {
    let mut lines = text.lines().enumerate();
    let header = lines
        .next()
        .map_or("", |(_, h)| h.trim_start_matches('\u{feff}').trim());
    if !header.starts_with(TRACK_HEADER) {
        return Err(format!("expected the header `{TRACK_HEADER}`"));
    }
    let mut out: Vec<(u32, Vec<TrackRow>)> = vec![];
    // Index of each id in `out`: ids are few, but a file may hold thousands of trajectories.
    let mut index: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let n = i + 1;
        let bad = || format!("line {n}: `{}` is not {TRACK_HEADER}", excerpt(line));
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() < 4 {
            return Err(bad());
        }
        let traj: u32 = f[0].parse().map_err(|_| bad())?;
        let t_us: i64 = f[1].parse().map_err(|_| bad())?;
        let x_px: f64 = f[2].parse().map_err(|_| bad())?;
        let y_px: f64 = f[3].parse().map_err(|_| bad())?;
        evcatch_runtime::limits::check_track_point(x_px, y_px)
            .and_then(|()| evcatch_runtime::limits::check_track_time(t_us))
            .map_err(|m| format!("line {n}: {m}"))?;
        let k = *index.entry(traj).or_insert_with(|| {
            out.push((traj, vec![]));
            out.len() - 1
        });
        let rows = &mut out[k].1;
        if rows.last().is_some_and(|l| t_us < l.t_us) {
            return Err(format!(
                "line {n}: time goes backwards in trajectory {traj}"
            ));
        }
        rows.push(TrackRow { t_us, x_px, y_px });
    }
    Ok(out)
}

fn excerpt(s: &str) -> String {
    s.chars().take(60).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interleaved_rows_are_grouped_by_trajectory() {
        let text =
            "trajectory,t_us,x_px,y_px\n1,100,10,20\n2,110,50,60\n1,120,11,21\n2,130,51,61\n";
        let t = parse_track_csv(text).expect("valid");
        assert_eq!(t.len(), 2);
        assert_eq!(t[0].0, 1);
        assert_eq!(
            t[0].1.iter().map(|r| r.t_us).collect::<Vec<_>>(),
            vec![100, 120]
        );
        assert_eq!(t[1].1[1].x_px, 51.0);
    }

    #[test]
    fn bad_rows_name_their_line() {
        let h = "trajectory,t_us,x_px,y_px\n";
        for (body, line) in [
            ("1,100,1e30,20\n", "line 2"),
            ("1,100,NaN,20\n", "line 2"),
            ("1,100,10\n", "line 2"),
            ("1,200,10,20\n1,100,10,20\n", "line 3"),
            ("x,100,10,20\n", "line 2"),
            ("1,9223372036854775000,10,20\n", "line 2"),
            ("1,-9223372036854775808,10,20\n", "line 2"),
        ] {
            let e = parse_track_csv(&format!("{h}{body}")).expect_err(body);
            assert!(e.starts_with(line), "{body:?}: {e}");
        }
        assert!(parse_track_csv("").is_err());
        assert!(parse_track_csv("throw,t_us,x_px,y_px\n").is_err());
        assert!(parse_track_csv(h).expect("empty is valid").is_empty());
    }

    /// The fuzz target's entry on its seed corpus: never a panic.
    #[test]
    fn the_fuzz_seed_corpus_parses_or_is_refused_without_panicking() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tools/fuzz/seeds/track_csv");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).expect("the corpus exists") {
            let bytes = std::fs::read(e.expect("entry").path()).expect("readable");
            let _ = parse_track_csv(&String::from_utf8_lossy(&bytes));
            n += 1;
        }
        assert!(n > 0);
    }
}
