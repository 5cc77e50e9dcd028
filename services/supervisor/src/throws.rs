//! One line per judged throw on standard output (what `evcatch run` shows), and a summary.

use ipc_schema::{CommandKind, Outcome, RobotCommand};
use std::collections::BTreeMap;

/// The planner's commands and the referee's verdicts, joined by trajectory.
#[derive(Debug, Default)]
pub struct ThrowReport {
    /// Per trajectory: (first command's start, last command's expected arrival), µs.
    commands: BTreeMap<u32, (i64, i64)>,
    judged: Vec<Outcome>,
}

impl ThrowReport {
    /// Takes a robot command.
    pub fn command(&mut self, c: &RobotCommand) {
        if matches!(
            CommandKind::try_from(c.kind),
            Ok(CommandKind::Move | CommandKind::Retarget)
        ) {
            let e = self
                .commands
                .entry(c.trajectory_id)
                .or_insert((c.start_time_us, c.arrival_time_us));
            e.1 = c.arrival_time_us;
        }
        while self.commands.len() > 64 {
            self.commands.pop_first();
        }
    }

    /// Takes a verdict and prints its line.
    pub fn outcome(&mut self, o: &Outcome) {
        let plan = self.commands.get(&o.trajectory_id).copied();
        let t = o.stamp.data_time_us;
        let (decision, margin) = match plan {
            Some((start, arrive)) => (
                format!("{:6.1} ms", (t - start) as f64 * 1e-3),
                format!("{:+6.1} ms", (t - arrive) as f64 * 1e-3),
            ),
            None => ("     - ".into(), "     - ".into()),
        };
        println!(
            "throw {:3}  {}  error {:+5.1} cm  moved {} before the crossing  arrival margin {}",
            o.throw_id,
            if o.hit == 1 { "HIT " } else { "miss" },
            o.error_z_m * 100.0,
            decision,
            margin
        );
        self.judged.push(*o);
    }

    /// Throws judged so far.
    pub fn judged(&self) -> usize {
        self.judged.len()
    }

    /// Prints the summary line (nothing if no throw was judged).
    pub fn summary(&self) {
        let n = self.judged.len();
        if n == 0 {
            return;
        }
        let hits = self.judged.iter().filter(|o| o.hit == 1).count();
        let mean = self.judged.iter().map(|o| o.error_z_m.abs()).sum::<f64>() / n as f64;
        println!(
            "{n} throws: {hits} hits ({:.1} %), mean |error| {:.1} cm",
            100.0 * hits as f64 / n as f64,
            mean * 100.0
        );
    }
}
