//! A table of CLI runs that must each end with a given exit code and, when they fail, one
//! `evcatch: error:` line saying a given text: the shape of the hostile-input sweeps.

use super::Sandbox;
use std::time::Duration;

/// One row: arguments, expected exit code, and text the error line must contain.
pub struct Case {
    /// What the row tries, for the failure report.
    pub what: &'static str,
    /// The `evcatch` arguments.
    pub args: Vec<String>,
    /// The exit code it must give.
    pub code: i32,
    /// Text its one error line must contain (unchecked for code 0).
    pub says: &'static str,
}

/// A row from string slices.
pub fn case(what: &'static str, args: &[&str], code: i32, says: &'static str) -> Case {
    Case {
        what,
        args: args.iter().map(|s| s.to_string()).collect(),
        code,
        says,
    }
}

/// Runs every row in `sb` (each within `timeout`), then `after` for it; returns what failed:
/// another exit code, a panic, or a failure that is not one error line saying the row's text,
/// and whatever `after` reports.
pub fn run_cases(
    sb: &mut Sandbox,
    cases: &[Case],
    timeout: Duration,
    mut after: impl FnMut(&Sandbox, &Case) -> Option<String>,
) -> Vec<String> {
    let mut failures = vec![];
    for c in cases {
        let mut cmd = sb.evcatch();
        cmd.args(&c.args);
        let done = sb.run(cmd, timeout);
        let code = done.status.code();
        let lines = done.stderr_lines();
        let ok = code == Some(c.code)
            && !done.stderr.contains("panicked")
            && (c.code == 0
                || (lines.len() == 1
                    && lines[0].starts_with("evcatch: error:")
                    && lines[0].contains(c.says)));
        if !ok {
            failures.push(format!(
                "{}: exit {code:?}, stderr:\n{}",
                c.what, done.stderr
            ));
        }
        failures.extend(after(sb, c));
    }
    failures
}
