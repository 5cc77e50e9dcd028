//! The structured result of a benchmark and its rendering as one Markdown table or a JSON
//! array — what `evcatch bench all` combines from the component benchmarks.
//!
//! Every benchmark turns its own measurement into [`Row`]s so that one report can put them
//! side by side; rendering is kept pure (rows in, text out) so it can be tested without
//! running anything.

use serde::Serialize;

/// The figure a measurement is compared with, measured in the same run (or, for the
/// decoder-memory check, the same program on a shorter input).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Baseline {
    /// What the baseline is, e.g. "iceoryx2 method p50".
    pub what: String,
    /// Its value, in the row's unit.
    pub value: f64,
}

/// One line of the combined report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Foundation, Camera, Tracker, Predictor or Pipeline: the part of the system measured.
    pub group: &'static str,
    /// What was measured, specific enough to be read alone (mode, size, sample count).
    pub name: String,
    /// The measured value; NaN when the measurement produced no sample (JSON: null).
    pub value: f64,
    /// Unit of `value` and of the baseline's value.
    pub unit: String,
    /// What the value is compared with, when there is a comparable baseline.
    pub baseline: Option<Baseline>,
    /// The requirement, as text (e.g. "ratio ≤ 1.5", "≤ 150 µs").
    pub target: Option<String>,
    /// value ÷ baseline, or value ÷ the target's number when there is no baseline; the
    /// LSTM step rows give the speed-up (baseline ÷ value) instead — each row's target says
    /// which direction is good.
    pub ratio: Option<f64>,
    /// Whether the target is met; None when there is no target or no value to judge.
    pub met: Option<bool>,
}

impl Row {
    /// A row with a value only; the builders below add what it is compared with.
    pub fn new(
        group: &'static str,
        name: impl Into<String>,
        value: f64,
        unit: impl Into<String>,
    ) -> Self {
        Row {
            group,
            name: name.into(),
            value,
            unit: unit.into(),
            baseline: None,
            target: None,
            ratio: None,
            met: None,
        }
    }

    /// Adds the baseline and the ratio value ÷ baseline.
    pub fn vs(mut self, what: impl Into<String>, value: f64) -> Self {
        self.ratio = Some(self.value / value);
        self.baseline = Some(Baseline {
            what: what.into(),
            value,
        });
        self
    }

    /// Sets the ratio explicitly (the LSTM rows report a speed-up, baseline ÷ value).
    pub fn ratio(mut self, r: f64) -> Self {
        self.ratio = Some(r);
        self
    }

    /// Adds the target and whether it is met. A verdict on a NaN (no samples) would be a
    /// lie either way, so it is left empty then.
    pub fn target(mut self, text: impl Into<String>, met: bool) -> Self {
        self.target = Some(text.into());
        let judged = self.value.is_finite() && self.ratio.is_none_or(f64::is_finite);
        self.met = judged.then_some(met);
        self
    }
}

/// What one benchmark contributes to the combined report: its rows and, for every part it
/// could not measure, a one-line reason.
#[derive(Debug, Default)]
pub struct Section {
    /// The measured rows.
    pub rows: Vec<Row>,
    /// One line per part left out (missing recordings, missing Python package, …).
    pub skipped: Vec<String>,
}

/// A number with about three significant digits: enough to compare with a baseline, few
/// enough to read in a table. Non-finite values (no samples, a 0/0 ratio) print as "n/a".
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.1 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Makes text safe inside a Markdown table cell: a `|` would start a new column and a
/// newline would end the row.
fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace(['\n', '\r'], " ")
}

/// The Markdown table: group | benchmark | value | baseline | ratio | target | met.
/// Missing entries are "—"; an unmet target is bold so it stands out.
pub fn markdown_table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| group | benchmark | value | baseline | ratio | target | met |\n|---|---|---:|---|---:|---|---|\n",
    );
    for r in rows {
        let value = if r.unit.is_empty() {
            num(r.value)
        } else {
            format!("{} {}", num(r.value), r.unit)
        };
        let baseline = match &r.baseline {
            Some(b) if r.unit.is_empty() => format!("{}: {}", b.what, num(b.value)),
            Some(b) => format!("{}: {} {}", b.what, num(b.value), r.unit),
            None => "—".into(),
        };
        let ratio = r.ratio.map_or_else(
            || "—".into(),
            |x| {
                if x.is_finite() {
                    format!("{x:.2}")
                } else {
                    "n/a".into()
                }
            },
        );
        let met = match r.met {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "—",
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            cell(r.group),
            cell(&r.name),
            cell(&value),
            cell(&baseline),
            ratio,
            cell(r.target.as_deref().unwrap_or("—")),
            met
        ));
    }
    s
}

/// The rows as a pretty JSON array (non-finite numbers become null, as serde_json writes
/// them), ending in a newline so the file is a well-formed text file.
pub fn json_array(rows: &[Row]) -> Result<String, serde_json::Error> {
    serde_json::to_string_pretty(rows).map(|mut s| {
        s.push('\n');
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows() -> Vec<Row> {
        vec![
            Row::new("Foundation", "IPC one hop p50, busy-poll", 0.78, "µs")
                .vs("iceoryx2 method p50", 0.66)
                .target("ratio ≤ 1.5", 0.78 / 0.66 <= 1.5),
            Row::new("Pipeline", "track → command p50 | WaitSet", 180.0, "µs")
                .ratio(1.2)
                .target("≤ 150 µs", false),
            Row::new("Tracker", "batch latency p99", f64::NAN, "µs"),
            Row::new("Camera", "decoder RSS", 0.0, "").vs("1× file", 0.0),
        ]
    }

    #[test]
    fn numbers_keep_about_three_significant_digits() {
        let got: Vec<String> = [
            0.0,
            0.0123,
            0.78,
            1.04,
            45.54,
            123.4,
            203456.0,
            -2.5,
            f64::NAN,
            f64::INFINITY,
        ]
        .map(num)
        .to_vec();
        assert_eq!(
            got,
            [
                "0", "0.012", "0.78", "1.04", "45.5", "123", "203456", "-2.50", "n/a", "n/a"
            ]
        );
    }

    #[test]
    fn markdown_has_one_line_per_row_with_ratio_and_met() {
        let t = markdown_table(&rows());
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2 + 4);
        assert_eq!(
            lines[0],
            "| group | benchmark | value | baseline | ratio | target | met |"
        );
        assert_eq!(
            lines[2],
            "| Foundation | IPC one hop p50, busy-poll | 0.78 µs | iceoryx2 method p50: 0.66 µs | 1.18 | ratio ≤ 1.5 | yes |"
        );
        // A `|` in a name is escaped, an unmet target is bold.
        assert_eq!(
            lines[3],
            "| Pipeline | track → command p50 \\| WaitSet | 180 µs | — | 1.20 | ≤ 150 µs | **no** |"
        );
        // No samples: value n/a, nothing to compare, no verdict.
        assert_eq!(
            lines[4],
            "| Tracker | batch latency p99 | n/a µs | — | — | — | — |"
        );
        // 0 / 0 is not a ratio; an empty unit adds no trailing space.
        assert_eq!(
            lines[5],
            "| Camera | decoder RSS | 0 | 1× file: 0 | n/a | — | — |"
        );
    }

    #[test]
    fn a_target_on_a_missing_value_has_no_verdict() {
        assert_eq!(
            Row::new("Pipeline", "x", f64::NAN, "µs")
                .target("≤ 1 ms", false)
                .met,
            None
        );
        assert_eq!(
            Row::new("Pipeline", "x", 2.0, "µs")
                .vs("b", 0.0)
                .target("ratio ≤ 1.5", false)
                .met,
            None
        );
        assert_eq!(
            Row::new("Pipeline", "x", 2.0, "µs")
                .target("≤ 1 ms", true)
                .met,
            Some(true)
        );
    }

    #[test]
    fn json_is_an_array_of_rows_with_null_for_missing() {
        let v: serde_json::Value =
            serde_json::from_str(&json_array(&rows()).expect("serialises")).expect("valid JSON");
        let a = v.as_array().expect("an array");
        assert_eq!(a.len(), 4);
        assert_eq!(a[0]["group"], "Foundation");
        assert_eq!(a[0]["baseline"]["what"], "iceoryx2 method p50");
        assert_eq!(a[0]["baseline"]["value"], 0.66);
        assert_eq!(a[0]["met"], true);
        assert_eq!(a[1]["met"], false);
        assert_eq!(a[1]["baseline"], serde_json::Value::Null);
        assert_eq!(a[2]["value"], serde_json::Value::Null);
        assert_eq!(a[2]["target"], serde_json::Value::Null);
        assert_eq!(a[3]["ratio"], serde_json::Value::Null);
    }
}
