//! The calibration's files: the pairs CSV a session records and the calibration TOML the planner
//! reads.
//!
//! # Pairs CSV
//!
//! ```text
//! pixel_y,robot_z_m
//! 220.313,0.03
//! 203.651,0.1114
//! ```
//!
//! The header is required; blank lines and lines starting with `#` are skipped. At least 4 pairs,
//! 3 distinct pixel rows and 3 distinct heights are needed to determine 3 coefficients.
//!
//! # Calibration TOML
//!
//! [`Calibration::to_toml`] writes, and [`Calibration::from_toml_str`] reads:
//!
//! ```toml
//! format = "evcatch-calibration/1"    # required, exactly this
//! source = "field-01.calib.csv"       # optional: where the pairs came from
//! reason = "lower leave-one-height-out (8 folds) cross-validated error (1.8028 mm vs 1.8030 mm for quadratic); a near tie, both models fit equally well"
//! valid_pixel_range = [102.565, 219.032]  # required: rows the pairs covered, low < high
//!
//! [model]                             # required: the model in use
//! name = "homography"                 # "quadratic" (keys a, b, c) or "homography" (p, q, r)
//! p = -0.004929160040326547
//! q = 1.1075109542962591
//! r = -0.000006909461344789709
//!
//! [[fits]]                            # optional: one report per model that was fitted
//! model = "quadratic"
//! rms_m = 0.00158730595939256         # in-sample RMS residual, metres
//! cv_rms_m = 0.001803038999493683     # cross-validated RMS; absent when a fold failed
//! max_abs_m = 0.0036605136147969397   # largest in-sample residual, metres
//! n = 80                              # pairs fitted
//!
//! [[fits]]
//! model = "homography"
//! rms_m = 0.0015873042326866322
//! cv_rms_m = 0.0018027776017967604
//! max_abs_m = 0.0036603141293824124
//! n = 80
//! ```
//!
//! Unknown keys, a coefficient of the other model, non-finite numbers, an unknown model name and a
//! homography whose denominator changes sign inside `valid_pixel_range` are all refused.
//! [`Calibration::load`] takes either that TOML or a pairs CSV (fitted on the spot), told apart by
//! content: a first line `pixel_y,robot_z_m` means CSV.

use super::fit::{check_pairs, check_pole, fit_best_named};
use super::model::{Calibration, CalibrationError, CalibrationModel, FitReport, ModelKind, Pair};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The header line a pairs CSV must start with.
pub const CSV_HEADER: &str = "pixel_y,robot_z_m";

/// The `format` tag of a calibration TOML; another value is refused.
pub const FORMAT: &str = "evcatch-calibration/1";

/// Most pairs a file may hold.
const MAX_PAIRS: usize = 5000;
/// Largest |height| a pair may give, m.
const MAX_HEIGHT_M: f64 = 10.0;

/// The text of a calibration file (pairs CSV or TOML), a regular file of config size.
fn read_text(path: &Path) -> Result<String, CalibrationError> {
    evcatch_runtime::input::read_to_string(path, evcatch_runtime::input::MAX_CONFIG_BYTES).map_err(
        |source| CalibrationError::Read {
            path: path.to_path_buf(),
            source,
        },
    )
}

/// Reads a pairs CSV (see the module doc) and checks it can determine a model.
pub fn read_pairs_csv(path: &Path) -> Result<Vec<Pair>, CalibrationError> {
    let text = read_text(path)?;
    parse_pairs_csv(&text, &path.display().to_string())
}

/// Parses pairs CSV text; `origin` names it in errors (a path, `<stdin>`, …).
pub fn parse_pairs_csv(text: &str, origin: &str) -> Result<Vec<Pair>, CalibrationError> {
    let csv_err = |line: usize, message: String| CalibrationError::Csv {
        origin: origin.to_owned(),
        line,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, clean_line(l)))
        .filter(|(_, l)| !skippable(l));
    let Some((header_line, header)) = lines.next() else {
        return Err(CalibrationError::Data {
            origin: origin.to_owned(),
            message: format!("no data: expected the header `{CSV_HEADER}` and pairs"),
        });
    };
    if !is_csv_header(header) {
        return Err(csv_err(
            header_line,
            format!(
                "expected the header `{CSV_HEADER}`, found `{}`",
                excerpt(header)
            ),
        ));
    }
    let mut pairs = Vec::new();
    for (line, row) in lines {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() != 2 {
            return Err(csv_err(
                line,
                format!(
                    "expected 2 fields `{CSV_HEADER}`, found {}: `{}`",
                    fields.len(),
                    excerpt(row)
                ),
            ));
        }
        let number = |name: &str, field: &str| -> Result<f64, CalibrationError> {
            let v: f64 = field.parse().map_err(|_| {
                csv_err(line, format!("{name} `{}` is not a number", excerpt(field)))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(csv_err(
                    line,
                    format!("{name} `{field}` is not a finite number"),
                ))
            }
        };
        let pixel_y = number("pixel_y", fields[0])?;
        // A row no supported sensor has (the largest is 720 rows) is a typo, not a pair.
        let rows = f64::from(evcatch_runtime::limits::MAX_SENSOR.1);
        if !(-0.5..=rows + 0.5).contains(&pixel_y) {
            return Err(csv_err(
                line,
                format!("pixel_y {pixel_y} is outside every supported sensor (0..={rows})"),
            ));
        }
        let robot_z_m = number("robot_z_m", fields[1])?;
        // The gripper works within a metre or two of the table.
        if robot_z_m.abs() > MAX_HEIGHT_M {
            return Err(csv_err(
                line,
                format!("robot_z_m {robot_z_m} is beyond ±{MAX_HEIGHT_M} m of the table"),
            ));
        }
        if pairs.len() == MAX_PAIRS {
            return Err(csv_err(
                line,
                format!(
                    "more than {MAX_PAIRS} pairs (a calibration needs tens; leave-one-out over more takes minutes)"
                ),
            ));
        }
        pairs.push(Pair { pixel_y, robot_z_m });
    }
    check_pairs(&pairs, origin)?;
    Ok(pairs)
}

fn clean_line(line: &str) -> &str {
    // Spreadsheet exports start with a byte-order mark that would otherwise spoil the header.
    line.trim_start_matches('\u{feff}').trim()
}

fn skippable(line: &str) -> bool {
    line.is_empty() || line.starts_with('#')
}

fn is_csv_header(line: &str) -> bool {
    let mut fields = line.split(',').map(str::trim);
    fields.next() == Some("pixel_y")
        && fields.next() == Some("robot_z_m")
        && fields.next().is_none()
}

/// A bounded piece of user text, so one absurd line cannot flood the message.
fn excerpt(s: &str) -> String {
    const MAX: usize = 60;
    if s.chars().count() <= MAX {
        s.to_owned()
    } else {
        format!("{}…", s.chars().take(MAX).collect::<String>())
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    format: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    source: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    reason: String,
    valid_pixel_range: [f64; 2],
    model: ModelSection,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    fits: Vec<FitReport>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelSection {
    name: ModelKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    a: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    b: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    p: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    q: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    r: Option<f64>,
}

/// A model's coefficient names with the values found for them.
type Keys = [(&'static str, Option<f64>); 3];

impl ModelSection {
    fn of(model: &CalibrationModel) -> ModelSection {
        let mut s = ModelSection {
            name: model.kind(),
            a: None,
            b: None,
            c: None,
            p: None,
            q: None,
            r: None,
        };
        match *model {
            CalibrationModel::Quadratic { a, b, c } => {
                (s.a, s.b, s.c) = (Some(a), Some(b), Some(c))
            }
            CalibrationModel::Homography { p, q, r } => {
                (s.p, s.q, s.r) = (Some(p), Some(q), Some(r))
            }
        }
        s
    }

    fn model(&self) -> Result<CalibrationModel, String> {
        let (own, other): (Keys, Keys) = match self.name {
            ModelKind::Quadratic => (
                [("a", self.a), ("b", self.b), ("c", self.c)],
                [("p", self.p), ("q", self.q), ("r", self.r)],
            ),
            ModelKind::Homography => (
                [("p", self.p), ("q", self.q), ("r", self.r)],
                [("a", self.a), ("b", self.b), ("c", self.c)],
            ),
        };
        let keys = own.map(|(k, _)| k).join(", ");
        if let Some((k, _)) = other.iter().find(|(_, v)| v.is_some()) {
            return Err(format!(
                "`model.{k}` does not belong to a {} model (its keys are {keys})",
                self.name
            ));
        }
        let mut v = [0.0; 3];
        for (slot, (k, x)) in v.iter_mut().zip(own) {
            *slot = match x {
                None => {
                    return Err(format!(
                        "`model.{k}` is missing (a {} model needs {keys})",
                        self.name
                    ));
                }
                Some(x) if !x.is_finite() => {
                    return Err(format!("`model.{k}` = {x} is not a finite number"));
                }
                Some(x) => x,
            };
        }
        Ok(match self.name {
            ModelKind::Quadratic => CalibrationModel::Quadratic {
                a: v[0],
                b: v[1],
                c: v[2],
            },
            ModelKind::Homography => CalibrationModel::Homography {
                p: v[0],
                q: v[1],
                r: v[2],
            },
        })
    }
}

impl Calibration {
    /// The calibration as TOML in the format of the module doc; [`Calibration::from_toml_str`]
    /// reads it back exactly.
    pub fn to_toml(&self) -> String {
        let file = CalibrationFile {
            format: FORMAT.to_owned(),
            source: self.source.clone(),
            reason: self.reason.clone(),
            valid_pixel_range: self.valid_pixel_range,
            model: ModelSection::of(&self.model),
            fits: self.fits.clone(),
        };
        // The file holds only strings, numbers and arrays of tables, which TOML can always
        // express; the fallback keeps the signature infallible without a panic path.
        let body = toml::to_string(&file)
            .unwrap_or_else(|e| format!("# cannot serialise the calibration: {e}\n"));
        format!("# evcatch pixel→height calibration (evcatch_planner::calibration)\n{body}")
    }

    /// Parses and checks a calibration TOML; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Calibration, CalibrationError> {
        let toml_err = |message: String| CalibrationError::Toml {
            origin: origin.to_owned(),
            message,
        };
        let file: CalibrationFile = toml::from_str(text).map_err(|e| {
            let message = e.message().trim().to_owned();
            match e.span() {
                Some(span) => {
                    // Counted on bytes, so a span inside a multi-byte character cannot panic.
                    let line = text
                        .as_bytes()
                        .iter()
                        .take(span.start)
                        .filter(|&&b| b == b'\n')
                        .count()
                        + 1;
                    toml_err(format!("line {line}: {message}"))
                }
                None => toml_err(message),
            }
        })?;
        if file.format != FORMAT {
            return Err(toml_err(format!(
                "`format` = \"{}\" is not supported (expected \"{FORMAT}\")",
                excerpt(&file.format)
            )));
        }
        let [lo, hi] = file.valid_pixel_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(toml_err(format!(
                "`valid_pixel_range` = [{lo}, {hi}] must be two finite rows, low < high"
            )));
        }
        let model = file.model.model().map_err(toml_err)?;
        check_pole(&model, file.valid_pixel_range)
            .map_err(|e| toml_err(format!("`model`: {e}")))?;
        for (i, f) in file.fits.iter().enumerate() {
            let bad = |key: &str, v: f64| {
                toml_err(format!(
                    "`fits[{i}].{key}` = {v} must be a finite, non-negative number"
                ))
            };
            for (key, v) in [("rms_m", f.rms_m), ("max_abs_m", f.max_abs_m)]
                .into_iter()
                .chain(f.cv_rms_m.map(|v| ("cv_rms_m", v)))
            {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(key, v));
                }
            }
            if f.n == 0 {
                return Err(toml_err(format!("`fits[{i}].n` must be at least 1")));
            }
            if file.fits[..i].iter().any(|g| g.model == f.model) {
                return Err(toml_err(format!(
                    "`fits[{i}]`: model {} is reported twice",
                    f.model
                )));
            }
        }
        Ok(Calibration {
            model,
            fits: file.fits,
            reason: file.reason,
            source: file.source,
            valid_pixel_range: file.valid_pixel_range,
        })
    }

    /// Loads a calibration TOML, or a pairs CSV which is then fitted with
    /// [`fit_best`](super::fit_best). The kind is told by content; the `.csv` extension only
    /// decides for a file that looks like neither.
    pub fn load(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = read_text(path)?;
        let origin = path.display().to_string();
        let Some(first) = text.lines().map(clean_line).find(|l| !l.is_empty()) else {
            return Err(CalibrationError::Data {
                origin,
                message: format!(
                    "the file is empty (expected a calibration TOML or a `{CSV_HEADER}` CSV)"
                ),
            });
        };
        let toml_like = first.starts_with('[') || first.starts_with('#') || first.contains('=');
        let csv_ext = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        // A CSV with a wrong header should be told about its header, not about TOML syntax.
        if is_csv_header(first) || (!toml_like && (csv_ext || first.contains(','))) {
            let pairs = parse_pairs_csv(&text, &origin)?;
            let mut cal = fit_best_named(&pairs, &origin)?;
            cal.source = origin;
            Ok(cal)
        } else {
            Calibration::from_toml_str(&text, &origin)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fit::fit_best;
    use super::super::synthetic::{pinhole_pairs, steep_camera};
    use super::*;

    fn parse_err(text: &str) -> String {
        match parse_pairs_csv(text, "t.csv") {
            Ok(p) => panic!("expected an error, parsed {} pairs", p.len()),
            Err(e) => e.to_string(),
        }
    }

    const GOOD: &str = "pixel_y,robot_z_m\n200,0.1\n180,0.2\n160,0.3\n140,0.4\n";

    #[test]
    fn parses_good_csv_with_bom_crlf_and_blank_lines() {
        let text = "\u{feff}pixel_y, robot_z_m\r\n200,0.1\r\n\r\n180,0.2\r\n# a comment\r\n160,0.3\r\n140 , 0.4\r\n";
        let pairs = parse_pairs_csv(text, "t.csv").expect("parses");
        assert_eq!(pairs.len(), 4);
        assert_eq!(
            pairs[3],
            Pair {
                pixel_y: 140.0,
                robot_z_m: 0.4
            }
        );
        assert_eq!(parse_pairs_csv(GOOD, "t.csv").expect("parses").len(), 4);
    }

    #[test]
    fn bad_csv_input_is_an_error() {
        assert!(parse_err("").contains("no data"));
        assert!(parse_err("\n\n").contains("no data"));
        assert!(parse_err("200,0.1\n180,0.2\n").contains("line 1: expected the header"));
        assert!(parse_err("y,z\n200,0.1\n").contains("expected the header"));
        let nan = parse_err("pixel_y,robot_z_m\n200,0.1\n180,NaN\n160,0.3\n140,0.4\n");
        assert!(
            nan.contains("t.csv: line 3: robot_z_m `NaN` is not a finite number"),
            "{nan}"
        );
        assert!(
            parse_err("pixel_y,robot_z_m\ninf,0.1\n180,0.2\n160,0.3\n140,0.4\n")
                .contains("line 2: pixel_y `inf`")
        );
        assert!(
            parse_err("pixel_y,robot_z_m\n200,0.1\n180\n160,0.3\n140,0.4\n")
                .contains("line 3: expected 2 fields")
        );
        assert!(parse_err("pixel_y,robot_z_m\n200,0.1,7\n").contains("line 2: expected 2 fields"));
        assert!(
            parse_err("pixel_y,robot_z_m\n200,abc\n").contains("robot_z_m `abc` is not a number")
        );
        assert!(
            parse_err("pixel_y,robot_z_m\n200,0.1\n180,0.2\n160,0.3\n")
                .contains("at least 4 pairs, found 3")
        );
        assert!(parse_err("pixel_y,robot_z_m\n").contains("at least 4 pairs, found 0"));
        let same_row = parse_err("pixel_y,robot_z_m\n200,0.1\n200,0.2\n200,0.3\n200,0.4\n");
        assert!(
            same_row.contains("3 distinct pixel rows, found 1"),
            "{same_row}"
        );
        let two_rows = parse_err("pixel_y,robot_z_m\n200,0.1\n200,0.2\n180,0.3\n180,0.4\n");
        assert!(two_rows.contains("found 2"), "{two_rows}");
        let same_z = parse_err("pixel_y,robot_z_m\n200,0.1\n190,0.1\n180,0.1\n170,0.1\n");
        assert!(
            same_z.contains("3 distinct robot heights, found 1"),
            "{same_z}"
        );
    }

    fn sample_calibration() -> Calibration {
        let mut cal = fit_best(&pinhole_pairs(&steep_camera(), 8, 10, 0.3, 11)).expect("fit_best");
        cal.source = "synthetic \"pinhole\"".to_owned();
        cal
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let cal = sample_calibration();
        let text = cal.to_toml();
        let back = Calibration::from_toml_str(&text, "mem").expect("reads its own output");
        assert_eq!(back, cal, "{text}");
        assert!(
            text.contains("format = \"evcatch-calibration/1\""),
            "{text}"
        );
        assert!(text.contains("name = \"homography\""), "{text}");
        assert!(
            text.contains("[[fits]]") && text.contains("cv_rms_m"),
            "{text}"
        );
    }

    #[test]
    fn minimal_hand_written_toml_is_accepted() {
        let text = "format = \"evcatch-calibration/1\"\nvalid_pixel_range = [100, 220]\n\n[model]\nname = \"quadratic\"\na = 0\nb = -0.005\nc = 1.1\n";
        let cal = Calibration::from_toml_str(text, "mem").expect("minimal file");
        assert_eq!(
            cal.model,
            CalibrationModel::Quadratic {
                a: 0.0,
                b: -0.005,
                c: 1.1
            }
        );
        assert!((cal.height_m(200.0) - 0.1).abs() < 1e-12);
        assert!(cal.fits.is_empty() && cal.in_range(150.0) && !cal.in_range(99.0));
    }

    #[test]
    fn documented_toml_example_is_valid() {
        let source = include_str!("file.rs");
        let example: String = source
            .lines()
            .skip_while(|l| *l != "//! ```toml")
            .skip(1)
            .take_while(|l| *l != "//! ```")
            .map(|l| format!("{}\n", l.trim_start_matches("//!").trim_start()))
            .collect();
        let cal = Calibration::from_toml_str(&example, "module doc")
            .expect("the documented example parses");
        assert_eq!(cal.model.name(), "homography");
        assert_eq!(cal.fits.len(), 2);
        assert!(
            (cal.height_m(219.0) - 0.03).abs() < 5e-3,
            "{}",
            cal.height_m(219.0)
        );
    }

    fn toml_err(text: &str) -> String {
        match Calibration::from_toml_str(text, "c.toml") {
            Ok(c) => panic!("expected an error, got {c:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn bad_toml_is_an_error() {
        let good = sample_calibration().to_toml();
        let unknown = toml_err(&good.replace("[model]\n", "[model]\ncolour = \"red\"\n"));
        assert!(
            unknown.contains("unknown field `colour`") && unknown.contains("line "),
            "{unknown}"
        );
        assert!(toml_err(&format!("extra = 1\n{good}")).contains("unknown field `extra`"));
        let nan = toml_err(&good.replace("\np = ", "\np = nan\nx_p = "));
        assert!(nan.contains("unknown field `x_p`"), "{nan}");
        let h = "format = \"evcatch-calibration/1\"\nvalid_pixel_range = [100.0, 220.0]\n[model]\nname = \"homography\"\n";
        assert!(
            toml_err(&format!("{h}p = nan\nq = 1.0\nr = 0.0\n"))
                .contains("`model.p` = NaN is not a finite number")
        );
        assert!(toml_err(&format!("{h}p = 1.0\nq = 1.0\n")).contains("`model.r` is missing"));
        assert!(
            toml_err(&format!("{h}p = 1.0\nq = 1.0\nr = 0.0\na = 1.0\n"))
                .contains("`model.a` does not belong")
        );
        assert!(
            toml_err(&format!("{h}p = 1.0\nq = 1.0\nr = -0.00625\n"))
                .contains("changes sign at pixel row 160")
        );
        let cubic = toml_err(&good.replace("name = \"homography\"", "name = \"cubic\""));
        assert!(cubic.contains("unknown variant `cubic`"), "{cubic}");
        let fits = toml_err(&good.replacen("model = \"quadratic\"", "model = \"linear\"", 1));
        assert!(fits.contains("unknown variant `linear`"), "{fits}");
        assert!(
            toml_err(&good.replacen("rms_m = ", "rms_m = -1.0\nx = ", 1))
                .contains("unknown field `x`")
        );
        assert!(
            toml_err(&good.replace("evcatch-calibration/1", "evcatch-calibration/9"))
                .contains("not supported")
        );
        assert!(
            toml_err(&good.replace("valid_pixel_range = [", "valid_pixel_range = [300.0, "))
                .contains("valid_pixel_range")
        );
        assert!(toml_err("this is = = not toml").contains("line 1"));
        assert!(toml_err("").contains("missing field `format`"));
        for e in [unknown, cubic, fits] {
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn load_decides_by_content() {
        let dir =
            std::env::temp_dir().join(format!("evcatch-calibration-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let pairs = pinhole_pairs(&steep_camera(), 8, 3, 0.3, 5);
        let csv: String = std::iter::once(CSV_HEADER.to_owned())
            .chain(
                pairs
                    .iter()
                    .map(|p| format!("{},{}", p.pixel_y, p.robot_z_m)),
            )
            .collect::<Vec<_>>()
            .join("\n");
        // A CSV under a neutral name is still a CSV.
        let csv_path = dir.join("pairs.txt");
        std::fs::write(&csv_path, &csv).expect("write");
        let from_csv = Calibration::load(&csv_path).expect("csv loads");
        assert_eq!(from_csv.source, csv_path.display().to_string());
        // A TOML under a .csv name is still a TOML.
        let toml_path = dir.join("calibration.csv");
        std::fs::write(&toml_path, from_csv.to_toml()).expect("write");
        assert_eq!(Calibration::load(&toml_path).expect("toml loads"), from_csv);
        // A .csv with a wrong header reports the header.
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "y;z\n1;2\n").expect("write");
        let e = Calibration::load(&bad).expect_err("bad header").to_string();
        assert!(e.contains("line 1: expected the header"), "{e}");
        let empty = dir.join("empty.toml");
        std::fs::write(&empty, "").expect("write");
        assert!(Calibration::load(&empty).is_err_and(|e| e.to_string().contains("empty")));
        assert!(
            Calibration::load(&dir.join("absent.toml"))
                .is_err_and(|e| e.to_string().contains("cannot read"))
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
