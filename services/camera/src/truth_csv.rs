//! Truth CSVs of recordings: the field's `throw,t_start_us,t_cross_us,y_cross_px,…` and the
//! simulator's (`evcatch simulate --truth`), which adds `z_cross_m` (the ball's real height at
//! the crossing). Columns are found by the header's names.
//!
//! Every row is a throw: a repeated throw number, a crossing before the throw's start, a
//! non-finite row or a short row is an error naming its line, so a replay never counts a throw
//! twice or drops one silently.

/// One throw of a truth file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthThrow {
    /// Throw number.
    pub throw: u32,
    /// Crossing time, µs.
    pub t_cross_us: i64,
    /// Crossing row, px.
    pub y_cross_px: f64,
    /// Ball height at the crossing, m (simulated recordings only).
    pub z_cross_m: Option<f64>,
}

/// Parses the text of a truth CSV.
pub fn parse_truth(text: &str) -> Result<Vec<TruthThrow>, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or("empty truth file")?;
    let cols: Vec<&str> = header
        .trim_start_matches('\u{feff}')
        .split(',')
        .map(str::trim)
        .collect();
    let col = |name: &str| cols.iter().position(|c| *c == name);
    let (Some(ci), Some(ct), Some(cy)) = (col("throw"), col("t_cross_us"), col("y_cross_px"))
    else {
        return Err(format!(
            "header {:?} lacks throw, t_cross_us or y_cross_px",
            header.chars().take(120).collect::<String>()
        ));
    };
    let (cs, cz) = (col("t_start_us"), col("z_cross_m"));
    let mut out: Vec<TruthThrow> = vec![];
    let mut seen: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
    for (n, line) in lines {
        let n = n + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != cols.len() {
            return Err(format!(
                "line {n}: {} fields, the header has {}",
                f.len(),
                cols.len()
            ));
        }
        let bad = |what: &str| format!("line {n}: bad {what}");
        let throw: u32 = f[ci].parse().map_err(|_| bad("throw"))?;
        let t_cross_us: i64 = f[ct].parse().map_err(|_| bad("t_cross_us"))?;
        let y_cross_px: f64 = f[cy].parse().map_err(|_| bad("y_cross_px"))?;
        let z_cross_m = match cz {
            Some(c) => {
                Some(f[c].parse::<f64>().map_err(|_| bad("z_cross_m"))?).filter(|z| z.is_finite())
            }
            None => None,
        };
        if !y_cross_px.is_finite() {
            return Err(bad("y_cross_px (not finite)"));
        }
        if let Some(c) = cs {
            let t_start: i64 = f[c].parse().map_err(|_| bad("t_start_us"))?;
            if t_cross_us < t_start {
                return Err(format!(
                    "line {n}: throw {throw} crosses at {t_cross_us} µs, before its start at {t_start} µs"
                ));
            }
        }
        if let Some(first) = seen.insert(throw, n) {
            return Err(format!(
                "line {n}: throw {throw} is already on line {first}"
            ));
        }
        out.push(TruthThrow {
            throw,
            t_cross_us,
            y_cross_px,
            z_cross_m,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIELD: &str = "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps\n0,520800,1086013,179.454,290.0,0.5652,2.612\n";

    #[test]
    fn reads_field_and_simulator_truth_and_refuses_bad_rows() {
        let t = parse_truth(FIELD).expect("valid truth");
        assert_eq!(
            t,
            vec![TruthThrow {
                throw: 0,
                t_cross_us: 1_086_013,
                y_cross_px: 179.454,
                z_cross_m: None
            }]
        );
        let sim = "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps,z_cross_m\n3,1,2,100.5,290,0.5,2,0.61\n";
        assert_eq!(
            parse_truth(sim).expect("valid truth")[0].z_cross_m,
            Some(0.61)
        );
        assert!(parse_truth("").is_err());
        assert!(parse_truth("a,b\n1,2\n").is_err());
        assert!(
            parse_truth(&format!("{FIELD}1,2,x,3,4,5,6\n"))
                .expect_err("must be refused")
                .contains("line 3")
        );
        assert!(parse_truth(&format!("{FIELD}1,2\n")).is_err());
        assert!(parse_truth(&format!("{FIELD}1,2,3,NaN,4,5,6\n")).is_err());
    }

    #[test]
    fn a_repeated_throw_or_a_crossing_before_the_start_is_refused() {
        let dup = format!("{FIELD}0,520800,1086013,179.454,290.0,0.5652,2.612\n");
        let e = parse_truth(&dup).expect_err("duplicate");
        assert!(e.contains("line 3") && e.contains("line 2"), "{e}");
        let early = format!("{FIELD}1,2000000,1900000,100,290,0.5,2\n");
        assert!(
            parse_truth(&early)
                .expect_err("backwards")
                .contains("line 3")
        );
    }

    /// The fuzz target's entry on its seed corpus: never a panic.
    #[test]
    fn the_fuzz_seed_corpus_parses_or_is_refused_without_panicking() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tools/fuzz/seeds/truth_csv");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).expect("the corpus exists") {
            let bytes = std::fs::read(e.expect("entry").path()).expect("readable");
            let _ = parse_truth(&String::from_utf8_lossy(&bytes));
            n += 1;
        }
        assert!(n > 0);
    }
}
