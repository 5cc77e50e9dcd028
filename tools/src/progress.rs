//! Progress of long work (`dataset`, `train`, `finetune`, `eval`, and later `setup`), on stderr
//! only, so stdout stays what other programs read.
//!
//! On a terminal it is an `indicatif` bar with the count, the rate and the time left, redrawn in
//! place. Anywhere else (a file, a pipe, journald) a bar's carriage-return redraws would pile
//! up as thousands of fragments, so it writes one plain line every [`PLAIN_EVERY`] instead, and
//! always one when the work ends:
//!
//! ```text
//! dataset train: 120/300 throws, 4.10/s, 44 s left
//! dataset train: 300/300 throws in 73 s
//! ```
//!
//! A [`Progress`] is shared by reference between worker threads (`inc` takes `&self`); messages
//! that belong between the updates (an epoch's losses, a file done) go through
//! [`Progress::println`], which prints them above the bar instead of through it.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often the plain (non-terminal) form writes a line at most.
pub const PLAIN_EVERY: Duration = Duration::from_secs(5);

/// The bar: `dataset train [=====>    ] 120/300 throws, 4.10/s, 44 s left`, rate and time left
/// written as the plain lines write them.
const BAR_TEMPLATE: &str = "{prefix} [{bar:30}] {pos}/{len} {msg}, {rate}, {left} left";

/// How a [`Progress`] is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// An in-place bar (stderr is a terminal).
    Bar,
    /// A plain line at most every `PLAIN_EVERY` and one at the end (stderr is not a terminal).
    Lines,
}

impl Style {
    /// `Bar` when stderr is a terminal, `Lines` otherwise.
    pub fn for_stderr() -> Style {
        if std::io::stderr().is_terminal() {
            Style::Bar
        } else {
            Style::Lines
        }
    }
}

/// Progress of one piece of work counted in `unit`s out of a known total.
pub struct Progress {
    what: String,
    unit: &'static str,
    total: u64,
    start: Instant,
    shown: Shown,
}

enum Shown {
    Bar(ProgressBar),
    Lines(Mutex<Lines>),
}

/// The plain form's state: the count and when the last line went out.
struct Lines {
    done: u64,
    throttle: Throttle,
}

impl Progress {
    /// Progress of `what` (e.g. `dataset train`), `total` `unit`s (e.g. `throws`), shown as
    /// stderr suits ([`Style::for_stderr`]).
    pub fn new(what: &str, unit: &'static str, total: u64) -> Progress {
        Progress::with_style(what, unit, total, Style::for_stderr())
    }

    /// As [`Progress::new`] with the form chosen by the caller.
    pub fn with_style(what: &str, unit: &'static str, total: u64, style: Style) -> Progress {
        let shown = match style {
            Style::Bar => {
                let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
                // The template is a constant that a test parses; were it refused, the bar
                // would keep indicatif's default look rather than fail the work.
                if let Ok(s) = ProgressStyle::with_template(BAR_TEMPLATE) {
                    bar.set_style(bar_style(s));
                }
                bar.set_prefix(what.to_owned());
                bar.set_message(unit);
                Shown::Bar(bar)
            }
            Style::Lines => Shown::Lines(Mutex::new(Lines {
                done: 0,
                throttle: Throttle::new(PLAIN_EVERY),
            })),
        };
        Progress {
            what: what.to_owned(),
            unit,
            total,
            start: Instant::now(),
            shown,
        }
    }

    /// `n` more units are done.
    pub fn inc(&self, n: u64) {
        match &self.shown {
            Shown::Bar(bar) => bar.inc(n),
            Shown::Lines(lines) => {
                let Ok(mut l) = lines.lock() else { return };
                l.done += n;
                let elapsed = self.start.elapsed();
                // The last unit's line is `finish`'s.
                if l.done < self.total && l.throttle.due(elapsed) {
                    eprintln!("{}", self.line(l.done, elapsed));
                }
            }
        }
    }

    /// A message line (an epoch's losses, a file done): above the bar on a terminal, as it is
    /// elsewhere.
    pub fn println(&self, message: &str) {
        match &self.shown {
            Shown::Bar(bar) => bar.println(message),
            Shown::Lines(_) => eprintln!("{message}"),
        }
    }

    /// The work has ended: the bar is replaced by (and the plain form ends with) one line with
    /// the count and the time taken.
    pub fn finish(self) {
        let done = match &self.shown {
            Shown::Bar(bar) => {
                let done = bar.position();
                bar.finish_and_clear();
                done
            }
            Shown::Lines(lines) => lines.lock().map_or(0, |l| l.done),
        };
        eprintln!(
            "{}",
            final_line(
                &self.what,
                done,
                self.total,
                self.unit,
                self.start.elapsed()
            )
        );
    }

    fn line(&self, done: u64, elapsed: Duration) -> String {
        plain_line(&self.what, done, self.total, self.unit, elapsed)
    }
}

/// The bar's look and its `{rate}` and `{left}` keys.
fn bar_style(s: ProgressStyle) -> ProgressStyle {
    s.progress_chars("=> ")
        .with_key("rate", |p: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = w.write_str(&rate_text(p.per_sec()));
        })
        .with_key("left", |p: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = w.write_str(&duration_text(p.eta().as_secs_f64()));
        })
}

/// Decides when the plain form writes: the first update after each `every` has passed.
#[derive(Debug, Clone)]
pub struct Throttle {
    every: Duration,
    next: Duration,
}

impl Throttle {
    /// A throttle that lets the first update through once `every` has passed since the start.
    pub fn new(every: Duration) -> Throttle {
        Throttle { every, next: every }
    }

    /// Whether an update at `elapsed` since the start should be written (and if so, the next
    /// one only after another `every`).
    pub fn due(&mut self, elapsed: Duration) -> bool {
        if elapsed < self.next {
            return false;
        }
        // Skip whole periods of silence instead of writing a burst to catch up.
        while self.next <= elapsed {
            self.next += self.every;
        }
        true
    }
}

/// The plain form's line: `dataset train: 120/300 throws, 4.10/s, 44 s left`.
pub fn plain_line(what: &str, done: u64, total: u64, unit: &str, elapsed: Duration) -> String {
    let secs = elapsed.as_secs_f64();
    let rate = if secs > 0.0 { done as f64 / secs } else { 0.0 };
    let left = if rate > 0.0 && done < total {
        format!(", {} left", duration_text((total - done) as f64 / rate))
    } else {
        String::new()
    };
    format!("{what}: {done}/{total} {unit}, {}{left}", rate_text(rate))
}

/// The line at the end: `dataset train: 300/300 throws in 73 s`.
pub fn final_line(what: &str, done: u64, total: u64, unit: &str, elapsed: Duration) -> String {
    format!(
        "{what}: {done}/{total} {unit} in {}",
        duration_text(elapsed.as_secs_f64())
    )
}

/// A rate with about three significant digits: per second, or per minute for slow work (an
/// evaluation pass can take minutes).
fn rate_text(rate: f64) -> String {
    if rate >= 100.0 {
        format!("{rate:.0}/s")
    } else if rate >= 10.0 {
        format!("{rate:.1}/s")
    } else if rate >= 0.1 {
        format!("{rate:.2}/s")
    } else {
        format!("{:.2}/min", rate * 60.0)
    }
}

/// Seconds as `44 s`, `12 min 5 s` or `3 h 20 min`.
fn duration_text(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s < 60 {
        format!("{s} s")
    } else if s < 3600 {
        format!("{} min {} s", s / 60, s % 60)
    } else {
        format!("{} h {} min", s / 3600, s % 3600 / 60)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    #[test]
    fn the_plain_form_writes_at_most_once_per_period() {
        let mut t = Throttle::new(secs(5.0));
        // Updates every 0.1 s for 30 s: one line per 5 s, not 300.
        let written = (1..=300).filter(|k| t.due(secs(*k as f64 * 0.1))).count();
        assert_eq!(written, 6);
        // After a long silence one line, not a burst.
        let mut t = Throttle::new(secs(5.0));
        assert!(!t.due(secs(1.0)));
        assert!(t.due(secs(27.0)));
        assert!(!t.due(secs(29.0)));
        assert!(t.due(secs(30.0)));
    }

    #[test]
    fn plain_lines_give_count_rate_and_time_left() {
        // 120 of 300 in 30 s: 4 per second, 180 left → 45 s.
        assert_eq!(
            plain_line("dataset train", 120, 300, "throws", secs(30.0)),
            "dataset train: 120/300 throws, 4.00/s, 45 s left"
        );
        // 10 of 1000 in 10 s: 990 s left = 16 min 30 s.
        assert_eq!(
            plain_line("eval", 10, 1000, "passes", secs(10.0)),
            "eval: 10/1000 passes, 1.00/s, 16 min 30 s left"
        );
        // Nothing done yet: no rate to extrapolate from.
        assert_eq!(
            plain_line("train", 0, 30, "epochs", secs(3.0)),
            "train: 0/30 epochs, 0.00/min"
        );
        // Slow work is counted per minute: 1 in 200 s is 0.30/min, 2 left → 400 s.
        assert_eq!(
            plain_line("eval", 1, 3, "passes", secs(200.0)),
            "eval: 1/3 passes, 0.30/min, 6 min 40 s left"
        );
        assert_eq!(
            final_line("dataset val", 50, 50, "throws", secs(7300.0)),
            "dataset val: 50/50 throws in 2 h 1 min"
        );
    }

    #[test]
    fn the_bar_template_parses() {
        assert!(ProgressStyle::with_template(BAR_TEMPLATE).is_ok());
    }

    #[test]
    fn every_form_counts_and_finishes_without_a_terminal() {
        for style in [Style::Bar, Style::Lines] {
            let p = Progress::with_style("test", "items", 4, style);
            std::thread::scope(|s| {
                for _ in 0..2 {
                    s.spawn(|| {
                        p.inc(1);
                        p.inc(1);
                    });
                }
            });
            if let Shown::Bar(bar) = &p.shown {
                assert_eq!(bar.position(), 4);
            }
            if let Shown::Lines(l) = &p.shown {
                assert_eq!(l.lock().expect("not poisoned").done, 4);
            }
            p.println("a message");
            p.finish();
        }
    }
}
