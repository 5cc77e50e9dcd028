//! The predictor's process shell: one prediction for every valid track sample.

use crate::endpoint::{EndPointPredictor, TrackInput};
use crate::handover::Handover;
use crate::lstm::cell::Precision;
use crate::lstm_predictor::LstmPredictor;
use crate::model::Model;
use crate::physics::{PhysicsConfig, PhysicsPredictor};
use crate::sample_check::SampleCheck;
use crate::session::{Gamma, Session};
use evcatch_runtime::control::{PREDICTOR_MODEL_ENV as MODEL_ENV, SWAP_STANDBY_ENV as STANDBY_ENV};
use evcatch_runtime::{
    Flow, ServiceContext, ServiceError, ServiceShell, Validate, WaitMode, monotonic_ns,
};
use ipc_schema::channels::{Predictions, SwapOrders, Track};
use ipc_schema::{Prediction, ServiceKind, Stamp};
use serde::Deserialize;
use std::path::PathBuf;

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
}

impl PrecisionName {
    /// The step's precision.
    pub fn precision(self) -> Precision {
        match self {
            PrecisionName::F32 => Precision::F32,
            PrecisionName::F16 => Precision::F16,
            PrecisionName::I16 => Precision::I16,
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
    /// Weight storage of the run-time step: `f16` (half the memory traffic; predictions within
    /// a few hundredths of a pixel of f32), `i16` (as much traffic as f16, faster and closer
    /// to f32) or `f32`.
    pub precision: PrecisionName,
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
            precision: PrecisionName::I16,
            gamma_n: None,
            physics: PhysicsConfig::default(),
            wait: None,
        }
    }
}

impl Validate for PredictorConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.model.trim().is_empty() {
            return Err(("model", "must be a model file or `physics`".into()));
        }
        if let Some(n) = self.gamma_n {
            evcatch_runtime::limits::check_gamma_n(n).map_err(|m| ("gamma_n", m))?;
        }
        self.physics
            .validate()
            .map_err(|(k, m)| ("physics", format!("{k}: {m}")))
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
        }
        let standby = std::env::var(STANDBY_ENV).is_ok_and(|v| v == "1");
        let (predictor, sampling): (Box<dyn EndPointPredictor + Send>, String) = if config.model
            == "physics"
        {
            (
                Box::new(PhysicsPredictor::new(config.physics)),
                "events".into(),
            )
        } else {
            let path: PathBuf = ctx.file.resolve(std::path::Path::new(&config.model));
            // A missing, truncated or unfitting model is the config's fault: exit 2, which
            // systemd and the supervisor do not restart into a loop.
            let m = Model::load(&path)
                .map_err(|e| ctx.file.value_error("predictor", "model", e.to_string()))?;
            // A model that does not fit the running track is refused here, so that a hot-swap
            // standby exits before taking over and the old predictor keeps serving.
            let track = crate::compat::TrackSpec::of_config(&ctx.file)?;
            crate::compat::check_model(&m.meta, &track).map_err(|e| {
                let e = format!("{}: {e}", path.display());
                ctx.file.value_error("predictor", "model", e)
            })?;
            let s = m.meta.sampling.clone();
            tracing::info!(model = %path.display(), sampling = %s, hidden = m.weights.hidden, id = format!("{:016x}", m.id()), "model loaded");
            (
                Box::new(LstmPredictor::with_precision(
                    m,
                    config.precision.precision(),
                )),
                s,
            )
        };
        let mut session = Session::new(
            predictor,
            config
                .gamma_n
                .unwrap_or_else(|| Gamma::default_n(&sampling)),
        );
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
        ctx.serve(mode, &listeners, |counters| {
            // Predictions before orders: when the "retired" order is read, every answer the old
            // predictor published is already in this queue.
            watch_old(&watch, &mut handover)?;
            while let Some(o) = orders.receive()? {
                handover.order(&o);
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
                let input = TrackInput {
                    trajectory: s.trajectory_id,
                    t_us: s.t_us,
                    dt_us: s.dt_us,
                    x_px: s.x_px as f64,
                    y_px: s.y_px as f64,
                };
                let ans = session.step(&input);
                if s.stamp.publish_time_ns < started_ns {
                    if !standby {
                        continue;
                    }
                    handover.from_history(s.sequence);
                }
                let compute = (monotonic_ns() - t0).min(u32::MAX as u64) as u32;
                let p = Prediction {
                    stamp: Stamp {
                        data_time_us: s.t_us,
                        publish_time_ns: 0,
                    },
                    sequence,
                    track_sequence: s.sequence,
                    trajectory_id: s.trajectory_id,
                    generation,
                    t_f_us: ans.end.t_f_us,
                    model_id,
                    y_f_px: ans.end.y_f_px as f32,
                    gamma: ans.gamma as f32,
                    compute_ns: compute,
                    _pad: [0; 4],
                };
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
