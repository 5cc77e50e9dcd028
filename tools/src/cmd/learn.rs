//! `evcatch dataset`, `train`, `finetune` and `predict`: the predictor's offline life.

use super::CliError;
use crate::progress::Progress;
use evcatch_camera::CameraConfig;
use evcatch_camera::source::{Chunk, EventSource, ReplaySource};
use evcatch_geometry::{InterceptionLine, SetupConfig};
use evcatch_pipeline::dataset::{MultiTracker, map_labelled, simulate, split_units};
use evcatch_pipeline::randomise::{LabRanges, draw_lab};
use evcatch_predictor::encoder::PhysicsPrior;
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::frame_map::FrameMap;
use evcatch_predictor::labelled::{Labelled, read_csv, write_csv};
use evcatch_predictor::lstm::cell::Precision;
use evcatch_predictor::lstm::train::Loss;
use evcatch_predictor::model::{Model, ModelMeta, Normalisation};
use evcatch_predictor::session::Session;
use evcatch_predictor::shell::{PredictorConfig, tracker_sampling};
use evcatch_predictor::spec::{BuiltPredictor, PredictorSpec, SpecError};
use evcatch_predictor::training::{
    EpochReport, TrainConfig, fresh_weights, loss_for, sequences, train,
};
use evcatch_tracker::TrackerConfig;
use evcatch_tracker::config::SamplingName;
use ipc_schema::Sampling;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn other(e: impl std::fmt::Display) -> CliError {
    CliError::Other(e.to_string())
}

fn sampling(s: &str) -> Result<Sampling, CliError> {
    let m = SamplingName::try_from(s.to_string())
        .map_err(CliError::Usage)?
        .0;
    match m {
        Sampling::Events | Sampling::Events33Hz | Sampling::Events10Hz => Ok(m),
        _ => Err(CliError::Usage(format!(
            "the predictor is trained for events, events33hz or events10hz, not `{s}`"
        ))),
    }
}

/// Options of `evcatch dataset`.
#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Output folder (train/, val/, test/ with one CSV per sampling, manifest.json).
    #[arg(long)]
    out: PathBuf,
    /// Training throws.
    #[arg(long, default_value_t = 5000)]
    train: u32,
    /// Validation throws.
    #[arg(long, default_value_t = 250)]
    val: u32,
    /// Test throws.
    #[arg(long, default_value_t = 150)]
    test: u32,
    /// Seed: the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Deployment config whose `[camera]` and `[tracker]` to use (default: built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Domain randomisation: every work unit of throws is rendered in a lab drawn from its
    /// seed (direction, interception column, table row, scale, roll, lens, bounce
    /// statistics; `evcatch_pipeline::randomise`), and labelled in the config's `[setup]`
    /// frame through the same map a running model serves other labs with.
    #[arg(long)]
    randomise_labs: bool,
    /// The fast split: throws up to 4.6 m/s and a noisier sensor
    /// (`evcatch_pipeline::dataset::fast_throws`).
    #[arg(long)]
    fast: bool,
}

const SAMPLINGS: [Sampling; 3] = [Sampling::Events, Sampling::Events33Hz, Sampling::Events10Hz];

fn configs(path: &Option<PathBuf>) -> Result<(CameraConfig, SetupConfig, TrackerConfig), CliError> {
    let f = super::load_config(path.clone())?;
    Ok((
        f.section("camera")?,
        f.section("setup")?,
        f.section("tracker")?,
    ))
}

/// Simulates and labels the three splits.
pub fn dataset(a: DatasetArgs) -> Result<(), CliError> {
    if [a.train, a.val, a.test].iter().all(|&n| n == 0) {
        return Err(CliError::Usage(
            "--train, --val and --test are all 0: nothing to make".into(),
        ));
    }
    // The shipped recipe uses 5000 throws; a million is days of simulation (u32::MAX asked
    // for 7 GB of result slots up front).
    for (what, n) in [("--train", a.train), ("--val", a.val), ("--test", a.test)] {
        super::in_range(what, n, 0..=1_000_000)?;
    }
    let (mut cam, setup, trk) = configs(&a.config)?;
    if a.fast {
        evcatch_pipeline::dataset::fast_throws(&mut cam);
    }
    let threads = super::worker_threads(a.threads, usize::MAX)?;
    // Built beside the target and put in place when complete, the manifest last: an
    // interrupted run leaves the previous dataset whole, never one split of each.
    // Its train/val/test folders are replaced whole: only in an empty folder or a dataset.
    let foreign = std::fs::read_dir(&a.out).is_ok_and(|mut d| d.next().is_some())
        && !a.out.join("manifest.json").is_file();
    if foreign {
        return Err(CliError::Usage(format!(
            "--out {}: a folder that holds no dataset (no manifest.json); give a new or empty one",
            a.out.display()
        )));
    }
    let out = crate::output::OutputDir::create(&a.out)?;
    let start = std::time::Instant::now();
    let mut manifest = serde_json::json!({ "seed": a.seed, "samplings": SAMPLINGS.map(|s| s.as_str()), "splits": {},
        "randomised_labs": a.randomise_labs, "fast": a.fast });
    for (split_idx, (name, n)) in [("train", a.train), ("val", a.val), ("test", a.test)]
        .into_iter()
        .enumerate()
    {
        let units = split_units(a.seed, split_idx as u64, n);
        let chunks = units.len();
        let next = AtomicUsize::new(0);
        let progress = Progress::new(&format!("dataset {name}"), "throws", u64::from(n));
        type Slot = std::sync::Mutex<Option<Result<Vec<Vec<Labelled>>, String>>>;
        let results: Vec<Slot> = (0..chunks).map(|_| std::sync::Mutex::new(None)).collect();
        super::run_workers(threads.min(chunks.max(1)), || {
            loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                if k >= chunks {
                    break;
                }
                let (seed, throws) = units[k];
                // A randomised unit renders its own lab and is labelled in the
                // config's frame; otherwise the config's lab as it is.
                let lab = a
                    .randomise_labs
                    .then(|| draw_lab(&cam, &setup, &LabRanges::default(), seed));
                let (unit_cam, unit_setup) = lab
                    .as_ref()
                    .map_or((&cam, &setup), |l| (&l.camera, &l.setup));
                let map = lab.as_ref().map(|l| FrameMap::between(&l.setup, &setup));
                let r = simulate(unit_cam, unit_setup, &trk, &SAMPLINGS, seed, throws, |d| {
                    progress.inc(u64::from(d))
                })
                .map(|per| match &map {
                    Some(m) => per
                        .into_iter()
                        .map(|v| v.into_iter().map(|l| map_labelled(m, l)).collect())
                        .collect(),
                    None => per,
                });
                if let Ok(mut slot) = results[k].lock() {
                    *slot = Some(r);
                }
            }
        })?;
        progress.finish();
        let split_dir = out.dir().join(name);
        std::fs::create_dir_all(&split_dir)
            .map_err(|e| other(format!("{}: {e}", split_dir.display())))?;
        let mut per_sampling: Vec<Vec<Labelled>> = vec![vec![]; SAMPLINGS.len()];
        for (k, slot) in results.into_iter().enumerate() {
            let r = slot
                .into_inner()
                .map_err(|_| other("a worker panicked"))?
                .ok_or_else(|| other("a work unit did not run"))?;
            for (si, mut items) in r.map_err(other)?.into_iter().enumerate() {
                for l in &mut items {
                    l.trajectory += k as u32 * 10_000; // unique ids across work units
                    for s in &mut l.samples {
                        s.trajectory = l.trajectory;
                    }
                }
                per_sampling[si].extend(items);
            }
        }
        let mut counts = serde_json::Map::new();
        for (s, items) in SAMPLINGS.iter().zip(&per_sampling) {
            let path = split_dir.join(format!("{}.csv", s.as_str()));
            let mut w = crate::output::Output::create(&path, &[])?;
            write_csv(&mut w, items).map_err(|e| other(format!("{}: {e}", path.display())))?;
            w.commit()?;
            counts.insert(s.as_str().into(), serde_json::json!({"trajectories": items.len(), "samples": items.iter().map(|l| l.samples.len()).sum::<usize>()}));
        }
        manifest["splits"][name] = serde_json::json!({ "throws": n, "per_sampling": counts });
    }
    manifest["seconds"] = serde_json::json!(start.elapsed().as_secs_f64());
    crate::output::write_file(
        &out.dir().join("manifest.json"),
        serde_json::to_string_pretty(&manifest)
            .map_err(other)?
            .as_bytes(),
        &[],
    )?;
    out.commit(Some("manifest.json"))?;
    eprintln!(
        "dataset: done in {:.0} s → {}",
        start.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Options of `evcatch train`.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Dataset folder (from `evcatch dataset`).
    #[arg(long)]
    data: PathBuf,
    /// events, events33hz or events10hz.
    #[arg(long)]
    sampling: String,
    /// Output model (.safetensors); the loss curve goes beside it (.loss.csv, .loss.png).
    #[arg(long, short)]
    out: PathBuf,
    /// Epochs.
    #[arg(long, default_value_t = 20)]
    epochs: usize,
    /// Hidden units.
    #[arg(long, default_value_t = 350)]
    hidden: usize,
    /// Batch size.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Initial learning rate.
    #[arg(long, default_value_t = 0.01)]
    lr: f64,
    /// Learning-rate factor per epoch.
    #[arg(long, default_value_t = 0.85)]
    lr_decay: f64,
    /// Seed of the initial weights and batch order.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads per batch.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Use at most this many training trajectories (0 = all).
    #[arg(long, default_value_t = 0)]
    limit: usize,
    /// Truncated BPTT: train batches longer than this many steps in windows of it, one update
    /// per window, the state carried across (0: whole sequences, one update per batch).
    #[arg(long, default_value_t = 0)]
    tbptt: usize,
    /// Pixels per input unit for x and y (default 304 and 240: the sensor). A smaller scale
    /// makes the small per-step moves of densely sampled tracks visible to the network.
    #[arg(long)]
    input_scale_px: Option<f64>,
    /// Microseconds per input unit of dt (default 100 000).
    #[arg(long)]
    dt_scale_us: Option<f64>,
    /// Input deltas: two more inputs, the move since the previous sample in units of this
    /// many pixels (about one step of the sampling: 2 for `events`).
    #[arg(long)]
    delta_scale_px: Option<f64>,
    /// Physics-informed: the model also sees the physics baseline's answer (the config's
    /// `[predictor.physics]` in the dataset's geometry) and learns a correction to it,
    /// starting from it (a zero head).
    #[arg(long)]
    physics_prior: bool,
    /// Score errors with a Huber loss of this width (in output units; 0: the MSE). Default:
    /// the model kind's (MSE for a plain model, 0.1 for a physics-informed one).
    #[arg(long)]
    huber_delta: Option<f64>,
    /// Deployment config whose `[setup]` (the dataset's geometry) and `[predictor.physics]`
    /// to use (default: the checkout's deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short)]
    config: Option<PathBuf>,
}

/// An optional scale flag: when given, a positive number.
fn positive_scale(flag: &str, v: Option<f64>) -> Result<Option<f64>, CliError> {
    match v {
        Some(v)
            if !(v.is_finite()
                && (evcatch_predictor::encoder::MIN_SCALE
                    ..=evcatch_predictor::encoder::MAX_SCALE)
                    .contains(&v)) =>
        {
            Err(CliError::Usage(format!(
                "{flag} {} is outside {:e}..={:e}",
                evcatch_runtime::limits::show(v),
                evcatch_predictor::encoder::MIN_SCALE,
                evcatch_predictor::encoder::MAX_SCALE
            )))
        }
        v => Ok(v),
    }
}

/// Most epochs a training or fine-tuning run may ask for (the shipped recipes use 8–40; a
/// typo such as 1e9 would otherwise run for years).
pub const MAX_EPOCHS: usize = 10_000;

fn check_train_args(epochs: usize, lr: f64, decay: f64) -> Result<(), CliError> {
    if epochs == 0 {
        return Err(CliError::Usage("--epochs must be at least 1".into()));
    }
    if epochs > MAX_EPOCHS {
        return Err(CliError::Usage(format!(
            "--epochs {epochs} is outside 1..={MAX_EPOCHS}"
        )));
    }
    if !(lr.is_finite() && lr > 0.0 && lr < 1.0 && decay.is_finite() && decay > 0.0 && decay <= 1.0)
    {
        return Err(CliError::Usage(
            "--lr must be in (0, 1) and --lr-decay in (0, 1]".into(),
        ));
    }
    Ok(())
}

/// The loss curve's files beside model `out`: CSV and PNG.
fn curve_files(out: &Path) -> [PathBuf; 2] {
    [
        out.with_extension("loss.csv"),
        out.with_extension("loss.png"),
    ]
}

fn write_curve(out: &Path, reports: &[EpochReport]) -> Result<(), CliError> {
    let [csv, png] = curve_files(out);
    let mut text = String::from("epoch,train_loss,val_loss,lr,seconds\n");
    for r in reports {
        text.push_str(&format!(
            "{},{:.6e},{:.6e},{:.6e},{:.2}\n",
            r.epoch, r.train_loss, r.val_loss, r.lr, r.seconds
        ));
    }
    crate::cmd::write_atomic(&csv, text.as_bytes())?;
    let series = [
        (
            "train",
            [31, 119, 180],
            reports
                .iter()
                .map(|r| (r.epoch as f64, r.train_loss))
                .collect(),
        ),
        (
            "validation",
            [255, 127, 14],
            reports
                .iter()
                .map(|r| (r.epoch as f64, r.val_loss))
                .collect(),
        ),
    ];
    super::plot::line_chart(&png, &series, 480, 300).map_err(other)
}

/// How `evcatch setup` fine-tunes a model (the rest as `finetune` does).
pub struct FitOptions {
    /// Hidden size (the base model's).
    pub hidden: usize,
    /// Epochs.
    pub epochs: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// Learning-rate factor per epoch.
    pub lr_decay: f64,
    /// Threads per batch.
    pub threads: usize,
}

/// Fine-tunes `init` on `train_set` (validated on `val_set`) and saves it to `out`.
pub fn fit_model(
    train_set: &[Labelled],
    val_set: &[Labelled],
    o: &FitOptions,
    init: Option<Model>,
    meta: ModelMeta,
    out: &Path,
    what: &str,
) -> Result<(), CliError> {
    let cfg = TrainConfig {
        hidden: o.hidden,
        epochs: o.epochs,
        batch: 16,
        lr: o.lr,
        lr_decay: o.lr_decay,
        clip: 1.0,
        seed: 1,
        threads: o.threads,
        loss: loss_for(&meta),
        tbptt: 0,
    };
    fit(train_set, val_set, &cfg, init, meta, out, what)
}

fn fit(
    train_set: &[Labelled],
    val_set: &[Labelled],
    cfg: &TrainConfig,
    init: Option<Model>,
    meta: ModelMeta,
    out: &Path,
    what: &str,
) -> Result<(), CliError> {
    crate::output::preflight(out)?;
    if crate::output::is_file_output(out) {
        for curve in curve_files(out) {
            crate::output::preflight(&curve)?;
        }
    }
    let (tr, va) = (sequences(train_set, &meta), sequences(val_set, &meta));
    if tr.is_empty() || va.is_empty() {
        return Err(CliError::Other(format!(
            "{what}: no training or validation trajectories"
        )));
    }
    eprintln!(
        "{what}: {} training / {} validation trajectories, hidden {}, {} epochs",
        tr.len(),
        va.len(),
        cfg.hidden,
        cfg.epochs
    );
    let start = std::time::Instant::now();
    let progress = Progress::new(what, "epochs", cfg.epochs as u64);
    let init = init.map_or_else(|| fresh_weights(&meta, cfg.hidden, cfg.seed), |m| m.weights);
    let trained = train(&tr, &va, cfg, init, |r| {
        progress.println(&format!(
            "{what}: epoch {:>3}  train {:.3e}  val {:.3e}  lr {:.2e}  {:.1} s",
            r.epoch, r.train_loss, r.val_loss, r.lr, r.seconds
        ));
        progress.inc(1);
    });
    progress.finish();
    let reports = trained.reports;
    let best = match trained.best_epoch {
        0 => trained.start_val_loss,
        e => reports[e - 1].val_loss,
    };
    // A model whose validation loss is not a number answers NaN: nothing is written.
    if !best.is_finite() || trained.weights.check().is_err() {
        return Err(CliError::Other(format!(
            "{what}: training diverged (validation loss {best:e}); no model written — check \
             the scales and the learning rate"
        )));
    }
    let mut meta = meta;
    meta.manifest["train_seconds"] = serde_json::json!(start.elapsed().as_secs_f64());
    meta.manifest["best_val_loss"] = serde_json::json!(best);
    meta.manifest["start_val_loss"] = serde_json::json!(trained.start_val_loss);
    meta.manifest["best_epoch"] = serde_json::json!(trained.best_epoch);
    meta.manifest["config"] = serde_json::to_value(cfg).map_err(other)?;
    meta.manifest["epochs_report"] = serde_json::to_value(&reports).map_err(other)?;
    let model = Model {
        weights: trained.weights,
        meta,
    };
    crate::output::write_file(out, &model.to_bytes().map_err(other)?, &[])?;
    // The loss curve goes beside a model file; a model written to a device has none.
    if crate::output::is_file_output(out) {
        write_curve(out, &reports)?;
    }
    let which = match trained.best_epoch {
        0 => format!("no epoch beat the starting model (validation loss {best:.4e}): it is kept"),
        e => format!(
            "best validation loss {best:.4e} at epoch {e} (the start: {:.4e})",
            trained.start_val_loss
        ),
    };
    eprintln!(
        "{what}: {which} → {} ({:.0} s)",
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Trains a model on a dataset.
pub fn train_cmd(a: TrainArgs) -> Result<(), CliError> {
    check_train_args(a.epochs, a.lr, a.lr_decay)?;
    super::in_range("--threads", a.threads, 1..=super::MAX_THREADS)?;
    super::in_range("--hidden", a.hidden, 1..=2048)?;
    super::in_range("--batch", a.batch, 1..=65536)?;
    let s = sampling(&a.sampling)?;
    crate::output::note_input(&a.data);
    crate::output::preflight(&a.out)?;
    let mut tr =
        read_csv(&a.data.join("train").join(format!("{}.csv", s.as_str()))).map_err(other)?;
    let va = read_csv(&a.data.join("val").join(format!("{}.csv", s.as_str()))).map_err(other)?;
    if a.limit > 0 {
        tr.truncate(a.limit);
    }
    let mut cfg = TrainConfig {
        hidden: a.hidden,
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr,
        lr_decay: a.lr_decay,
        clip: 1.0,
        seed: a.seed,
        threads: a.threads,
        loss: Loss::Mse,
        tbptt: a.tbptt,
    };
    let ds_manifest: serde_json::Value = evcatch_runtime::input::read_to_string(
        &a.data.join("manifest.json"),
        evcatch_runtime::input::MAX_CONFIG_BYTES,
    )
    .ok()
    .and_then(|t| serde_json::from_str(&t).ok())
    .unwrap_or(serde_json::Value::Null);
    let mut normalisation = Normalisation::default();
    if let Some(v) = positive_scale("--input-scale-px", a.input_scale_px)? {
        normalisation.x_scale = v;
        normalisation.y_scale = v;
    }
    if let Some(v) = positive_scale("--dt-scale-us", a.dt_scale_us)? {
        normalisation.dt_scale_us = v;
    }
    normalisation.delta_scale_px = positive_scale("--delta-scale-px", a.delta_scale_px)?;
    // The dataset's geometry (its manifest would name another if it had one).
    let geometry = configs(&a.config)?.1;
    let prior = if a.physics_prior {
        let pc: PredictorConfig = super::load_config(a.config.clone())?.section("predictor")?;
        let prior = PhysicsPrior::new(pc.physics.resolved(&geometry));
        prior
            .validate()
            .map_err(|(k, m)| CliError::Usage(format!("[predictor.physics] {k}: {m}")))?;
        Some(prior)
    } else {
        None
    };
    let meta = ModelMeta {
        sampling: s.as_str().into(),
        geometry,
        normalisation,
        prior,
        manifest: serde_json::json!({ "kind": "simulation", "dataset": a.data.display().to_string(), "dataset_manifest": ds_manifest,
            "command": std::env::args().collect::<Vec<_>>().join(" ") }),
    };
    cfg.loss = match a.huber_delta {
        None => loss_for(&meta),
        Some(0.0) => Loss::Mse,
        // Within f32's comfortable range: 1e-300 became 0 as f32, and the loss NaN.
        Some(d) if d.is_finite() && (1e-6..=1e6).contains(&d) => Loss::Huber(d as f32),
        Some(d) => {
            return Err(CliError::Usage(format!(
                "--huber-delta {} must be in 1e-6..=1e6, or 0 for the MSE",
                evcatch_runtime::limits::show(d)
            )));
        }
    };
    fit(&tr, &va, &cfg, None, meta, &a.out, "train")
}

/// Options of `evcatch finetune`.
#[derive(clap::Args)]
pub struct FinetuneArgs {
    /// The model to start from.
    #[arg(long)]
    model: PathBuf,
    /// The fine-tuned model.
    #[arg(long, short)]
    out: PathBuf,
    /// Recordings to track (labels: where the tracker's own full-rate track crosses the column).
    recordings: Vec<PathBuf>,
    /// Track CSVs (`trajectory,t_us,x_px,y_px`) instead of recordings; labels: their crossing.
    #[arg(long, num_args = 1..)]
    tracks: Vec<PathBuf>,
    /// The lab's interception column (default: the config's `[setup]`).
    #[arg(long)]
    interception_x: Option<f64>,
    /// The lab's deployment config: its `[setup]` is the geometry of the recordings (default:
    /// the checkout's deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Epochs.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Initial learning rate (smaller than from scratch).
    #[arg(long, default_value_t = 0.002)]
    lr: f64,
    /// Learning-rate factor per epoch.
    #[arg(long, default_value_t = 0.85)]
    lr_decay: f64,
    /// Hold out every k-th trajectory for validation instead of whole recordings (default
    /// with fewer than 4 inputs: every 10th).
    #[arg(long)]
    val_every: Option<usize>,
    /// Hold out the last N recordings (or track CSVs) whole for validation: the validation loss
    /// then measures sessions the model has not seen (a camera's roll and lens differ a little
    /// between sessions), and when no epoch beats the starting model there, the starting model
    /// is what is saved. Default with 4 inputs or more: the last quarter (rounded up).
    #[arg(long, conflicts_with = "val_every")]
    val_recordings: Option<usize>,
    /// Threads per batch.
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

/// Which of a fine-tune's trajectories validate.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ValidationSplit {
    /// Every k-th trajectory.
    EveryKth(usize),
    /// The inputs (recordings or track CSVs) from this index on, whole.
    InputsFrom(usize),
}

impl ValidationSplit {
    /// The split the flags ask for, or by default: whole sessions when there are 4 inputs or
    /// more (a deployed model meets sessions it was not tuned on, and throws held out of the
    /// sessions it was tuned on flatter it: fine-tuned on field sessions, the 33 Hz model's
    /// loss on throws held out of them fell every epoch, while on sessions 06–07 held out
    /// whole it rose from the first),
    /// else every 10th throw.
    fn choose(
        every: Option<usize>,
        recordings: Option<usize>,
        inputs: usize,
    ) -> Result<Self, CliError> {
        match (every, recordings) {
            (Some(k), _) => {
                super::in_range("--val-every", k, 2..=1_000_000)?;
                Ok(Self::EveryKth(k))
            }
            (None, Some(n)) if n == 0 || n >= inputs => Err(CliError::Usage(format!(
                "--val-recordings {n}: give 1 to {} (of {inputs} inputs, at least one trains)",
                inputs.saturating_sub(1)
            ))),
            (None, Some(n)) => Ok(Self::InputsFrom(inputs - n)),
            (None, None) if inputs >= 4 => Ok(Self::InputsFrom(inputs - inputs.div_ceil(4))),
            (None, None) => Ok(Self::EveryKth(10)),
        }
    }

    /// Whether the `i`-th trajectory, from input `input`, validates.
    fn validates(&self, i: usize, input: usize) -> bool {
        match *self {
            Self::EveryKth(k) => i % k == k - 1,
            Self::InputsFrom(first) => input >= first,
        }
    }

    /// The progress line's words.
    fn describe(&self, inputs: &[&Path]) -> String {
        match *self {
            Self::EveryKth(k) => format!("one throw in {k}"),
            Self::InputsFrom(first) => format!(
                "whole recordings, held out of training: {}",
                inputs[first..]
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

/// Labels the trajectories of recordings of the lab `setup` with the deployment's tracker
/// (`trk`, sampling `s`): a model is tuned and measured on the tracks it will be served.
pub fn label_recordings(
    paths: &[PathBuf],
    s: Sampling,
    setup: &SetupConfig,
    trk: &TrackerConfig,
) -> Result<Vec<Labelled>, CliError> {
    let mut all = vec![];
    let progress = Progress::new("labelling", "recordings", paths.len() as u64);
    for (k, p) in paths.iter().enumerate() {
        let mut src = ReplaySource::open(p, None).map_err(other)?;
        let sz = src.sensor();
        let mut mt = MultiTracker::new(trk, setup.line(), sz.width, sz.height, &[s]);
        let (mut chunk, mut t) = (Chunk::default(), src.start_us().map_err(other)?);
        loop {
            chunk.clear();
            t += 100_000;
            let more = src.fill(t, &mut chunk).map_err(other)?;
            mt.push(&chunk.events);
            if !more {
                break;
            }
        }
        let mut items = mt.label().into_iter().next().unwrap_or_default();
        for l in &mut items {
            l.trajectory += k as u32 * TRACK_FILE_ID_STRIDE;
        }
        progress.println(&format!(
            "labelling: {}: {} labelled trajectories",
            p.display(),
            items.len()
        ));
        progress.inc(1);
        all.extend(items);
    }
    progress.finish();
    Ok(all)
}

/// Trajectory ids of the k-th track file are offset by k times this, so files do not collide.
pub const TRACK_FILE_ID_STRIDE: u32 = 10_000;

/// Labels the trajectories of track CSVs at `line` (ids offset by [`TRACK_FILE_ID_STRIDE`]
/// per file; with several files, ids at or above it are refused: they would collide).
pub fn label_tracks(paths: &[PathBuf], line: &InterceptionLine) -> Result<Vec<Labelled>, CliError> {
    let mut all = vec![];
    for (k, p) in paths.iter().enumerate() {
        let offset = u32::try_from(k)
            .ok()
            .and_then(|k| k.checked_mul(TRACK_FILE_ID_STRIDE))
            .ok_or_else(|| CliError::Usage(format!("{}: too many track files", p.display())))?;
        for (traj, pts) in read_track_csv(p)? {
            if paths.len() > 1 && traj >= TRACK_FILE_ID_STRIDE {
                return Err(CliError::Usage(format!(
                    "{}: trajectory {traj}: with several track files, trajectory ids must be \
                     below {TRACK_FILE_ID_STRIDE} (each file's are offset by that much)",
                    p.display()
                )));
            }
            let full: Vec<evcatch_tracker::TrackPoint> = pts
                .iter()
                .map(|s| evcatch_tracker::TrackPoint {
                    trajectory: traj,
                    t_us: s.t_us,
                    dt_us: s.dt_us,
                    x: s.x_px,
                    y: s.y_px,
                    first: false,
                    end: false,
                })
                .collect();
            if let Some((y_f, t_f)) = evcatch_pipeline::dataset::crossing(&full, line) {
                let samples: Vec<TrackInput> = pts.into_iter().filter(|s| s.t_us < t_f).collect();
                if samples.len() >= 3 {
                    all.push(Labelled {
                        trajectory: traj + offset,
                        samples,
                        y_f_px: y_f,
                        t_f_us: t_f,
                    });
                }
            }
        }
    }
    Ok(all)
}

/// Fine-tunes a model on real data.
pub fn finetune(a: FinetuneArgs) -> Result<(), CliError> {
    check_train_args(a.epochs, a.lr, a.lr_decay)?;
    if a.recordings.is_empty() == a.tracks.is_empty() {
        return Err(CliError::Usage(
            "give recordings or --tracks, not both, not neither".into(),
        ));
    }
    super::in_range("--threads", a.threads, 1..=super::MAX_THREADS)?;
    let n_inputs = a.recordings.len() + a.tracks.len();
    let split = ValidationSplit::choose(a.val_every, a.val_recordings, n_inputs)?;
    let inputs: Vec<&Path> = a
        .recordings
        .iter()
        .chain(&a.tracks)
        .map(|p| p.as_path())
        .collect();
    crate::output::refuse_inputs(&a.out, &[&inputs[..], &[a.model.as_path()]].concat())?;
    let base = Model::load(&a.model).map_err(other)?;
    let s = sampling(&base.meta.sampling)?;
    let file = super::load_config(a.config.clone())?;
    let mut setup: SetupConfig = file.section("setup")?;
    let lab_physics = file.section::<PredictorConfig>("predictor")?.physics;
    if let Some(x) = a.interception_x {
        setup.interception_x_px = x;
        setup
            .check(None)
            .map_err(|(k, m)| CliError::Usage(format!("--interception-x: {k}: {m}")))?;
    }
    let lab_items = if a.tracks.is_empty() {
        label_recordings(&a.recordings, s, &setup, &file.section("tracker")?)?
    } else {
        label_tracks(&a.tracks, &setup.line())?
    };
    // The model keeps thinking in the geometry it was trained in: the lab's trajectories are
    // mapped into it, as the running predictor maps the lab's samples.
    let map = FrameMap::between(&setup, &base.meta.geometry);
    let items: Vec<Labelled> = lab_items
        .into_iter()
        .map(|l| map_labelled(&map, l))
        .collect();
    eprintln!("finetune: validating on {}", split.describe(&inputs));
    let (mut tr, mut va) = (vec![], vec![]);
    for (i, l) in items.into_iter().enumerate() {
        let input = (l.trajectory / TRACK_FILE_ID_STRIDE) as usize;
        if split.validates(i, input) {
            va.push(l)
        } else {
            tr.push(l)
        }
    }
    let cfg = TrainConfig {
        hidden: base.weights.hidden,
        epochs: a.epochs,
        batch: 16,
        lr: a.lr,
        lr_decay: a.lr_decay,
        clip: 1.0,
        seed: 1,
        threads: a.threads,
        loss: loss_for(&base.meta),
        tbptt: 0,
    };
    let mut meta = base.meta.clone();
    // A physics-informed model corrects the lab's physics (`[predictor.physics]`), seen in
    // its frame.
    if let Some(p) = &mut meta.prior {
        p.physics = map.physics(&lab_physics);
    }
    meta.manifest = serde_json::json!({ "kind": "finetune", "base_model": a.model.display().to_string(), "base_manifest": base.meta.manifest,
        "data": a.recordings.iter().chain(&a.tracks).map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "command": std::env::args().collect::<Vec<_>>().join(" ") });
    fit(&tr, &va, &cfg, Some(base), meta, &a.out, "finetune")
}

/// Reads `trajectory,t_us,x_px,y_px` (dt computed per trajectory; rows of several
/// trajectories may be interleaved).
pub fn read_track_csv(p: &Path) -> Result<Vec<(u32, Vec<TrackInput>)>, CliError> {
    let text = evcatch_runtime::input::read_to_string(p, evcatch_runtime::input::MAX_DATA_BYTES)
        .map_err(|e| other(format!("{}: {e}", p.display())))?;
    let tracks = evcatch_tracker::track_csv::parse_track_csv(&text)
        .map_err(|e| other(format!("{}: {e}", p.display())))?;
    Ok(tracks
        .into_iter()
        .map(|(traj, rows)| {
            let inputs = rows
                .iter()
                .enumerate()
                .map(|(i, r)| TrackInput {
                    trajectory: traj,
                    t_us: r.t_us,
                    dt_us: if i == 0 { 0 } else { r.t_us - rows[i - 1].t_us },
                    x_px: r.x_px,
                    y_px: r.y_px,
                    sampling: ipc_schema::Sampling::Events,
                })
                .collect();
            (traj, inputs)
        })
        .collect())
}

/// Options of `evcatch predict`.
#[derive(clap::Args)]
pub struct PredictArgs {
    /// Model (.safetensors), or `physics` for the ballistic baseline (default: the config's).
    #[arg(long)]
    model: Option<String>,
    /// Weight storage of a learned model's step (default: the config's `[predictor] precision`).
    #[arg(long, value_parser = ["f32", "f16", "i16"])]
    precision: Option<String>,
    /// Track CSV (`trajectory,t_us,x_px,y_px`).
    track: PathBuf,
    /// Write here instead of standard output.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// The lab's interception column (default: the config's `[setup]`).
    #[arg(long)]
    interception_x: Option<f64>,
    /// γ over this many predictions (default: the sampling's, 15 / 3 / 1).
    #[arg(long)]
    gamma_n: Option<usize>,
    /// Deployment config whose `[predictor]` to use (default: the checkout's
    /// deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short)]
    config: Option<PathBuf>,
}

/// The weight precision named on the command line.
pub fn precision_arg(name: &str) -> Result<Precision, CliError> {
    match name {
        "f32" => Ok(Precision::F32),
        "f16" => Ok(Precision::F16),
        "i16" => Ok(Precision::I16),
        other => Err(CliError::Usage(format!(
            "unknown precision {other:?} (f32, f16, i16)"
        ))),
    }
}

/// The lab's `[setup]` from `file`, with `--interception-x` applied and checked.
pub fn setup_from(
    file: &evcatch_runtime::ConfigFile,
    interception_x: Option<f64>,
) -> Result<SetupConfig, CliError> {
    let mut setup: SetupConfig = file.section("setup")?;
    if let Some(x) = interception_x {
        setup.interception_x_px = x;
        setup
            .check(None)
            .map_err(|(k, m)| CliError::Usage(format!("--interception-x: {k}: {m}")))?;
    }
    Ok(setup)
}

/// The predictor `--model`/`--precision` name, defaulting to the config's `[predictor]` for
/// the tracker's `sampling`; a CLI model path is taken as given (relative to the working
/// directory), a config's relative to the config file.
pub fn spec_from(
    file: &evcatch_runtime::ConfigFile,
    model: Option<&str>,
    precision: Option<&str>,
    sampling: Sampling,
) -> Result<PredictorSpec, CliError> {
    let cfg: PredictorConfig = file.section("predictor")?;
    let spec = match model {
        Some(m) => {
            let p = match precision {
                Some(p) => precision_arg(p)?,
                None => cfg.precision.reproducible(),
            };
            PredictorSpec::parse(m, p, &cfg.physics, Path::to_path_buf)
        }
        None => {
            let mut spec = cfg.spec(file, sampling);
            // Offline verbs stay reproducible: one precision, never timed (`auto` → i16).
            if let PredictorSpec::Lstm { precisions, .. } = &mut spec {
                *precisions = vec![match precision {
                    Some(p) => precision_arg(p)?,
                    None => cfg.precision.reproducible(),
                }];
            }
            spec
        }
    };
    if let PredictorSpec::Lstm { path, .. } = &spec {
        crate::output::note_input(path);
    }
    Ok(spec)
}

/// Builds `spec` for the lab `setup` (a learned model trained elsewhere answers through its
/// frame map).
pub fn predictor(spec: &PredictorSpec, setup: &SetupConfig) -> Result<BuiltPredictor, CliError> {
    spec.build(setup).map_err(|e| match e {
        SpecError::Physics(..) => CliError::Usage(e.to_string()),
        _ => other(e),
    })
}

/// One row per input sample: `trajectory,t_us,x_px,y_px,y_f_px,t_f_us,gamma`.
pub fn predict(a: PredictArgs) -> Result<(), CliError> {
    if let Some(out) = &a.out {
        let mut inputs: Vec<&Path> = vec![&a.track];
        if let Some(m) = &a.model {
            inputs.push(Path::new(m));
        }
        crate::output::refuse_inputs(out, &inputs)?;
    }
    // The bound `[predictor] gamma_n` has.
    let gamma_n = a
        .gamma_n
        .map(|n| super::in_range("--gamma-n", n, evcatch_runtime::limits::GAMMA_N))
        .transpose()?;
    let file = super::load_config(a.config.clone())?;
    let setup = setup_from(&file, a.interception_x)?;
    let spec = spec_from(
        &file,
        a.model.as_deref(),
        a.precision.as_deref(),
        tracker_sampling(&file)?,
    )?;
    let built = predictor(&spec, &setup)?;
    // A track CSV does not say how it was sampled: a learned model's own sampling (what it
    // expects), else spatial sampling, sets γ's window.
    let sampling = built.sampling.unwrap_or(Sampling::Events);
    let mut session = Session::new(built.predictor, gamma_n);
    let mut text = String::from("trajectory,t_us,x_px,y_px,y_f_px,t_f_us,gamma\n");
    for (_, samples) in read_track_csv(&a.track)? {
        for mut s in samples {
            s.sampling = sampling;
            let ans = session.step(&s);
            let g = if ans.gamma.is_finite() {
                format!("{:.3}", ans.gamma)
            } else {
                String::new()
            };
            text.push_str(&format!(
                "{},{},{:.3},{:.3},{:.3},{},{}\n",
                s.trajectory, s.t_us, s.x_px, s.y_px, ans.end.y_f_px, ans.end.t_f_us, g
            ));
        }
    }
    match &a.out {
        Some(path) => crate::output::write_file(path, text.as_bytes(), &[&a.track]),
        None => std::io::stdout().write_all(text.as_bytes()).map_err(other),
    }
}

/// Options of `evcatch accuracy`.
#[derive(clap::Args)]
pub struct AccuracyArgs {
    /// Models (.safetensors) and/or `physics`.
    #[arg(long, num_args = 1.., required = true)]
    model: Vec<String>,
    /// Weight storage of the learned models' step (default: the config's).
    #[arg(long, value_parser = ["f32", "f16", "i16"])]
    precision: Option<String>,
    /// Deployment config whose `[predictor]` settings to use (default: the checkout's
    /// deploy/evcatch.toml, else built-in defaults).
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Labelled trajectories: a dataset CSV (`evcatch dataset`), or recordings to track and
    /// label like `finetune` does.
    data: Vec<PathBuf>,
    /// Sampling used to track recordings (default: each model's own).
    #[arg(long)]
    sampling: Option<String>,
    /// One JSON line per model instead of the table.
    #[arg(long)]
    json: bool,
}

/// Mean end-point error at 25/50/75/90 % of each trajectory, per model.
pub fn accuracy(a: AccuracyArgs) -> Result<(), CliError> {
    if a.data.is_empty() {
        return Err(CliError::Usage(
            "give a dataset CSV or recordings (before `--model`, or after `--`: `--model` takes \
             every value up to it)"
                .into(),
        ));
    }
    let file = super::load_config(a.config.clone())?;
    let setup = setup_from(&file, None)?;
    let forced = a.sampling.as_deref().map(sampling).transpose()?;
    // Every model is built and every sampling's trajectories labelled before a line is
    // printed: a bad model or recording is one error, not half a table.
    let mut runs = vec![];
    // The learned models and their own samplings (the baseline answers any).
    let mut learned: Vec<(&String, Sampling)> = vec![];
    for m in &a.model {
        let spec = spec_from(&file, Some(m), a.precision.as_deref(), Sampling::Events)?;
        let built = predictor(&spec, &setup)?;
        let s = match (built.sampling, forced) {
            (Some(own), Some(f)) if own != f => {
                return Err(CliError::Usage(format!(
                    "--model {m}: trained for `{}` samples, not --sampling {} (a learned model \
                     answers only its own sampling)",
                    own.as_str(),
                    f.as_str()
                )));
            }
            (own, f) => f.or(own).unwrap_or(Sampling::Events),
        };
        if let Some(own) = built.sampling {
            learned.push((m, own));
        }
        runs.push((m, s, built.predictor));
    }
    let csv = a
        .data
        .iter()
        .all(|d| d.extension().is_some_and(|e| e == "csv"));
    // A dataset CSV is already labelled at one sampling: read once, it serves every model.
    let from_csv = if csv {
        let mut all = vec![];
        for (i, d) in a.data.iter().enumerate() {
            if a.data[..i].contains(d) {
                return Err(CliError::Usage(format!(
                    "{} is given twice: its trajectories would count twice",
                    d.display()
                )));
            }
            // `evcatch dataset` names each CSV by its sampling: a model of another one
            // would be scored on samples it never answers (1 s time errors, exit 0).
            let named = d
                .file_stem()
                .and_then(|s| s.to_str())
                .and_then(Sampling::from_name);
            if let Some((m, s)) = named.and_then(|n| learned.iter().find(|(_, s)| *s != n)) {
                return Err(CliError::Usage(format!(
                    "--model {m} answers `{}` samples, but {} holds `{}` ones",
                    s.as_str(),
                    d.display(),
                    named.map_or("", |n| n.as_str())
                )));
            }
            all.extend(read_csv(d).map_err(other)?);
        }
        Some(all)
    } else {
        None
    };
    let mut labelled: Vec<(Sampling, Vec<Labelled>)> = vec![];
    for &(_, s, _) in &runs {
        if labelled.iter().any(|(l, _)| *l == s) {
            continue;
        }
        let items = match &from_csv {
            Some(all) => all.clone(),
            None => label_recordings(&a.data, s, &setup, &file.section("tracker")?)?,
        };
        if items.is_empty() {
            return Err(CliError::Other(format!(
                "no labelled trajectories at `{}` in {}",
                s.as_str(),
                a.data
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        labelled.push((s, items));
    }
    if !a.json {
        println!(
            "{:<44} {:>6} | mean |ŷ_F − y_F| px at 25/50/75/90 % | mean |t̂_F − t_F| ms at 25/50/75/90 %",
            "model", "n"
        );
    }
    // The first model's errors, throw by throw: each later model measured on the same throws
    // is compared with it.
    let mut first: Option<(&str, Sampling, evcatch_predictor::accuracy::Errors)> = None;
    for (m, s, mut p) in runs {
        let items = labelled
            .iter()
            .find(|(l, _)| *l == s)
            .map(|(_, items)| items.as_slice())
            .unwrap_or_default();
        let mut errors = evcatch_predictor::accuracy::Errors::default();
        errors.add(p.as_mut(), items);
        let acc = errors.accuracy();
        let versus = first.as_ref().and_then(|(name, fs, fe)| {
            (*fs == s)
                .then(|| evcatch_predictor::paired::compare_y(fe, &errors, 1))
                .flatten()
                .map(|d| (*name, d))
        });
        if a.json {
            let mut line = serde_json::json!({"model": m, "sampling": s.as_str(), "accuracy": acc});
            if let Some((name, d)) = &versus {
                line["versus"] = serde_json::json!({ "model": name, "median_difference": d });
            }
            println!("{line}");
        } else {
            let f = |v: [f64; 4]| {
                v.iter()
                    .map(|x| format!("{x:6.1}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            println!(
                "{:<44} {:>6} | {} | {}",
                m,
                acc.trajectories,
                f(acc.y_error_px),
                f(acc.t_error_ms)
            );
            if let Some((name, d)) = &versus {
                println!("{}", versus_line(name, d));
            }
        }
        if first.is_none() {
            first = Some((m.as_str(), s, errors));
        }
    }
    Ok(())
}

/// The table's line under a model compared with the first: its median error less the first's
/// at each fraction, with the 95 % interval, marked `*` where the interval excludes 0.
fn versus_line(first: &str, d: &[evcatch_predictor::paired::MedianDifference; 4]) -> String {
    let cells: Vec<String> = d
        .iter()
        .map(|x| {
            format!(
                "{:+.2} [{:+.2}, {:+.2}]{}",
                x.px,
                x.interval_px[0],
                x.interval_px[1],
                if x.significant() { "*" } else { "" }
            )
        })
        .collect();
    format!(
        "  median − {first}'s, px, 95 % interval (* outside it): {}",
        cells.join(" | ")
    )
}

#[cfg(test)]
mod tests {
    use super::ValidationSplit;

    #[test]
    fn fine_tuning_validates_on_whole_sessions_when_there_are_enough() {
        use ValidationSplit::*;
        let c = ValidationSplit::choose;
        assert_eq!(c(None, None, 8).ok(), Some(InputsFrom(6)));
        assert_eq!(c(None, None, 5).ok(), Some(InputsFrom(3)));
        assert_eq!(c(None, None, 4).ok(), Some(InputsFrom(3)));
        assert_eq!(c(None, None, 3).ok(), Some(EveryKth(10)));
        assert_eq!(c(Some(5), None, 8).ok(), Some(EveryKth(5)));
        assert_eq!(c(None, Some(1), 2).ok(), Some(InputsFrom(1)));
        for bad in [
            c(None, Some(2), 2),
            c(None, Some(0), 5),
            c(Some(1), None, 8),
        ] {
            assert!(bad.is_err());
        }
        let s = InputsFrom(6);
        assert!(!s.validates(0, 5) && s.validates(0, 6) && s.validates(99, 7));
        assert!(EveryKth(10).validates(9, 0) && !EveryKth(10).validates(10, 0));
    }
}
