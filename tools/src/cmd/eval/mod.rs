//! `evcatch eval --out DIR`: the seed's results regenerated in one command — the end-point
//! error along the trajectory (Fig. 3), t_conv against t̂_dec (Fig. 4) and interception
//! success per sampling and strategy (Fig. 8) — for the physics baseline and the LSTMs, on
//! the project's 150-throw simulated test split and, when given, the field recordings.
//!
//! Everything runs on the live services' cores (tracker, predictor session, planner, simulated
//! Panda, referee) through `pipeline::replay`, as `evcatch replay` does.

mod figures;
mod passes;
mod report;

use super::CliError;
use crate::progress::Progress;
use evcatch_camera::CameraConfig;
use evcatch_camera::source::{EventSource, ReplaySource, SimSource};
use evcatch_franka::config::FrankaConfig;
use evcatch_franka::sim_robot::SimPanda;
use evcatch_geometry::SetupConfig;
use evcatch_pipeline::dataset::{split_units, unit_camera};
use evcatch_pipeline::truth::{TruthThrow, read_truth};
use evcatch_planner::config::PlannerConfig;
use evcatch_planner::shell::planner_for;
use evcatch_predictor::shell::{PrecisionName, PredictorConfig};
use evcatch_predictor::spec::PHYSICS;
use evcatch_runtime::ConfigFile;
use evcatch_tracker::TrackerConfig;
use ipc_schema::{Sampling, Strategy};
use passes::{ChainParts, PassResult, Variant, run_pass};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Options of `evcatch eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// Output folder: summary.json, throws.csv, curves.csv and the figures (PNG).
    #[arg(long)]
    out: PathBuf,
    /// The field recordings (`../shared/field` or its `recordings/` folder): also evaluate
    /// the sessions of `--field-sessions` with their truth and calibration files.
    #[arg(long)]
    field: Option<PathBuf>,
    /// Field sessions to evaluate (the fine-tuned LSTMs were trained on 00–07): the files
    /// `<lab>-<session>.aedat4` / `.truth.csv` / `.calib.csv` of the folder.
    #[arg(long, default_value = "08,09", value_delimiter = ',')]
    field_sessions: Vec<String>,
    /// Seed of the dataset whose test split is evaluated (`evcatch dataset --seed`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Throws of the test split (`evcatch dataset --test`).
    #[arg(long, default_value_t = 150)]
    throws: u32,
    /// Folder of the LSTMs (`<sampling>.safetensors`, `<sampling>-field.safetensors`).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Folder of the LSTMs for the field sessions, named `<sampling>.safetensors` (e.g. the
    /// `models/` of an `evcatch setup` folder; default: the `models/` beside the `-c` config
    /// when it holds `events.safetensors` — a set-up lab's — else `--models` with the
    /// `-field` files).
    #[arg(long)]
    field_models: Option<PathBuf>,
    /// Deployment config (default: deploy/evcatch.toml when present, else built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Evaluate the fast split instead of the seed's throws: up to 4.6 m/s with a noisier
    /// sensor (`evcatch_pipeline::dataset::fast_throws`; `evcatch dataset --fast` makes it).
    #[arg(long)]
    fast: bool,
}

/// Event samplings of the LSTMs and of the accuracy curves.
const EVENT_SAMPLINGS: [&str; 3] = ["events", "events33hz", "events10hz"];
/// Frame samplings (simulation only: the field recordings have no frames).
const FRAME_SAMPLINGS: [&str; 2] = ["frames60hz", "frames30hz"];
/// Predictors compared.
const PREDICTORS: [&str; 3] = [PHYSICS, LSTM, LSTM_PHYSICS];
/// The seed's plain LSTM (x, y, dt), `models/<sampling>.safetensors`.
const LSTM: &str = "lstm";
/// The physics-informed LSTM (a learned correction to the physics baseline),
/// `models/<sampling>-pi.safetensors`.
const LSTM_PHYSICS: &str = "lstm+physics";

/// The file-name suffix of a learned predictor's models.
fn kind_suffix(predictor: &str) -> &'static str {
    if predictor == LSTM_PHYSICS { "-pi" } else { "" }
}
/// Strategies compared.
const STRATEGIES: [Strategy; 3] = [Strategy::Conv, Strategy::Dec, Strategy::ClosedLoop];

/// One unit of work: a simulated unit of the test split for one camera, or a field session.
#[derive(Debug, Clone)]
enum Job {
    /// `frames`: the frame sampling and its camera rate (None: the event camera).
    Sim {
        seed: u64,
        throws: u32,
        frames: Option<(&'static str, f64)>,
    },
    Field {
        session: String,
        recording: PathBuf,
    },
}

/// The recording of session `s` in `dir`: the one `*-<s>.aedat4` (`field-08.aedat4`,
/// `labb-02.aedat4`, …).
fn session_recording(dir: &Path, s: &str) -> Result<PathBuf, CliError> {
    let suffix = format!("-{s}.aedat4");
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| other(format!("{}: {e}", dir.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with(&suffix))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(CliError::Other(format!(
            "{}: no recording of session {s} (*{suffix})",
            dir.display()
        ))),
        _ => Err(CliError::Other(format!(
            "{}: session {s} is ambiguous: {found:?}",
            dir.display()
        ))),
    }
}

/// Settings shared by every job.
struct Setup {
    file: ConfigFile,
    /// The lab's geometry (`[setup]`): simulated throws render it, trackers and predictors
    /// serve it.
    lab: SetupConfig,
    tracker: TrackerConfig,
    planner: PlannerConfig,
    franka: FrankaConfig,
    predictor: PredictorConfig,
    camera: CameraConfig,
    predictors: VariantPredictors,
}

/// How to build either predictor of a variant.
#[derive(Clone)]
struct VariantPredictors {
    physics: evcatch_predictor::physics::PhysicsConfig,
    lab: SetupConfig,
    models: PathBuf,
    /// The field sessions' LSTMs as `<sampling>.safetensors`, when not `models`' `-field` ones.
    field_models: Option<PathBuf>,
    /// With `field_models`: the config's own model files by (sampling, kind suffix), which the
    /// field sessions run in place of the folder's `<sampling><kind>.safetensors` (a set-up
    /// lab may deploy a shipped model it measured better than its fine-tuned one).
    field_deployed: BTreeMap<(&'static str, &'static str), PathBuf>,
    precision: PrecisionName,
}

fn other(e: impl std::fmt::Display) -> CliError {
    CliError::Other(e.to_string())
}

/// Runs the evaluation and writes its outputs.
pub fn run(a: EvalArgs) -> Result<(), CliError> {
    let started = std::time::Instant::now();
    let file = super::load_config(a.config.clone())?;
    super::in_range("--throws", a.throws, 1..=100_000)?;
    if let Some(s) = a
        .field_sessions
        .iter()
        .enumerate()
        .find_map(|(i, s)| a.field_sessions[..i].contains(s).then_some(s))
    {
        return Err(CliError::Usage(format!(
            "--field-sessions names {s} twice: each session is counted once"
        )));
    }
    let tracker: TrackerConfig = file.section("tracker")?;
    let predictor: PredictorConfig = file.section("predictor")?;
    let lab: SetupConfig = file.section("setup")?;
    let physics = predictor.physics.clone();
    physics
        .validate()
        .map_err(|(k, m)| CliError::Usage(format!("[predictor.physics] {k}: {m}")))?;
    let field_models = a
        .field_models
        .clone()
        .or_else(|| setup_models(a.config.as_deref()));
    let field_deployed = match field_models {
        Some(_) => deployed_files(&file, &predictor),
        None => BTreeMap::new(),
    };
    let predictors = VariantPredictors {
        physics,
        lab,
        models: a.models.clone(),
        field_models,
        field_deployed,
        precision: predictor.precision,
    };
    let setup = Setup {
        lab,
        tracker,
        planner: file.section("planner")?,
        franka: file.section("franka")?,
        camera: {
            let mut c: CameraConfig = file.section("camera")?;
            if a.fast {
                evcatch_pipeline::dataset::fast_throws(&mut c);
            }
            c
        },
        predictor,
        predictors,
        file,
    };
    for s in EVENT_SAMPLINGS {
        for kind in [LSTM, LSTM_PHYSICS] {
            for field in [false, true] {
                let p = setup.predictors.model_path(kind, s, field);
                if (!field || a.field.is_some()) && !p.exists() {
                    let which = if field && setup.predictors.field_models.is_some() {
                        "--field-models (or a set-up lab's models/ beside its -c config) names \
                         the folder of the field sessions' LSTMs"
                    } else {
                        "--models names the folder of the shipped LSTMs, default models/ in \
                         the working directory"
                    };
                    return Err(CliError::Other(format!(
                        "{}: no such model ({which})",
                        p.display()
                    )));
                }
            }
        }
    }
    let mut jobs = vec![];
    for (seed, throws) in split_units(a.seed, 2, a.throws) {
        for frames in [
            None,
            Some((FRAME_SAMPLINGS[0], 60.0)),
            Some((FRAME_SAMPLINGS[1], 30.0)),
        ] {
            jobs.push(Job::Sim {
                seed,
                throws,
                frames,
            });
        }
    }
    if let Some(f) = &a.field {
        let dir = if f.join("recordings").is_dir() {
            f.join("recordings")
        } else {
            f.clone()
        };
        for s in &a.field_sessions {
            let recording = session_recording(&dir, s)?;
            let stem = recording.with_extension("");
            // Refused before minutes of simulation, not after.
            for p in [
                recording.clone(),
                PathBuf::from(format!("{}.truth.csv", stem.display())),
                PathBuf::from(format!("{}.calib.csv", stem.display())),
            ] {
                if !p.exists() {
                    return Err(CliError::Other(format!(
                        "{}: no such file (a field session needs its recording, truth and calibration)",
                        p.display()
                    )));
                }
            }
            jobs.push(Job::Field {
                session: s.clone(),
                recording,
            });
        }
    }
    // Built beside the target and moved in when complete: never a half-filled folder.
    let out_dir = crate::output::OutputDir::create(&a.out)?;
    let out = out_dir.dir().to_owned();
    let threads = super::worker_threads(a.threads, jobs.len())?;
    let results = run_jobs(&setup, &jobs, threads)?;
    let mut sim = report::Dataset::default();
    let mut field = report::Dataset::default();
    for (job, r) in jobs.iter().zip(results) {
        match job {
            Job::Sim { .. } => sim.add(r),
            Job::Field { .. } => field.add(r),
        }
    }
    eprintln!(
        "eval: passes done in {:.0} s; measuring accuracy",
        started.elapsed().as_secs_f64()
    );
    let sim_curves = report::curves(&sim, &|p, s| setup.predictors.build(p, s, false))
        .map_err(CliError::Other)?;
    let field_curves = match &a.field {
        Some(_) => Some(
            report::curves(&field, &|p, s| setup.predictors.build(p, s, true))
                .map_err(CliError::Other)?,
        ),
        None => None,
    };
    let deployed = deployed_kinds(&setup);
    let decision = setup.planner.decision();
    let context = serde_json::json!({
        "seed": a.seed,
        "predictor_deployed": deployed,
        "precision": format!("{:?}", setup.predictor.precision).to_lowercase(),
        "gamma_star_px_s": decision.gamma_star_px_s,
        "margin_s": decision.margin_s,
        "home_height_m": setup.franka.motion.home_height_m,
        "lstm_for_frames": "events33hz (no frame-rate LSTM is trained)",
        "field_sessions": a.field.as_ref().map(|_| a.field_sessions.clone()),
        "throws": if a.fast { "fast: up to 4.6 m/s, noisier sensor" } else { "the seed's" },
    });
    let field_view = field_curves.as_ref().map(|c| (&field, c));
    let seed_dec = report::LatestStart::Seed {
        home_m: setup.franka.motion.home_height_m,
        v_mps: 0.6 / setup.franka.motion.quintic_60cm_s,
    };
    let summary = report::summary(
        &deployed,
        &sim,
        &sim_curves,
        field_view,
        seed_dec,
        context,
        started.elapsed().as_secs_f64(),
    );
    let text = serde_json::to_string_pretty(&summary).map_err(other)?;
    super::write_atomic(&out.join("summary.json"), text.as_bytes())?;
    super::write_atomic(
        &out.join("throws.csv"),
        report::throws_csv(&sim, &field).as_bytes(),
    )?;
    super::write_atomic(
        &out.join("curves.csv"),
        report::curves_csv(&sim_curves, field_curves.as_ref()).as_bytes(),
    )?;
    let figs =
        figures::draw(&out, &sim, &sim_curves, field_view, seed_dec).map_err(CliError::Other)?;
    out_dir.commit(Some("summary.json"))?;
    report::print(&summary);
    eprintln!(
        "eval: {} figures, summary.json, throws.csv and curves.csv in {} ({:.0} s)",
        figs,
        a.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Runs the jobs on `threads` workers; the first error stops the evaluation.
fn run_jobs(setup: &Setup, jobs: &[Job], threads: usize) -> Result<Vec<PassResult>, CliError> {
    let next = AtomicUsize::new(0);
    let progress = Progress::new("eval", "passes", jobs.len() as u64);
    let slots: Vec<Mutex<Option<Result<PassResult, String>>>> =
        jobs.iter().map(|_| Mutex::new(None)).collect();
    super::run_workers(threads, || {
        loop {
            let k = next.fetch_add(1, Ordering::SeqCst);
            if k >= jobs.len() {
                break;
            }
            let r = run_job(setup, &jobs[k]);
            let failed = r.is_err();
            if let Ok(mut slot) = slots[k].lock() {
                *slot = Some(r);
            }
            if failed {
                next.store(jobs.len(), Ordering::SeqCst);
            }
            progress.inc(1);
        }
    })?;
    progress.finish();
    let mut out = vec![];
    let mut first_error = None;
    for slot in slots {
        match slot
            .into_inner()
            .map_err(|_| other("an evaluation worker panicked"))?
        {
            Some(Ok(r)) => out.push(r),
            Some(Err(e)) => return Err(CliError::Other(e)),
            None => first_error = first_error.or(Some("an evaluation pass did not run")),
        }
    }
    match first_error {
        Some(e) => Err(other(e)),
        None => Ok(out),
    }
}

/// The learned model the config deploys at `sampling` and its kind (`lstm` or
/// `lstm+physics`, from the model's metadata), or `None` for the physics baseline.
fn deployed_model(
    file: &ConfigFile,
    predictor: &PredictorConfig,
    sampling: &str,
) -> Option<(PathBuf, &'static str)> {
    let sampling = Sampling::from_name(sampling).unwrap_or(Sampling::Events);
    match predictor.spec(file, sampling) {
        evcatch_predictor::spec::PredictorSpec::Lstm { path, .. } => {
            let kind = match evcatch_predictor::model::Model::load(&path) {
                Ok(m) if m.meta.prior.is_some() => LSTM_PHYSICS,
                _ => LSTM,
            };
            Some((path, kind))
        }
        _ => None,
    }
}

/// The learned model files the config deploys, by (sampling, kind suffix).
fn deployed_files(
    file: &ConfigFile,
    predictor: &PredictorConfig,
) -> BTreeMap<(&'static str, &'static str), PathBuf> {
    EVENT_SAMPLINGS
        .iter()
        .filter_map(|&s| {
            deployed_model(file, predictor, s).map(|(path, kind)| ((s, kind_suffix(kind)), path))
        })
        .collect()
}

/// The predictor kind the config deploys at each sampling (frames run the 33 Hz LSTM's kind).
fn deployed_kinds(setup: &Setup) -> report::Deployed {
    EVENT_SAMPLINGS
        .iter()
        .chain(&FRAME_SAMPLINGS)
        .map(|&s| {
            let kind = deployed_model(&setup.file, &setup.predictor, s).map_or(PHYSICS, |(_, k)| k);
            (s, kind)
        })
        .collect()
}

/// The models an `evcatch setup` folder wrote beside its config, if `config` is one.
fn setup_models(config: Option<&Path>) -> Option<PathBuf> {
    let dir = config?.parent()?.join("models");
    dir.join("events.safetensors").is_file().then_some(dir)
}

impl VariantPredictors {
    /// The model file of a learned predictor for a sampling (frames use the 33 Hz one;
    /// `field` picks the fine-tuned file).
    fn model_path(&self, predictor: &str, sampling: &str, field: bool) -> PathBuf {
        let model = if sampling.starts_with("frames") {
            "events33hz"
        } else {
            sampling
        };
        let kind = kind_suffix(predictor);
        match (&self.field_models, field) {
            (Some(dir), true) => self
                .field_deployed
                .get(&(model, kind))
                .cloned()
                .unwrap_or_else(|| dir.join(format!("{model}{kind}.safetensors"))),
            (_, field) => self.models.join(format!(
                "{model}{kind}{}.safetensors",
                if field { "-field" } else { "" }
            )),
        }
    }

    /// The predictor of one variant: the physics baseline with the deployment's settings, or
    /// the LSTM of the sampling (frames use the 33 Hz one; `field` picks the fine-tuned file).
    fn build(
        &self,
        predictor: &str,
        sampling: &str,
        field: bool,
    ) -> Result<Box<dyn evcatch_predictor::endpoint::EndPointPredictor + Send>, String> {
        if predictor == PHYSICS {
            return Ok(Box::new(evcatch_predictor::physics::PhysicsPredictor::new(
                self.physics.clone(),
                &self.lab,
            )));
        }
        let path = self.model_path(predictor, sampling, field);
        evcatch_predictor::spec::PredictorSpec::Lstm {
            path,
            precisions: vec![self.precision.reproducible()],
            kernel: Default::default(),
        }
        .build(&self.lab)
        .map(|b| b.predictor)
        .map_err(|e| e.to_string())
    }
}

fn variants(samplings: &[&'static str]) -> Vec<Variant> {
    let mut v = vec![];
    for &predictor in &PREDICTORS {
        for &sampling in samplings {
            for &strategy in &STRATEGIES {
                v.push(Variant {
                    predictor,
                    sampling,
                    strategy,
                });
            }
        }
    }
    v
}

/// The chain parts of a job: planners per strategy (with `calibration` when given), one robot.
fn parts(
    setup: &Setup,
    calibration: Option<&Path>,
    size: (u16, u16),
    field: bool,
) -> Result<ChainParts, String> {
    let mut planners = vec![];
    let mut calib = None;
    for s in STRATEGIES {
        let mut cfg = setup.planner.clone();
        cfg.strategy = s;
        if let Some(c) = calibration {
            cfg.calibration = c.to_string_lossy().into_owned();
        }
        let (p, c) = planner_for(&setup.file, &cfg, &setup.lab).map_err(|e| e.to_string())?;
        planners.push((s, p));
        calib = Some(c.model);
    }
    let robot =
        SimPanda::new(&setup.franka.line(), &setup.franka.motion, 0).map_err(|e| e.to_string())?;
    let spec = setup.predictors.clone();
    Ok(ChainParts {
        tracker: setup.tracker.clone(),
        line: setup.lab.line(),
        size,
        predictor: Box::new(move |p, s| spec.build(p, s, field)),
        planners,
        robot,
        calibration: calib.ok_or("no strategy")?,
    })
}

fn run_job(setup: &Setup, job: &Job) -> Result<PassResult, String> {
    match job {
        Job::Sim {
            seed,
            throws,
            frames,
        } => {
            let mut cam = unit_camera(&setup.camera, *seed, *throws);
            if let Some((_, hz)) = frames {
                cam.frames.enabled = true;
                cam.frames.rate_hz = *hz;
            }
            let mut src = SimSource::new(&cam, &setup.lab).map_err(|e| e.to_string())?;
            let s = src.sensor();
            let p = parts(setup, None, (s.width, s.height), false)?;
            let (vars, label) = match frames {
                None => (
                    variants(&EVENT_SAMPLINGS),
                    vec![Sampling::Events, Sampling::Events33Hz, Sampling::Events10Hz],
                ),
                Some((sampling, _)) => (variants(&[*sampling]), vec![]),
            };
            let mut r = run_pass(&mut src, &p, &vars, &label, |src: &SimSource| {
                src.records()
                    .iter()
                    .map(|t| TruthThrow {
                        throw: t.throw,
                        t_cross_us: t.t_cross_us,
                        y_cross_px: t.y_cross_px,
                        z_cross_m: Some(t.z_cross_m),
                    })
                    .collect()
            })?;
            if src.records().len() != *throws as usize {
                return Err(format!(
                    "unit seed {seed}: {} of {throws} throws simulated",
                    src.records().len()
                ));
            }
            // A trajectory with no throw (a false detection) is not a test throw.
            r.outcomes
                .iter_mut()
                .for_each(|(_, o)| o.throws.retain(|t| t.throw.is_some()));
            Ok(r)
        }
        Job::Field { session, recording } => {
            let stem = recording.with_extension("");
            let truth = read_truth(&PathBuf::from(format!("{}.truth.csv", stem.display())))?;
            let calib = PathBuf::from(format!("{}.calib.csv", stem.display()));
            let calib =
                std::path::absolute(&calib).map_err(|e| format!("{}: {e}", calib.display()))?;
            let mut src = ReplaySource::open(recording, None)
                .map_err(|e| format!("{}: {e}", recording.display()))?;
            let s = src.sensor();
            let p = parts(setup, Some(&calib), (s.width, s.height), true)
                .map_err(|e| format!("field-{session}: {e}"))?;
            let label = vec![Sampling::Events, Sampling::Events33Hz, Sampling::Events10Hz];
            run_pass(
                &mut src,
                &p,
                &variants(&EVENT_SAMPLINGS),
                &label,
                |_: &ReplaySource| truth.clone(),
            )
            .map_err(|e| format!("field-{session}: {e}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A set-up lab's field sessions run the files its config deploys; where it deploys none of
    /// a kind, the folder's; the simulated split always `--models`'.
    #[test]
    fn a_set_up_labs_field_sessions_run_the_models_its_config_names() {
        let v = VariantPredictors {
            physics: Default::default(),
            lab: Default::default(),
            models: "shipped".into(),
            field_models: Some("lab/models".into()),
            field_deployed: BTreeMap::from([(
                ("events10hz", "-pi"),
                PathBuf::from("lab/models/events10hz-pi.shipped.safetensors"),
            )]),
            precision: PrecisionName::I16,
        };
        for (kind, sampling, field, want) in [
            (
                LSTM_PHYSICS,
                "events10hz",
                true,
                "lab/models/events10hz-pi.shipped.safetensors",
            ),
            (
                LSTM,
                "events10hz",
                true,
                "lab/models/events10hz.safetensors",
            ),
            (
                LSTM_PHYSICS,
                "events10hz",
                false,
                "shipped/events10hz-pi.safetensors",
            ),
            (
                LSTM_PHYSICS,
                "frames60hz",
                true,
                "lab/models/events33hz-pi.safetensors",
            ),
        ] {
            assert_eq!(
                v.model_path(kind, sampling, field),
                Path::new(want),
                "{kind} {sampling} field {field}"
            );
        }
    }
}
