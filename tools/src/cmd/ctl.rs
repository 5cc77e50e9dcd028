//! `evcatch ctl` and `evcatch swap`: talk to a running supervisor over its control service.

use super::{CliError, tool_ipc};
use evcatch_runtime::control::ControlClient;
use ipc_schema::{ControlCommand, ControlRequest, ServiceKind};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `evcatch ctl` verbs.
#[derive(clap::Subcommand)]
pub enum CtlCmd {
    /// Every service's pid, generation, state, restarts and counters (JSON).
    Status {
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Restart one service now (not counted against its restart intensity).
    Restart {
        /// camera, tracker, predictor, planner or franka.
        service: String,
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
    /// Stop the whole deployment in order.
    Stop {
        /// Deployment config.
        #[arg(long, short = 'c')]
        config: Option<PathBuf>,
    },
}

/// Options of `evcatch swap`.
#[derive(clap::Args)]
pub struct SwapArgs {
    /// The service to replace (only `predictor`).
    service: String,
    /// A model for the new process (default: the config's).
    #[arg(long)]
    model: Option<PathBuf>,
    /// An executable for the new process (default: the supervisor's choice).
    #[arg(long)]
    exec: Option<PathBuf>,
    /// How long to wait for the hand-over, s.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Deployment config.
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
}

const ANSWER: Duration = Duration::from_secs(5);

fn request(
    command: ControlCommand,
    service: Option<&str>,
    arg: &str,
) -> Result<ControlRequest, CliError> {
    let mut r = ControlRequest {
        command: command as u8,
        ..ControlRequest::default()
    };
    if let Some(s) = service {
        let k = ServiceKind::from_name(s)
            .filter(|k| *k != ServiceKind::Supervisor)
            .ok_or_else(|| {
                CliError::Usage(format!(
                    "unknown service `{s}` (camera, tracker, predictor, planner, franka)"
                ))
            })?;
        r.service = k as u8;
    }
    if !r.set_arg(arg) {
        return Err(CliError::Usage(format!(
            "argument longer than {} bytes",
            ipc_schema::CONTROL_ARG_BYTES
        )));
    }
    Ok(r)
}

fn call(client: &ControlClient, r: ControlRequest) -> Result<serde_json::Value, CliError> {
    let text = client.call(r, ANSWER)?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| CliError::Other(format!("bad answer from the supervisor: {e}")))?;
    if v["ok"] != serde_json::Value::Bool(true) {
        return Err(CliError::Other(
            v["error"]
                .as_str()
                .unwrap_or("the supervisor refused")
                .to_string(),
        ));
    }
    Ok(v)
}

/// Runs a ctl verb and prints the answer.
pub fn run(cmd: CtlCmd) -> Result<(), CliError> {
    let (config, r) = match cmd {
        CtlCmd::Status { config } => (config, request(ControlCommand::Status, None, "")?),
        CtlCmd::Restart { service, config } => (
            config,
            request(ControlCommand::Restart, Some(&service), "")?,
        ),
        CtlCmd::Stop { config } => (config, request(ControlCommand::Stop, None, "")?),
    };
    let ipc = tool_ipc(config, "ctl")?;
    let client = ControlClient::new(&ipc)?;
    let v = call(&client, r)?;
    let text = serde_json::to_string_pretty(&v).map_err(|e| CliError::Other(e.to_string()))?;
    // A closed pipe (`| head`) is not an error of ours.
    let _ = writeln!(std::io::stdout(), "{text}");
    Ok(())
}

/// Asks for a hot-swap and waits until it is done or failed.
pub fn swap(a: SwapArgs) -> Result<(), CliError> {
    if a.service != "predictor" {
        return Err(CliError::Usage(
            "only the predictor can be hot-swapped".into(),
        ));
    }
    let timeout = super::seconds_arg("--timeout", a.timeout).map_err(CliError::Usage)?;
    let mut arg = String::new();
    // The baseline by its name, as `[predictor] model` takes it (no file).
    let physics = a
        .model
        .as_deref()
        .is_some_and(|m| m.as_os_str() == evcatch_predictor::spec::PHYSICS);
    if physics {
        arg.push_str(&format!("model={}\n", evcatch_predictor::spec::PHYSICS));
    }
    let model = a.model.as_ref().filter(|_| !physics);
    for (k, p) in [("model", &model.cloned()), ("exec", &a.exec)] {
        if let Some(p) = p {
            let abs = std::path::absolute(p)
                .map_err(|e| CliError::Other(format!("{}: {e}", p.display())))?;
            if !abs.exists() {
                return Err(CliError::Usage(format!(
                    "--{k} {}: no such file",
                    p.display()
                )));
            }
            arg.push_str(&format!("{k}={}\n", abs.display()));
        }
    }
    if let Some(m) = model {
        super::config_files::check_swap_model(a.config.clone(), m)?;
    }
    let ipc = tool_ipc(a.config, "swap")?;
    let client = ControlClient::new(&ipc)?;
    let before = call(&client, request(ControlCommand::Status, None, "")?)?;
    let completed = before["swap"]["completed"].as_u64().unwrap_or(0);
    let started = call(
        &client,
        request(ControlCommand::Swap, Some("predictor"), &arg)?,
    )?;
    eprintln!(
        "swap: new predictor generation {} starting",
        started["generation"]
    );
    let deadline = Instant::now() + timeout.max(Duration::from_millis(100));
    loop {
        std::thread::sleep(Duration::from_millis(20));
        // A supervisor that stops meanwhile (`ctl stop`, SIGTERM) stops the standby too.
        let s = call(&client, request(ControlCommand::Status, None, "")?).map_err(|e| {
            CliError::Other(format!(
                "swap: the supervisor stopped answering during the swap (a stopping deployment \
                 stops the new predictor too): {e}"
            ))
        })?;
        let swap = &s["swap"];
        if !swap["in_progress"].as_bool().unwrap_or(false) {
            let result = swap["last_result"].as_str().unwrap_or("").to_string();
            if swap["completed"].as_u64().unwrap_or(0) > completed {
                println!("swap {result}");
                return Ok(());
            }
            return Err(CliError::Other(format!("swap {result}")));
        }
        if Instant::now() > deadline {
            return Err(CliError::Other(format!(
                "swap still in progress after {} s",
                a.timeout
            )));
        }
    }
}
