//! `evcatch`: one binary for a whole deployment — run it, start any service, probe channels,
//! print the wire schema, benchmark the IPC.

mod chart;
mod cmd;
mod decode;
mod output;
mod pattern;
pub mod progress;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// evcatch: catch a bouncing ball with a Franka Panda watched by an event camera.
#[derive(Parser)]
#[command(name = "evcatch", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    verb: Verb,
}

#[derive(Subcommand)]
enum Verb {
    /// Start a deployment: the supervisor and every service as separate processes.
    Run(cmd::run::RunArgs),
    /// Ask a running deployment's supervisor: status, restart a service, stop.
    #[command(subcommand)]
    Ctl(cmd::ctl::CtlCmd),
    /// Replace the predictor process of a running deployment without losing a prediction.
    Swap(cmd::ctl::SwapArgs),
    /// Run one service in this process (what the supervisor and systemd units start).
    Service(cmd::service::ServiceCmd),
    /// Inspect and exercise live channels.
    #[command(subcommand)]
    Probe(cmd::probe::ProbeCmd),
    /// Print the wire schema: payload layouts, channels and QoS.
    Schema(cmd::schema::SchemaArgs),
    /// Check a deployment config file: every section, every key.
    Config(cmd::config::ConfigArgs),
    /// Remove the shared-memory leftovers of crashed processes of a deployment.
    Clean(cmd::clean::CleanArgs),
    /// Summarise a recording: format, sensor, events, time range, rates.
    Info(cmd::recording::InfoArgs),
    /// Convert a recording between formats (by the output's extension).
    Convert(cmd::recording::ConvertArgs),
    /// Run a recording through tracker, predictor, planner and the simulated Panda in one process.
    Replay(cmd::replay::ReplayArgs),
    /// Fit the pixel→height calibration to `pixel_y,robot_z_m` pairs.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Score the arm's reference posture on the configured line and search for a faster one.
    Posture(cmd::posture::PostureArgs),
    /// Bring a new lab up from one recorded session: geometry, physics priors, fine-tuned
    /// models, calibration, a deployment config and a report.
    Setup(cmd::setup::SetupArgs),
    /// Simulate throws into a recording and its truth CSV.
    Simulate(cmd::recording::SimulateArgs),
    /// Track a recording with the centre-of-mass tracker: CSV `trajectory,t_us,x_px,y_px`.
    Track(cmd::track::TrackArgs),
    /// Simulate and label the predictor's training data (train/val/test, every sampling).
    Dataset(cmd::learn::DatasetArgs),
    /// Train an LSTM end-point predictor on a dataset.
    Train(cmd::learn::TrainArgs),
    /// Fine-tune a model on recordings (or track CSVs).
    Finetune(cmd::learn::FinetuneArgs),
    /// Predict end points for a track CSV, one row per sample.
    Predict(cmd::learn::PredictArgs),
    /// End-point error along the trajectory for models and the physics baseline.
    Accuracy(cmd::learn::AccuracyArgs),
    /// The seed's results in one command: Fig. 3/4/8 and summary.json on the simulated test
    /// split (and the field recordings with --field).
    Eval(cmd::eval::EvalArgs),
    /// Benchmarks, side by side with a baseline, printed as ratios.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCmd),
}

/// `println!` panics once stdout's reader has gone (`evcatch replay … | head`). Like any shell
/// tool the command then ends quietly, with the status a SIGPIPE death gives (141), its
/// temporaries removed; any other panic keeps the default report.
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.starts_with("failed printing to stdout") && text.contains("Broken pipe") {
            output::remove_temporaries();
            std::process::exit(141);
        }
        default(info);
    }));
}

/// The command line, or clap's own output for `--help` / `--version`. A usage error is one
/// line, as every other error is (clap prints the error, a tip and the usage over five lines):
/// `evcatch: error: …` with the tip appended, exit 2.
fn parse() -> Result<Cli, ExitCode> {
    use clap::Parser;
    use clap::error::ErrorKind;
    Cli::try_parse().map_err(|e| {
        if matches!(
            e.kind(),
            ErrorKind::DisplayHelp
                | ErrorKind::DisplayVersion
                | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
        ) {
            let _ = e.print();
            return if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
        let text = e.render().to_string();
        let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
        let first = lines.next().unwrap_or("bad arguments");
        let mut line = first.strip_prefix("error: ").unwrap_or(first).to_string();
        for tip in lines.filter(|l| l.starts_with("tip:") || l.starts_with("[possible values")) {
            line.push_str("; ");
            line.push_str(tip);
        }
        eprintln!("evcatch: error: {line} (see --help)");
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    let cli = match parse() {
        Ok(c) => c,
        Err(code) => return code,
    };
    match cli.verb {
        Verb::Run(a) => cmd::run::run(a),
        Verb::Ctl(c) => cmd::report(cmd::ctl::run(c)),
        Verb::Swap(a) => cmd::report(cmd::ctl::swap(a)),
        Verb::Service(a) => cmd::service::run(a),
        Verb::Probe(a) => cmd::report(cmd::probe::run(a)),
        Verb::Schema(a) => cmd::report(cmd::schema::run(a)),
        Verb::Config(a) => cmd::report(cmd::config::run(a)),
        Verb::Clean(a) => cmd::report(cmd::clean::run(a)),
        Verb::Bench(a) => cmd::report(cmd::bench::run(a)),
        Verb::Dataset(a) => cmd::report(cmd::learn::dataset(a)),
        Verb::Train(a) => cmd::report(cmd::learn::train_cmd(a)),
        Verb::Finetune(a) => cmd::report(cmd::learn::finetune(a)),
        Verb::Predict(a) => cmd::report(cmd::learn::predict(a)),
        Verb::Accuracy(a) => cmd::report(cmd::learn::accuracy(a)),
        Verb::Eval(a) => cmd::report(cmd::eval::run(a)),
        Verb::Track(a) => cmd::report(cmd::track::run(a)),
        Verb::Info(a) => cmd::report(cmd::recording::info(a)),
        Verb::Convert(a) => cmd::report(cmd::recording::convert(a)),
        Verb::Replay(a) => cmd::report(cmd::replay::run(a)),
        Verb::Calibrate(a) => cmd::report(cmd::calibrate::run(a)),
        Verb::Posture(a) => cmd::report(cmd::posture::run(a)),
        Verb::Setup(a) => cmd::report(cmd::setup::run(a)),
        Verb::Simulate(a) => cmd::report(cmd::recording::simulate(a)),
    }
}
