//! The process shell every service shares: arguments → config → logging → node → heartbeat →
//! the service's loop → orderly shutdown, with one exit-code convention.

use crate::config::{ConfigError, ConfigFile, DeploymentConfig, Validate, WaitMode};
use crate::heartbeat::{Counters, Heartbeat};
use crate::ipc::{Ipc, IpcError};
use crate::signals;
use ipc_schema::channels::HealthCh;
use ipc_schema::{HealthState, ServiceKind};
use serde::de::DeserializeOwned;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Exit code for a bad configuration or bad arguments.
pub const EXIT_CONFIG: u8 = 2;
/// Exit code for a failure at run time.
pub const EXIT_RUNTIME: u8 = 1;

/// Environment variable through which the supervisor passes a service's generation.
pub const GENERATION_ENV: &str = "EVCATCH_GENERATION";

/// The command line every service binary takes (also `evcatch service <name>`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ServiceArgs {
    /// Deployment config (TOML, a section per service); defaults run the simulation.
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Generation of this process (set by the supervisor; +1 per restart or swap).
    #[arg(long, env = GENERATION_ENV, default_value_t = 0)]
    pub generation: u32,
}

/// Why a service stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Bad configuration (exit code 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An IPC failure (exit code 1).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Anything else at run time (exit code 1).
    #[error("{0}")]
    Runtime(String),
}

impl From<String> for ServiceError {
    fn from(s: String) -> Self {
        ServiceError::Runtime(s)
    }
}

impl ServiceError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            ServiceError::Config(_) => EXIT_CONFIG,
            _ => EXIT_RUNTIME,
        }
    }
}

/// What a running service gets from the shell.
#[derive(Debug)]
pub struct ServiceContext {
    /// Which service this is.
    pub kind: ServiceKind,
    /// The whole configuration file.
    pub file: ConfigFile,
    /// `[deployment]`.
    pub deployment: DeploymentConfig,
    /// The node and port factory.
    pub ipc: Ipc,
    /// The heartbeat publisher.
    pub heartbeat: Heartbeat,
    /// Traffic counters, reported in every heartbeat.
    pub counters: Counters,
    /// Generation of this process.
    pub generation: u32,
    /// This service's claim in its deployment (one process per service).
    pub claim: crate::service_lock::ServiceClaim,
    /// The claim, held; `None` for a hot-swap standby until it takes over.
    pub service_lock: Option<crate::service_lock::ServiceLock>,
}

impl ServiceContext {
    /// The longest sleep of the wait loop.
    pub fn tick(&self) -> Duration {
        Duration::from_millis(self.deployment.tick_ms)
    }

    /// The wait mode of this service: its section's override, else the deployment's.
    pub fn wait_mode(&self, section_override: Option<WaitMode>) -> WaitMode {
        section_override.unwrap_or(self.deployment.wait)
    }

    /// Runs the standard loop until shutdown: wakes on any of `listeners` (or every tick),
    /// calls `drain` to empty the inboxes, and beats the heartbeat when due. `mode` must be the
    /// one the inboxes were opened for (`wait_mode`).
    pub fn serve(
        &mut self,
        mode: WaitMode,
        listeners: &[Option<&iceoryx2::port::listener::Listener<crate::ipc::Svc>>],
        mut drain: impl FnMut(&mut Counters) -> Result<crate::Flow, ServiceError>,
    ) -> Result<crate::LoopExit, ServiceError> {
        let tick = self
            .tick()
            .min(Duration::from_millis(self.deployment.heartbeat_ms));
        self.heartbeat.beat(HealthState::Ready, &self.counters)?;
        tracing::info!(?mode, inputs = listeners.len(), "{} ready", self.kind);
        let exit = crate::wait_loop::run(listeners, mode, tick, || {
            let flow = drain(&mut self.counters)?;
            self.heartbeat
                .beat_if_due(HealthState::Ready, &self.counters)?;
            Ok(flow)
        });
        // Shutdown begins here (the supervisor still has to stop its children).
        crate::notify::on_loop_exit(&self.counters);
        exit
    }

    /// Runs a source's loop until shutdown: `body` does the work that is due and returns when
    /// it wants to run next (None = at the next tick); between calls the thread sleeps, never
    /// longer than a tick, so heartbeats and shutdown requests are served in time.
    pub fn run_timed(
        &mut self,
        mut body: impl FnMut(&mut Counters) -> Result<Option<std::time::Instant>, ServiceError>,
    ) -> Result<(), ServiceError> {
        self.heartbeat.beat(HealthState::Ready, &self.counters)?;
        tracing::info!("{} ready", self.kind);
        let tick = self
            .tick()
            .min(Duration::from_millis(self.deployment.heartbeat_ms));
        while !signals::shutdown_requested() {
            let next = body(&mut self.counters)?;
            self.heartbeat
                .beat_if_due(HealthState::Ready, &self.counters)?;
            let now = std::time::Instant::now();
            let wake = next.unwrap_or(now + tick).min(now + tick);
            if let Some(d) = wake.checked_duration_since(now) {
                std::thread::sleep(d);
            }
        }
        crate::notify::on_loop_exit(&self.counters);
        Ok(())
    }

    /// Beats the heartbeat if due, as `Ready`.
    pub fn beat_if_due(&mut self) -> Result<(), ServiceError> {
        Ok(self
            .heartbeat
            .beat_if_due(HealthState::Ready, &self.counters)?)
    }
}

/// One service's process shell: its config section and its loop.
pub trait ServiceShell {
    /// Which service.
    const KIND: ServiceKind;
    /// Its `[section]` in the config file.
    type Config: DeserializeOwned + Default + Validate;
    /// Opens the service's ports and runs until shutdown.
    fn run(ctx: &mut ServiceContext, config: Self::Config) -> Result<(), ServiceError>;
}

/// Loads the deployment config named by `args` (defaults when none).
pub fn load_config(args: &ServiceArgs) -> Result<(ConfigFile, DeploymentConfig), ConfigError> {
    let file = match &args.config {
        Some(p) => ConfigFile::load(p)?,
        None => ConfigFile::defaults(),
    };
    let dep: DeploymentConfig = file.section("deployment")?;
    Ok((file, dep))
}

/// Runs service `S` as this process: the body of every service binary and of
/// `evcatch service <name>`. Prints one line and returns 2 on a config error, 1 on a runtime
/// error, 0 after a clean shutdown.
pub fn service_main<S: ServiceShell>(args: &ServiceArgs) -> ExitCode {
    match run_service::<S>(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = e.exit_code();
            // One clear line, whether or not logging came up.
            eprintln!("evcatch-{}: error: {e}", S::KIND);
            ExitCode::from(code)
        }
    }
}

fn run_service<S: ServiceShell>(args: &ServiceArgs) -> Result<(), ServiceError> {
    let (file, deployment) = load_config(args)?;
    let config: S::Config = file.section(S::KIND.as_str())?;
    crate::logging::init(&deployment.log, S::KIND.as_str());
    signals::install().map_err(ServiceError::Runtime)?;
    if deployment.iceoryx2_config.is_some() {
        // A missing or broken iceoryx2 file is the config's fault (exit 2: no restart loop).
        crate::ipc::iceoryx2_config(&file, &deployment)
            .map_err(|e| file.value_error("deployment", "iceoryx2_config", e.to_string()))?;
    }
    let node_name = format!("{}-{}", S::KIND, std::process::id());
    let ipc = Ipc::new(&file, &deployment, &node_name)?;
    let claim =
        crate::service_lock::ServiceClaim::new(ipc.config(), ipc.instance(), S::KIND.as_str());
    // A hot-swap standby runs beside the predictor it replaces: it claims the name once that
    // one has handed over.
    let standby = S::KIND == ServiceKind::Predictor && crate::control::is_swap_standby();
    let service_lock = if standby {
        None
    } else {
        // A second copy is the operator's mistake, not a crash: exit 2, never restarted.
        Some(claim.acquire().map_err(|m| {
            ServiceError::Config(ConfigError::Section {
                path: file.path().to_path_buf(),
                section: "deployment".into(),
                message: m,
            })
        })?)
    };
    let health = ipc.outbox::<HealthCh>()?;
    let heartbeat = Heartbeat::new(
        health,
        S::KIND,
        args.generation,
        Duration::from_millis(deployment.heartbeat_ms),
    );
    crate::notify::check_heartbeat_period(Duration::from_millis(deployment.heartbeat_ms));
    let mut ctx = ServiceContext {
        kind: S::KIND,
        file,
        deployment,
        ipc,
        heartbeat,
        counters: Counters::default(),
        generation: args.generation,
        claim,
        service_lock,
    };
    ctx.heartbeat.beat(HealthState::Starting, &ctx.counters)?;
    tracing::info!(
        instance = ctx.ipc.instance(),
        generation = ctx.generation,
        pid = std::process::id(),
        "{} starting",
        S::KIND
    );
    let result = S::run(&mut ctx, config);
    let _ = ctx.heartbeat.beat(HealthState::Stopping, &ctx.counters);
    // The last node of a domain to go removes iceoryx2's per-domain segment, which otherwise
    // stays in /dev/shm for good: the supervisor does it for a deployment, this for services
    // run on their own (per-service systemd units). With others alive it only sweeps the dead.
    let cleanup = Ipc::cleanup_domain(ctx.ipc.config(), Some(ctx.ipc.node()));
    tracing::debug!(
        others_alive = cleanup.others_alive,
        segment_removed = cleanup.segment_removed,
        "domain cleaned"
    );
    match &result {
        Ok(()) => tracing::info!(
            received = ctx.counters.received,
            published = ctx.counters.published,
            dropped = ctx.counters.dropped,
            "{} stopped",
            S::KIND
        ),
        Err(e) => tracing::error!("{} failed: {e}", S::KIND),
    }
    result
}

/// Defines `main` of a service binary: parses `ServiceArgs` and calls `service_main::<$shell>`.
#[macro_export]
macro_rules! service_binary {
    ($shell:ty, $name:literal, $about:literal) => {
        #[derive(clap::Parser)]
        #[command(name = $name, version, about = $about)]
        struct Cli {
            #[command(flatten)]
            args: $crate::ServiceArgs,
        }

        fn main() -> std::process::ExitCode {
            $crate::service_main::<$shell>(&<Cli as clap::Parser>::parse().args)
        }
    };
}
