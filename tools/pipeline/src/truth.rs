//! Truth CSVs of recordings: the field's `throw,t_start_us,t_cross_us,y_cross_px,…` and the
//! simulator's, which adds `z_cross_m` (the ball's real height at the crossing).

use std::path::Path;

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

/// Reads a truth CSV by its header's column names; any bad row is an error naming the line.
pub fn read_truth(path: &Path) -> Result<Vec<TruthThrow>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_truth(&text).map_err(|e| format!("{}: {e}", path.display()))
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
            "header {header:?} lacks throw, t_cross_us or y_cross_px"
        ));
    };
    let cz = col("z_cross_m");
    let mut out = vec![];
    for (n, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != cols.len() {
            return Err(format!(
                "line {}: {} fields, the header has {}",
                n + 1,
                f.len(),
                cols.len()
            ));
        }
        let bad = |what: &str| format!("line {}: bad {what}", n + 1);
        let throw = f[ci].parse().map_err(|_| bad("throw"))?;
        let t_cross_us = f[ct].parse().map_err(|_| bad("t_cross_us"))?;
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

    #[test]
    fn reads_field_and_simulator_truth_and_refuses_bad_rows() {
        let field = "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps\n0,520800,1086013,179.454,290.0,0.5652,2.612\n";
        let t = parse_truth(field).expect("valid truth");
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
            parse_truth(&format!("{field}1,2,x,3,4,5,6\n"))
                .expect_err("must be refused")
                .contains("line 3")
        );
        assert!(parse_truth(&format!("{field}1,2\n")).is_err());
        assert!(parse_truth(&format!("{field}1,2,3,NaN,4,5,6\n")).is_err());
    }
}
