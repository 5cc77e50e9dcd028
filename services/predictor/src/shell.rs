//! The predictor's process shell: one prediction for every valid track sample.

use crate::endpoint::TrackInput;
use crate::handover::Handover;
use crate::lstm::cell::Precision;
use crate::lstm::select::{AUTO_CANDIDATES, KernelChoice};
use crate::physics::PhysicsConfig;
use crate::sample_check::SampleCheck;
use crate::session::Session;
use crate::spec::{PredictorSpec, SpecError};
use evcatch_runtime::ConfigError;
use evcatch_runtime::control::PREDICTOR_MODEL_ENV as MODEL_ENV;
use evcatch_runtime::{
    Flow, ServiceContext, ServiceError, ServiceShell, Validate, WaitMode, monotonic_ns,
};
use ipc_schema::channels::{Predictions, SwapOrders, Track};
use ipc_schema::{Prediction, Sampling, ServiceKind};
use serde::Deserialize;
use std::collections::BTreeMap;

/// `precision` as written in the config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrecisionName {
    /// f32 weights.
    F32,
    /// f16 weights.
    F16,
    /// int16 weights with per-row scales.
    I16,
    /// The faster of i16 and f16 on this CPU, timed once at load and logged
    /// (`lstm::select::AUTO_CANDIDATES`).
    Auto,
}

impl PrecisionName {
    /// The one precision offline tools use for this name: `auto` times the CPU, so replays
    /// and evaluations take its first candidate (i16) to stay reproducible.
    pub fn reproducible(self) -> Precision {
        self.candidates()[0]
    }

    /// The precisions this name allows: one, or the candidates of `auto`.
    pub fn candidates(self) -> &'static [Precision] {
        match self {
            PrecisionName::F32 => &[Precision::F32],
            PrecisionName::F16 => &[Precision::F16],
            PrecisionName::I16 => &[Precision::I16],
            PrecisionName::Auto => &AUTO_CANDIDATES,
        }
    }
}

/// `[predictor]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictorConfig {
    /// A model file (.safetensors, relative to the config file), or `physics` for the
    /// ballistic baseline.
    pub model: String,
    /// The predictor for one `[tracker] sampling` (`events10hz = "…"`), in place of `model`:
    /// the best predictor differs by sampling (the physics baseline converges late at 10 Hz),
    /// and a learned model answers only the sampling it was trained for.
    pub per_sampling: BTreeMap<String, String>,
    /// Weight storage of the run-time step: `f16` (half the memory traffic; predictions within
    /// a few hundredths of a pixel of f32), `i16` (as much traffic as f16, faster and closer
    /// to f32), `f32`, or `auto`: the faster of i16 and f16 on this CPU, timed at load.
    pub precision: PrecisionName,
    /// The step's kernel: `auto` (the fastest this CPU runs, logged at load), `avx512`, `avx2`
    /// or `portable`; `EVCATCH_LSTM_ISA` overrides it (to measure another kernel).
    pub kernel: KernelChoice,
    /// γ over this many predictions (default: 15 / 3 / 1 for events / 33 Hz / 10 Hz).
    pub gamma_n: Option<usize>,
    /// The physics baseline's parameters.
    pub physics: PhysicsConfig,
    /// Overrides `[deployment] wait`.
    pub wait: Option<WaitMode>,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        PredictorConfig {
            model: "physics".into(),
            // Empty: model files are named relative to a config file, which the built-in
            // defaults do not have (deploy/evcatch.toml names the shipped ones).
            per_sampling: BTreeMap::new(),
            precision: PrecisionName::I16,
            kernel: KernelChoice::Auto,
            gamma_n: None,
            physics: PhysicsConfig::default(),
            wait: None,
        }
    }
}

impl PredictorConfig {
    /// The model (or `physics`) this section names for the tracker's `sampling`.
    pub fn model_for(&self, sampling: Sampling) -> &str {
        self.per_sampling
            .get(sampling.as_str())
            .unwrap_or(&self.model)
    }

    /// The predictor this section names for the tracker's `sampling` (model paths relative
    /// to the config file).
    pub fn spec(&self, file: &evcatch_runtime::ConfigFile, sampling: Sampling) -> PredictorSpec {
        let mut spec = PredictorSpec::parse(
            self.model_for(sampling),
            self.precision.reproducible(),
            &self.physics,
            |p| file.resolve(p),
        );
        if let PredictorSpec::Lstm {
            precisions, kernel, ..
        } = &mut spec
        {
            *precisions = self.precision.candidates().to_vec();
            *kernel = self.kernel;
        }
        spec
    }
}

impl Validate for PredictorConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.model.trim().is_empty() {
            return Err(("model", "must be a model file or `physics`".into()));
        }
        for (name, model) in &self.per_sampling {
            if Sampling::from_name(name).is_none() {
                return Err((
                    "per_sampling",
                    format!(
                        "unknown sampling `{name}` (full, events, events33hz, events10hz, frames60hz, frames30hz)"
                    ),
                ));
            }
            if model.trim().is_empty() {
                return Err((
                    "per_sampling",
                    format!("{name}: must be a model file or `physics`"),
                ));
            }
        }
        let mut named = std::iter::once(&self.model).chain(self.per_sampling.values());
        if named.any(|m| m.trim() != crate::spec::PHYSICS) {
            for p in self.precision.candidates() {
                self.kernel.resolve(*p).map_err(|e| ("kernel", e))?;
            }
        }
        if let Some(n) = self.gamma_n {
            evcatch_runtime::limits::check_gamma_n(n).map_err(|m| ("gamma_n", m))?;
        }
        self.physics
            .validate()
            .map_err(|(k, m)| ("physics", format!("{k}: {m}")))
    }
}

/// The sampling the deployment's tracker publishes (`[tracker] sampling`, `events` when
/// unset), read without the tracker's crate: it picks `per_sampling`'s predictor.
pub fn tracker_sampling(file: &evcatch_runtime::ConfigFile) -> Result<Sampling, ConfigError> {
    match file.value_at("tracker.sampling") {
        None => Ok(Sampling::Events),
        Some(v) => v.as_str().and_then(Sampling::from_name).ok_or_else(|| {
            file.value_error("tracker", "sampling", format!("unknown sampling {v}"))
        }),
    }
}

/// Lets `handover` see every answer on the prediction channel (a standby's watch; also its
/// own once serving, so that the queue and its wake-ups are consumed).
fn watch_old(
    watch: &Option<evcatch_runtime::Inbox<Predictions>>,
    handover: &mut Handover,
) -> Result<(), ServiceError> {
    if let Some(w) = watch {
        while let Some(p) = w.receive()? {
            handover.observe(&p);
        }
    }
    Ok(())
}

/// How long a retiring predictor keeps its answers readable after its last one.
const RETIRE_LINGER: std::time::Duration = std::time::Duration::from_millis(50);

/// `evcatch-predictor` / `evcatch service predictor`.
#[derive(Debug)]
pub struct PredictorShell;

impl ServiceShell for PredictorShell {
    const KIND: ServiceKind = ServiceKind::Predictor;
    type Config = PredictorConfig;

    fn run(ctx: &mut ServiceContext, mut config: PredictorConfig) -> Result<(), ServiceError> {
        // A hot-swap may replace the model of the config.
        if let Ok(m) = std::env::var(MODEL_ENV) {
            config.model = m;
            // The swap names the one model to serve, whatever the sampling.
            config.per_sampling.clear();
        }
        let standby = evcatch_runtime::control::is_swap_standby();
        let spec = config.spec(&ctx.file, tracker_sampling(&ctx.file)?);
        let setup: evcatch_geometry::SetupConfig = ctx.file.section("setup")?;
        // A missing, truncated or unfitting model is the config's fault: exit 2, which systemd
        // and the supervisor do not restart into a loop.
        let built = spec.build(&setup).map_err(|e| {
            let key = if matches!(e, SpecError::Kernel(_)) {
                "kernel"
            } else {
                "model"
            };
            ServiceError::from(ctx.file.value_error("predictor", key, e.to_string()))
        })?;
        tracing::info!(model = %spec.label(), sampling = ?built.sampling, "predictor built");
        let model_sampling = built.sampling;
        let mut session = Session::new(built.predictor, config.gamma_n);
        let model_id = session.model_id();
        let mode = ctx.wait_mode(config.wait);
        // Samples published before this subscription existed reach it only from the track
        // channel's history: they rebuild the state of the trajectory in flight (after a
        // restart, or in a hot-swap standby) and were answered by the predecessor already.
        // A standby watches which samples the running predictor answers, so that it takes over
        // from the first one the old predictor did not answer (see `handover`). It subscribes
        // before the track: every sample the old one answered after `started_ns` is watched.
        let watch = if standby {
            Some(ctx.ipc.inbox_for::<Predictions>(mode)?)
        } else {
            None
        };
        let started_ns = monotonic_ns();
        let track = ctx.ipc.inbox_for::<Track>(mode)?;
        let mut out = ctx.ipc.outbox::<Predictions>()?;
        let mut check = SampleCheck::new();
        let generation = ctx.generation;
        let mut sequence = 0u64;
        let orders = ctx.ipc.inbox_for::<SwapOrders>(WaitMode::BusyPoll)?;
        let mut handover = Handover::new(generation, standby);
        let mut retired_at: Option<std::time::Instant> = None;
        if standby {
            tracing::info!(
                generation,
                "standby: rebuilding from the track history; publishing after the hand-over orders"
            );
        }
        // The standby wakes on the old predictor's answers too, so it has read them all before
        // that process exits (its samples go with it).
        let listeners = [track.listener(), watch.as_ref().and_then(|w| w.listener())];
        let file = ctx.file.clone();
        // A standby claims the predictor's name once the one it replaces has handed over.
        let claim = ctx.claim.clone();
        let (mut claimed, mut told) = (None, false);
        ctx.serve(mode, &listeners, |counters| {
            // Predictions before orders: when the "retired" order is read, every answer the old
            // predictor published is already in this queue.
            watch_old(&watch, &mut handover)?;
            while let Some(o) = orders.receive()? {
                handover.order(&o);
            }
            if standby && claimed.is_none() && !handover.waiting() && !handover.done() {
                // The old one has exited (the "retired" order follows its exit), unless a
                // stray copy took the name meanwhile: say so once, serve on (the supervisor
                // chose this one) and take the name as soon as the stray is gone, so that later
                // copies are refused again.
                match claim.acquire() {
                    Ok(lock) => claimed = Some(lock),
                    Err(e) if !told => {
                        tracing::error!("{e}");
                        told = true;
                    }
                    Err(_) => {}
                }
            }
            // Answers held in standby, released by the order: before any newer answer.
            for ready in handover.release() {
                out.publish(Prediction { sequence, ..ready })?;
                sequence += 1;
                counters.published += 1;
            }
            while let Some(s) = track.receive()? {
                counters.received += 1;
                // And between samples while waiting: a standby catching up on the history can
                // take longer than the old one lingers, and the old one's answers go with its
                // process.
                if handover.waiting() {
                    watch_old(&watch, &mut handover)?;
                }
                if let Err(problem) = check.check(&s) {
                    counters.dropped += 1;
                    tracing::debug!(?problem, sequence = s.sequence, "track sample skipped");
                    continue;
                }
                let t0 = monotonic_ns();
                let input = TrackInput::from(&s);
                // A learned model answers only the sampling it was trained for. A hot-swap
                // standby that does not fit the running track refuses before it takes over (the
                // old predictor keeps serving); a running one skips and counts.
                if let Some(want) = model_sampling
                    && input.sampling != want
                {
                    let problem = format!(
                        "the model was trained for `{}` samples but the track is sampled `{}`",
                        want.as_str(),
                        input.sampling.as_str()
                    );
                    if standby && handover.waiting() {
                        return Err(file.value_error("predictor", "model", problem).into());
                    }
                    counters.dropped += 1;
                    tracing::warn!(%problem, sequence = s.sequence, "track sample skipped");
                    continue;
                }
                let ans = session.step(&input);
                if s.stamp.publish_time_ns < started_ns {
                    if !standby {
                        continue;
                    }
                    handover.from_history(s.sequence);
                }
                let compute = (monotonic_ns() - t0).min(u32::MAX as u64) as u32;
                let p = ans.to_prediction(&s, sequence, generation, model_id, compute);
                if let Some(ready) = handover.answer(p) {
                    out.publish(Prediction { sequence, ..ready })?;
                    sequence += 1;
                    counters.published += 1;
                }
            }
            if handover.done() {
                // Linger a moment, publishing nothing: the new predictor reads this process's
                // last answers before they go with it, so it knows where to take over.
                let at = *retired_at.get_or_insert_with(std::time::Instant::now);
                if at.elapsed() >= RETIRE_LINGER {
                    tracing::info!(generation, "hot-swap: handed over; exiting");
                    return Ok(Flow::Stop);
                }
            }
            Ok(Flow::Continue)
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(text: &str) -> evcatch_runtime::ConfigFile {
        evcatch_runtime::ConfigFile::parse(std::path::Path::new("/lab/evcatch.toml"), text)
            .expect("parses")
    }

    #[test]
    fn the_tracker_sampling_picks_the_per_sampling_model_else_model() {
        let f = file(
            "[tracker]\nsampling = \"events10hz\"\n[predictor.per_sampling]\nevents10hz = \"m/ten.safetensors\"\n",
        );
        let cfg: PredictorConfig = f.section("predictor").expect("valid");
        let sampling = tracker_sampling(&f).expect("a sampling");
        assert_eq!(sampling, Sampling::Events10Hz);
        match cfg.spec(&f, sampling) {
            PredictorSpec::Lstm { path, .. } => {
                assert_eq!(path, std::path::Path::new("/lab/m/ten.safetensors"))
            }
            other => panic!("the 10 Hz entry, not {other:?}"),
        }
        assert!(cfg.spec(&f, Sampling::Events).is_physics());
        assert_eq!(
            tracker_sampling(&file("")).expect("default"),
            Sampling::Events
        );
    }

    #[test]
    fn bad_per_sampling_entries_and_tracker_samplings_are_refused() {
        for (text, key) in [
            (
                "[predictor.per_sampling]\nevents5hz = \"physics\"\n",
                "per_sampling",
            ),
            (
                "[predictor.per_sampling]\nevents10hz = \" \"\n",
                "per_sampling",
            ),
        ] {
            let e = file(text)
                .section::<PredictorConfig>("predictor")
                .expect_err(text);
            assert!(e.to_string().contains(key), "{e}");
        }
        let e = tracker_sampling(&file("[tracker]\nsampling = 3\n")).expect_err("a number");
        assert!(e.to_string().contains("[tracker] sampling"), "{e}");
    }
}
