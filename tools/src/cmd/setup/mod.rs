//! `evcatch setup`: bring a new lab up from one recorded session. From its throws (recordings,
//! or track CSVs from another tracker) and optionally its calibration pairs it infers the
//! direction of travel, the image gravity and so the scale, the bounce and table rows, the
//! restitution and tangential loss; fits the physics baseline's priors; fine-tunes the learned
//! models in that geometry; fits the calibration; measures every candidate predictor on
//! throws held out of all fitting (in folds, so that every throw is held out once: every k-th
//! throw, or whole recordings, `folds`), by its
//! end-point errors and, with a calibration, by its catches in the closed loop; and writes a
//! complete deployment config (fitted on every throw; the base config with setup's choices
//! over it, `lab_config`) with a report.

mod choice;
mod folds;
mod home;
mod lab;
mod lab_config;

use super::CliError;
use super::learn::{FitOptions, TRACK_FILE_ID_STRIDE, fit_model, label_tracks, read_track_csv};
use choice::{Candidate, Choice, PhysicsChoice, choose_for};
use evcatch_camera::source::{Chunk, EventSource, ReplaySource};
use evcatch_geometry::{Direction, InterceptionLine, SetupConfig};
use evcatch_pipeline::dataset::MultiTracker;
use evcatch_pipeline::dataset::map_labelled;
use evcatch_pipeline::labelled_loop::catches;
use evcatch_pipeline::session_fit::TrackPoint3;
use evcatch_planner::calibration::{Calibration, Pair, fit_best, read_pairs_csv};
use evcatch_predictor::frame_map::FrameMap;
use evcatch_predictor::labelled::Labelled;
use evcatch_predictor::lstm::cell::Precision;
use evcatch_predictor::model::Model;
use evcatch_predictor::physics::PhysicsConfig;
use evcatch_predictor::shell::PredictorConfig;
use evcatch_predictor::spec::{PHYSICS, PredictorSpec};
use evcatch_tracker::TrackerConfig;
use folds::{FoldBy, Folds};
use home::{LoopSource, choose_home};
use ipc_schema::Sampling;
use lab::{Lab, fit_lab, ordinal};
use lab_config::{LabDecisions, lab_config_text};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of `evcatch setup`.
#[derive(clap::Args)]
pub struct SetupArgs {
    /// Recordings of the session's throws (AEDAT4, EVT 2.0/3.0, ECD, YARP).
    recordings: Vec<PathBuf>,
    /// Track CSVs (`trajectory,t_us,x_px,y_px`) from another tracker, instead of recordings.
    #[arg(long, num_args = 1..)]
    tracks: Vec<PathBuf>,
    /// The calibration pairs (`pixel_y,robot_z_m`, 8 heights × 10); without them only the
    /// predictor is set up.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// The robot's interception column, px.
    #[arg(long)]
    interception_x: f64,
    /// Sensor size `WxH` for recordings without a header (ECD, YARP).
    #[arg(long)]
    sensor: Option<String>,
    /// The folder to write (`evcatch.toml`, `setup.json`, `models/`, `calibration.toml`); it
    /// must not exist or be empty.
    #[arg(long, short)]
    out: PathBuf,
    /// Base deployment config (default: the checkout's deploy/evcatch.toml, else built-in
    /// defaults): its tracker, predictor settings and robot range are used, and the lab's
    /// config is this one with setup's choices written over it.
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Where the models to fine-tune are (`events.safetensors`, …).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// The candidates are measured in k folds: each time every k-th throw (from the first,
    /// the second, …) is held out of all fitting, so every throw is held out once.
    #[arg(long, default_value_t = 4)]
    hold_out_every: usize,
    /// Measure the candidates with one fold per recording (or track file) instead, each held
    /// out whole: how a predictor does on a session it was not fitted on (needs two or more,
    /// each leaving enough throws to fit on).
    #[arg(long, conflicts_with = "hold_out_every")]
    hold_out_recordings: bool,
    /// Fine-tuning epochs per model.
    #[arg(long, default_value_t = 8)]
    epochs: usize,
    /// Threads for fine-tuning.
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

const SAMPLINGS: [Sampling; 3] = [Sampling::Events, Sampling::Events33Hz, Sampling::Events10Hz];
/// How far before the line a track must start to count as a throw, px.
const MIN_RUN_PX: f64 = 40.0;
/// Fewest crossing throws a session must hold.
const MIN_THROWS: usize = 8;
fn other(e: impl std::fmt::Display) -> CliError {
    CliError::Other(e.to_string())
}

/// Labelled trajectories per sampling name.
type BySampling = BTreeMap<&'static str, Vec<Labelled>>;

/// Trajectory ids of the k-th recording are offset by k times this.
const RECORDING_ID_STRIDE: u32 = 100_000;

/// The session's throws: full-rate tracks (for the physics fit) and labelled trajectories per
/// sampling, in throw order.
struct Session {
    direction: Direction,
    full: Vec<Vec<TrackPoint3>>,
    /// The trajectory id of each of `full` (its labels' id at every sampling).
    full_ids: Vec<u32>,
    /// Ids of the k-th input (recording or track file) are offset by k times this.
    id_stride: u32,
    labelled: BySampling,
    sensor: Option<(u16, u16)>,
}

/// Tracks the recordings for both directions at once and keeps the one the throws cross in.
fn from_recordings(
    paths: &[PathBuf],
    column: f64,
    tracker: &TrackerConfig,
    sensor: Option<(u16, u16)>,
) -> Result<Session, CliError> {
    let dirs = [Direction::LeftToRight, Direction::RightToLeft];
    let mut per_dir: Vec<(Vec<u32>, Vec<Vec<TrackPoint3>>, BySampling)> =
        vec![Default::default(), Default::default()];
    let mut size = None;
    for (k, p) in paths.iter().enumerate() {
        let sz =
            sensor.map(|(width, height)| evcatch_camera::formats::SensorSize { width, height });
        // The source's errors name the recording.
        let mut src = ReplaySource::open(p, sz).map_err(other)?;
        let s = src.sensor();
        if let Some((w, h)) = size.filter(|&(w, h)| (w, h) != (s.width, s.height)) {
            return Err(CliError::Usage(format!(
                "{} is {}x{} but the recordings before it are {w}x{h}: one lab is one camera",
                p.display(),
                s.width,
                s.height
            )));
        }
        size = Some((s.width, s.height));
        if column >= s.width as f64 {
            return Err(CliError::Usage(format!(
                "--interception-x {column} is outside the {}-px-wide sensor of {}",
                s.width,
                p.display()
            )));
        }
        let before = [per_dir[0].1.len(), per_dir[1].1.len()];
        let mut trackers: Vec<MultiTracker> = dirs
            .iter()
            .map(|&direction| {
                let line = InterceptionLine {
                    column_px: column,
                    direction,
                };
                MultiTracker::new(tracker, line, s.width, s.height, &SAMPLINGS)
            })
            .collect();
        let (mut chunk, mut t) = (Chunk::default(), src.start_us().map_err(other)?);
        loop {
            chunk.clear();
            t += 100_000;
            let more = src.fill(t, &mut chunk).map_err(other)?;
            for m in &mut trackers {
                m.push(&chunk.events);
            }
            if !more {
                break;
            }
        }
        for (d, m) in trackers.iter().enumerate() {
            let line = InterceptionLine {
                column_px: column,
                direction: dirs[d],
            };
            let mut by: BTreeMap<u32, Vec<TrackPoint3>> = BTreeMap::new();
            for p in &m.full_points {
                by.entry(p.trajectory).or_default().push((p.t_us, p.x, p.y));
            }
            // A throw comes from afar: a track that starts just short of the line (the
            // centroid of a ball leaving the image drifts back across it) is not one.
            by.retain(|_, pts| pts.first().is_some_and(|p| line.ahead(p.1) >= MIN_RUN_PX));
            let labels: Vec<Vec<Labelled>> = m
                .label()
                .into_iter()
                .map(|v| {
                    v.into_iter()
                        .filter(|l| by.contains_key(&l.trajectory))
                        .collect()
                })
                .collect();
            let crossing: std::collections::HashSet<u32> =
                labels[0].iter().map(|l| l.trajectory).collect();
            by.retain(|t, _| crossing.contains(t));
            let offset = k as u32 * RECORDING_ID_STRIDE;
            per_dir[d].0.extend(by.keys().map(|t| t + offset));
            per_dir[d].1.extend(by.into_values());
            for (s, mut items) in SAMPLINGS.iter().zip(labels) {
                for l in &mut items {
                    l.trajectory += offset;
                }
                per_dir[d].2.entry(s.as_str()).or_default().extend(items);
            }
        }
        eprintln!(
            "setup: {}: {} / {} throws cross column {column} left-to-right / right-to-left",
            p.display(),
            per_dir[0].1.len() - before[0],
            per_dir[1].1.len() - before[1],
        );
    }
    let counts = [per_dir[0].1.len(), per_dir[1].1.len()];
    let d = choose_direction(counts, column)?;
    let (full_ids, full, labelled) = per_dir.swap_remove(d);
    Ok(Session {
        direction: dirs[d],
        full,
        full_ids,
        id_stride: RECORDING_ID_STRIDE,
        labelled,
        sensor: size,
    })
}

/// Refuses a recording or track file given twice (under any spelling, or a link to it): its
/// throws would sit in the held-out folds and, as copies, in the folds fitted, which makes
/// every candidate look better than it is.
fn refuse_duplicates<'p>(paths: impl Iterator<Item = &'p PathBuf>) -> Result<(), CliError> {
    let mut seen: Vec<((u64, u64), &PathBuf)> = vec![];
    for p in paths {
        let Some(id) = crate::output::identity(p) else {
            continue; // reported by the reader, with its own words
        };
        if let Some((_, first)) = seen.iter().find(|(i, _)| *i == id) {
            return Err(CliError::Usage(format!(
                "{} and {} are the same file: give each recording once",
                first.display(),
                p.display()
            )));
        }
        seen.push((id, p));
    }
    Ok(())
}

/// The direction most throws cross the column in; refuses a session of both.
fn choose_direction(counts: [usize; 2], column: f64) -> Result<usize, CliError> {
    let (best, worst) = if counts[0] >= counts[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    if counts[best] == 0 {
        return Err(CliError::Usage(format!(
            "no throw crosses the interception column {column} (check --interception-x)"
        )));
    }
    if counts[worst] >= 3 && counts[worst] * 2 >= counts[best] {
        return Err(CliError::Usage(format!(
            "mixed directions: {} throws cross column {column} left to right and {} right to left; \
             set up one geometry per session",
            counts[0], counts[1]
        )));
    }
    Ok(best)
}

/// Track CSVs: each trajectory's direction from its own motion.
fn from_tracks(paths: &[PathBuf], column: f64) -> Result<Session, CliError> {
    let mut trajs = vec![];
    for (k, p) in paths.iter().enumerate() {
        for (id, pts) in read_track_csv(p)? {
            trajs.push((k, id, pts));
        }
    }
    let dir_of = |pts: &[evcatch_predictor::endpoint::TrackInput]| match (pts.first(), pts.last()) {
        (Some(a), Some(b)) if b.x_px > a.x_px => Some(0usize),
        (Some(a), Some(b)) if b.x_px < a.x_px => Some(1usize),
        _ => None,
    };
    let dirs = [Direction::LeftToRight, Direction::RightToLeft];
    let mut counts = [0usize; 2];
    for (_, _, pts) in &trajs {
        let line = |d: usize| InterceptionLine {
            column_px: column,
            direction: dirs[d],
        };
        if let Some(d) = dir_of(pts)
            && pts
                .windows(2)
                .any(|w| line(d).crossing_fraction(w[0].x_px, w[1].x_px).is_some())
        {
            counts[d] += 1;
        }
    }
    let d = choose_direction(counts, column)?;
    let line = InterceptionLine {
        column_px: column,
        direction: dirs[d],
    };
    let labelled = label_tracks(paths, &line)?;
    let keep: std::collections::HashSet<u32> = labelled.iter().map(|l| l.trajectory).collect();
    // label_tracks refused ids that would overflow or collide with the offset.
    let (full_ids, full): (Vec<u32>, Vec<Vec<TrackPoint3>>) = trajs
        .into_iter()
        .map(|(k, id, pts)| (id + k as u32 * TRACK_FILE_ID_STRIDE, pts))
        .filter(|(id, _)| keep.contains(id))
        .map(|(id, pts)| (id, pts.iter().map(|s| (s.t_us, s.x_px, s.y_px)).collect()))
        .unzip();
    let mut by = BTreeMap::new();
    // Tracks from elsewhere are taken as they were sampled (like the 2-px `events` sampling).
    by.insert(Sampling::Events.as_str(), labelled);
    Ok(Session {
        direction: dirs[d],
        full,
        full_ids,
        id_stride: TRACK_FILE_ID_STRIDE,
        labelled: by,
        sensor: None,
    })
}

/// Runs the setup.
pub fn run(a: SetupArgs) -> Result<(), CliError> {
    let started = std::time::Instant::now();
    if a.recordings.is_empty() == a.tracks.is_empty() {
        return Err(CliError::Usage(
            "give recordings or --tracks, not both, not neither".into(),
        ));
    }
    if !(a.interception_x.is_finite() && (0.0..=4096.0).contains(&a.interception_x)) {
        return Err(CliError::Usage(format!(
            "--interception-x {} must be a column of the sensor",
            evcatch_runtime::limits::show(a.interception_x)
        )));
    }
    if a.hold_out_every < 2 {
        return Err(CliError::Usage(
            "--hold-out-every must be at least 2".into(),
        ));
    }
    super::in_range("--epochs", a.epochs, 1..=super::learn::MAX_EPOCHS)?;
    super::in_range("--threads", a.threads, 1..=super::MAX_THREADS)?;
    if a.out.exists() && std::fs::read_dir(&a.out).map_or(true, |mut d| d.next().is_some()) {
        return Err(CliError::Usage(format!(
            "{} exists and is not empty: set up into a new folder",
            a.out.display()
        )));
    }
    // Where the folder will be made, checked before the minutes of fitting.
    crate::output::preflight_dir(&a.out)?;
    refuse_duplicates(a.recordings.iter().chain(&a.tracks))?;
    let base = super::load_config(a.config.clone())?;
    // The lab's config is the base with setup's choices over it: a section of the base the
    // services would refuse is refused now, not after the minutes of fitting.
    super::config::check_sections(&base)?;
    let tracker: TrackerConfig = base.section("tracker")?;
    let predictor_cfg: PredictorConfig = base.section("predictor")?;
    let franka: evcatch_franka::config::FrankaConfig = base.section("franka")?;
    let base_setup: SetupConfig = base.section("setup")?;
    let sensor = match &a.sensor {
        Some(s) => Some(super::recording::parse_sensor(s)?),
        None => None,
    }
    .map(|s| (s.width, s.height));
    // Calibration first: a bad file should not cost the minutes of fitting.
    let pairs = match &a.calibration {
        Some(p) => Some(check_pairs(p, &franka.motion)?),
        None => None,
    };

    // 1. The throws.
    let mut session = if a.tracks.is_empty() {
        from_recordings(&a.recordings, a.interception_x, &tracker, sensor)?
    } else {
        from_tracks(&a.tracks, a.interception_x)?
    };
    // The recordings' own size, else the one given (track CSVs carry none).
    session.sensor = session.sensor.or(sensor);
    let n_throws = session.full.len();
    if n_throws < MIN_THROWS {
        return Err(CliError::Usage(format!(
            "too few throws: {n_throws} cross the column, at least {MIN_THROWS} are needed"
        )));
    }
    let split = if a.hold_out_recordings {
        let inputs = a.recordings.len() + a.tracks.len();
        let stride = session.id_stride;
        // Each recording held out must leave enough throws to fit the lab on.
        (inputs >= 2)
            .then(|| Folds::by_recording(&session.full_ids, |id| id / stride, (2, MIN_THROWS)))
            .flatten()
            .ok_or_else(|| {
                CliError::Usage(format!(
                    "--hold-out-recordings: needs two recordings or more, each with two throws \
                     crossing and leaving {MIN_THROWS} to fit on"
                ))
            })?
    } else {
        let k = a.hold_out_every;
        if k > n_throws / 2 {
            return Err(CliError::Usage(format!(
                "--hold-out-every {k}: every fold needs two throws, so at most {} for {n_throws} throws",
                n_throws / 2
            )));
        }
        Folds::by_throw(&session.full_ids, k)
    };
    // After the session's own errors, before the fitting and fine-tuning: the default is
    // relative to the working folder, and a wrong one would silently fit physics alone.
    if !a.models.is_dir() {
        return Err(CliError::Usage(format!(
            "--models {}: no such folder (setup fine-tunes the shipped models: run it from the \
             checkout, or give the folder; an empty one sets up the physics baseline only)",
            a.models.display()
        )));
    }

    let k = split.len();
    eprintln!(
        "setup: {n_throws} throws, travelling {}; fitting on all of them, and {k} times without {} to measure the candidates",
        session.direction.as_str(),
        match split.by() {
            FoldBy::Recording => "one recording".to_string(),
            FoldBy::Throw => format!("every {}", ordinal(k)),
        },
    );

    // 2. Geometry and bounces: from every throw for the deployment, and per fold.
    let base_physics = &predictor_cfg.physics;
    let lab_of = |tracks: &[Vec<TrackPoint3>], what: &str| {
        fit_lab(
            tracks,
            a.interception_x,
            session.direction,
            (&base_setup, base_physics),
            session.sensor,
            what,
        )
    };
    let lab = lab_of(&session.full, "the session")?;
    let indices: Vec<usize> = (0..n_throws).collect();
    let folds: Vec<Lab> = (0..k)
        .map(|f| {
            let rest: Vec<Vec<TrackPoint3>> = split
                .split(&indices, |&i| session.full_ids[i], f)
                .0
                .into_iter()
                .map(|i| session.full[i].clone())
                .collect();
            lab_of(&rest, &format!("fold {}", f + 1))
        })
        .collect::<Result<_, _>>()?;
    let (fitted, setup) = (&lab.fitted, &lab.setup);
    eprintln!(
        "setup: gravity {:.0} px/s² → {:.1} px/m; bounce row {:.1} → table row {:.1}; restitution {:.2} ± {:.2}; tangential loss {:.2} ± {:.2} ({} arcs, {} bounces)",
        fitted.gravity_px_s2,
        fitted.px_per_m,
        fitted.bounce_row_px,
        setup.table_row_px,
        fitted.restitution.mean,
        fitted.restitution.sd,
        fitted.tangential_loss.mean,
        fitted.tangential_loss.sd,
        fitted.arcs,
        fitted.bounces
    );

    // 3. Write into a temporary folder beside the target, moved in complete (and removed on
    // an error or Ctrl-C).
    let out = crate::output::OutputDir::create(&a.out)?;
    let tmp = out.dir().to_path_buf();
    std::fs::create_dir_all(tmp.join("models"))
        .map_err(|e| other(format!("{}: {e}", tmp.display())))?;
    // The calibration, and with it the closed loop the candidates are judged in.
    let calibration = match &pairs {
        Some(p) => Some(fit_best(p).map_err(|e| CliError::Usage(e.to_string()))?),
        None => None,
    };
    if let Some(w) = calibration.as_ref().and_then(Calibration::doubt) {
        eprintln!("setup: warning: calibration: {w}");
    }
    let loop_source = calibration.as_ref().map(|c| LoopSource {
        base: &base,
        franka: &franka,
        calibration: c.model,
    });
    let result = write_setup(
        &a,
        &session,
        (&lab, &folds, &split),
        (&predictor_cfg, tracker.sampling.0),
        pairs.as_deref().zip(calibration.as_ref()),
        (&base, loop_source.as_ref()),
        &tmp,
    );
    result?;
    out.commit(None)?;
    eprintln!(
        "setup: wrote {} in {:.0} s; run with -c {}",
        a.out.display(),
        started.elapsed().as_secs_f64(),
        a.out.join("evcatch.toml").display()
    );
    Ok(())
}

/// Fine-tunes the model at `base_path` on the lab's `items` (every 5th validates), in `lab`'s
/// geometry seen through the lab→model map, into `out`.
fn tune(
    base_path: &Path,
    items: &[Labelled],
    lab: &Lab,
    a: &SetupArgs,
    out: &Path,
    what: &str,
) -> Result<(), CliError> {
    let base =
        Model::load(base_path).map_err(|e| other(format!("{}: {e}", base_path.display())))?;
    let map = FrameMap::between(&lab.setup, &base.meta.geometry);
    let ids: Vec<u32> = items.iter().map(|l| l.trajectory).collect();
    let (tr, va) = Folds::by_throw(&ids, 5).split(items, |l| l.trajectory, 4);
    let map_items = |v: Vec<Labelled>| -> Vec<Labelled> {
        v.into_iter().map(|l| map_labelled(&map, l)).collect()
    };
    let mut meta = base.meta.clone();
    // A physics-informed model corrects this lab's fitted physics, seen in its frame.
    if let Some(p) = &mut meta.prior {
        p.physics = map.physics(&lab.physics);
    }
    meta.manifest = serde_json::json!({ "kind": "setup", "base_model": base_path.display().to_string(),
        "base_manifest": base.meta.manifest, "lab": setup_json(&lab.setup), "throws": items.len() });
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent).map_err(|e| other(format!("{}: {e}", parent.display())))?;
    }
    let hidden = base.weights.hidden;
    fit_model(
        &map_items(tr),
        &map_items(va),
        &FitOptions {
            hidden,
            epochs: a.epochs,
            lr: 0.002,
            lr_decay: 0.85,
            threads: a.threads,
        },
        Some(base),
        meta,
        out,
        what,
    )
}

/// Reads and checks the calibration pairs: they must span the robot's range.
fn check_pairs(
    path: &Path,
    motion: &evcatch_panda::motion::MotionConfig,
) -> Result<Vec<Pair>, CliError> {
    let pairs = read_pairs_csv(path).map_err(|e| CliError::Usage(e.to_string()))?;
    let mut heights: Vec<f64> = pairs.iter().map(|p| p.robot_z_m).collect();
    heights.sort_by(f64::total_cmp);
    heights.dedup_by(|a, b| (*a - *b).abs() < 1e-3);
    let span = heights.last().copied().unwrap_or(0.0) - heights.first().copied().unwrap_or(0.0);
    let range = motion.height_max_m - motion.height_min_m;
    if heights.len() < 3 || span < 0.5 * range {
        return Err(CliError::Usage(format!(
            "{}: the calibration heights span {:.2} m at {} heights; they must cover at least half \
             the robot's {:.2} m range at 3 or more heights",
            path.display(),
            span,
            heights.len(),
            range
        )));
    }
    Ok(pairs)
}

#[allow(clippy::too_many_arguments)]
fn write_setup(
    a: &SetupArgs,
    session: &Session,
    (lab, folds, split): (&Lab, &[Lab], &Folds),
    (predictor_cfg, tracker_sampling): (&PredictorConfig, Sampling),
    calibration: Option<(&[Pair], &Calibration)>,
    (base, loop_source): (&evcatch_runtime::ConfigFile, Option<&LoopSource>),
    dir: &Path,
) -> Result<(), CliError> {
    let loop_parts = loop_source.map(|l| l.parts(l.home_m())).transpose()?;
    let loop_parts = loop_parts.as_ref();
    let (setup, fitted, physics) = (&lab.setup, &lab.fitted, &lab.physics);
    let precision: Precision = predictor_cfg.precision.reproducible();
    let lstm = |path: PathBuf| PredictorSpec::Lstm {
        path,
        precisions: vec![precision],
        kernel: Default::default(),
    };
    let geometry_only = PhysicsConfig {
        gravity_px_s2: None,
        bounce_row_px: None,
        ..predictor_cfg.physics.clone()
    };
    let k = folds.len();
    let fold_dir = dir.join(".folds");
    let mut candidates: Vec<Candidate> = vec![];
    for (f, fold_lab) in folds.iter().enumerate() {
        eprintln!(
            "setup: fold {}/{k}: measuring every candidate on every {} throw from the {}",
            f + 1,
            ordinal(k),
            ordinal(f + 1)
        );
        // A candidate's errors and catches on this fold's held-out throws, through a fresh
        // predictor of `spec` in this fold's geometry; `fresh` makes it in the first fold.
        let mut at = 0usize;
        let mut record = |at: usize,
                          fresh: &dyn Fn() -> Candidate,
                          sampling: &'static str,
                          spec: &PredictorSpec,
                          held: &[Labelled]|
         -> Result<(), CliError> {
            if candidates.len() == at {
                candidates.push(fresh());
            }
            let c = &mut candidates[at];
            if c.fold_specs.len() == f {
                c.fold_specs.push(spec.clone());
            }
            let mut p = spec.build(&fold_lab.setup).map_err(other)?.predictor;
            c.errors.entry(sampling).or_default().add(p.as_mut(), held);
            if let (Some(parts), Some(s)) = (loop_parts, Sampling::from_name(sampling)) {
                let p = spec.build(&fold_lab.setup).map_err(other)?.predictor;
                let got = catches(parts, s, p, predictor_cfg.gamma_n, held);
                let sum = match c.held_out_catches.get(sampling) {
                    Some(before) => before.plus(&got),
                    None => got,
                };
                c.held_out_catches.insert(sampling, sum);
            }
            Ok(())
        };
        // Physics: the setup's geometry with the default priors, and with the fitted ones.
        for (name, cfg, deployed) in [
            ("physics (geometry only)", &geometry_only, &geometry_only),
            ("physics (fitted priors)", &fold_lab.physics, physics),
        ] {
            let spec = PredictorSpec::Physics(cfg.clone());
            let fresh = || Candidate {
                physics: Some(deployed.clone()),
                ..Candidate::new(name.into(), None, None)
            };
            for (s, items) in &session.labelled {
                record(
                    at,
                    &fresh,
                    s,
                    &spec,
                    &split.split(items, |l| l.trajectory, f).1,
                )?;
            }
            at += 1;
        }
        // Learned: each shipped model of both kinds (the seed's plain LSTM and the
        // physics-informed one, `-pi`) as it is (through the frame map) and fine-tuned here.
        for ((s, items), (kind, kind_name)) in session
            .labelled
            .iter()
            .flat_map(|si| [(si, ("", "lstm")), (si, ("-pi", "lstm+physics"))])
        {
            let base_path = a.models.join(format!("{s}{kind}.safetensors"));
            // A model missing or unreadable is no candidate (said once), in every fold alike.
            if let Err(e) = Model::load(&base_path) {
                if f == 0 {
                    eprintln!("setup: {e}: no {kind_name} candidate for {s}");
                }
                continue;
            }
            let (fit, held) = split.split(items, |l| l.trajectory, f);
            // Also a choice: a few dozen throws can make fine-tuning worse than none (at
            // 10 Hz a throw has a dozen samples), and the held-out throws tell.
            let shipped = || Candidate {
                copy_from: Some(base_path.clone()),
                ..Candidate::new(
                    format!("{kind_name} {s} (shipped)"),
                    Some(*s),
                    Some(format!("models/{s}{kind}.shipped.safetensors")),
                )
            };
            record(at, &shipped, s, &lstm(base_path.clone()), &held)?;
            at += 1;
            let out = fold_dir.join(format!("{}/{s}{kind}.safetensors", f + 1));
            tune(
                &base_path,
                &fit,
                fold_lab,
                a,
                &out,
                &format!("setup fold {}/{k}", f + 1),
            )?;
            let tuned = || Candidate {
                tune_from: Some(base_path.clone()),
                ..Candidate::new(
                    format!("{kind_name} {s} (fine-tuned here)"),
                    Some(*s),
                    Some(format!("models/{s}{kind}.safetensors")),
                )
            };
            record(at, &tuned, s, &lstm(out), &held)?;
            at += 1;
        }
    }
    for c in &mut candidates {
        c.held_out = c.errors.iter().map(|(s, e)| (*s, e.accuracy())).collect();
    }
    // The fine-tuned candidates' deployable models: fine-tuned on every throw.
    for c in &candidates {
        let (Some(base), Some(file), Some(s)) = (&c.tune_from, &c.file, c.sampling) else {
            continue;
        };
        let items = session.labelled.get(s).map_or(&[][..], Vec::as_slice);
        tune(base, items, lab, a, &dir.join(file), "setup")?;
    }
    // The choice for every sampling measured: `model` serves the deployment tracker's,
    // `per_sampling` the others where their best differs.
    // (A tracker sampling the session does not label — frames — deploys the `events` choice.)
    let deployed_sampling = Some(tracker_sampling.as_str())
        .filter(|s| session.labelled.contains_key(s))
        .unwrap_or(Sampling::Events.as_str());
    // The tracker's sampling first: its choice fixes `[predictor.physics]` (a physics
    // candidate's settings, else the fitted ones a physics-informed model corrects), and the
    // other samplings weigh physics as written.
    let main =
        choose_for(&candidates, deployed_sampling, PhysicsChoice::Any)?.ok_or_else(|| {
            other(format!(
                "no candidate could be measured on the held-out `{deployed_sampling}` throws"
            ))
        })?;
    eprintln!(
        "setup: chose {} ({})",
        candidates[main.index].name, main.why
    );
    // Where the gripper waits, with that choice (its fold models are still there).
    let home = match loop_source {
        Some(source) => {
            let items = session.labelled.get(deployed_sampling);
            let h = choose_home(
                source,
                &candidates[main.index],
                (deployed_sampling, items.map_or(&[][..], Vec::as_slice)),
                (folds, split),
                predictor_cfg.gamma_n,
            )?;
            eprintln!(
                "setup: the gripper waits at {:.2} m (configured {:.2} m; held-out catches {})",
                h.chosen_m,
                h.configured_m,
                h.tried
                    .iter()
                    .map(|t| format!("{:.2} m {}", t.home_height_m, t.catches.caught))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            Some(h)
        }
        None => None,
    };
    let _ = std::fs::remove_dir_all(&fold_dir);
    let written = match &candidates[main.index].physics {
        Some(_) => main.index,
        None => candidates
            .iter()
            .position(|c| c.physics.as_ref() == Some(physics))
            .ok_or_else(|| other("no fitted physics candidate"))?,
    };
    let written_physics = candidates[written]
        .physics
        .clone()
        .unwrap_or_else(|| physics.clone());
    let mut choices = vec![];
    for sampling in session.labelled.keys().copied() {
        if sampling == deployed_sampling {
            continue;
        }
        if let Some(c) = choose_for(&candidates, sampling, PhysicsChoice::Only(written))? {
            choices.push(c);
        }
    }
    let model_of = |c: &Choice| {
        candidates[c.index]
            .file
            .clone()
            .unwrap_or_else(|| PHYSICS.into())
    };
    let model = model_of(&main);
    // Another sampling gets an entry when its best differs, and always when `model` is a
    // learned file (trained for the tracker's sampling only).
    let per_sampling: Vec<(&Choice, String)> = choices
        .iter()
        .map(|c| (c, model_of(c)))
        .filter(|(_, m)| *m != model || model != PHYSICS)
        .collect();
    for (c, _) in &per_sampling {
        eprintln!(
            "setup: at {} chose {} ({})",
            c.sampling, candidates[c.index].name, c.why
        );
    }
    // A chosen shipped model goes into the folder, so that it is complete on its own; the
    // others are not copied, and setup.json names no file for them.
    let chosen: Vec<usize> = std::iter::once(main.index)
        .chain(per_sampling.iter().map(|(c, _)| c.index))
        .collect();
    for (i, cand) in candidates.iter_mut().enumerate() {
        let (Some(from), Some(file)) = (&cand.copy_from, &cand.file) else {
            continue;
        };
        if chosen.contains(&i) {
            std::fs::copy(from, dir.join(file))
                .map_err(|e| other(format!("{} → {file}: {e}", from.display())))?;
        } else {
            cand.file = None;
        }
    }

    if let Some((_, c)) = calibration {
        std::fs::write(dir.join("calibration.toml"), c.to_toml())
            .map_err(|e| other(format!("calibration.toml: {e}")))?;
    }

    // The deployment config: the base with what setup decided written over it.
    let text = lab_config_text(
        base,
        &LabDecisions {
            setup,
            model: &model,
            per_sampling: per_sampling
                .iter()
                .map(|(c, m)| (c.sampling.to_string(), m.clone()))
                .collect(),
            measured: session.labelled.keys().map(|s| s.to_string()).collect(),
            physics: &written_physics,
            calibration: calibration.is_some(),
            home_height_m: home
                .as_ref()
                .filter(|h| h.chosen_m != h.configured_m)
                .map(|h| h.chosen_m),
            sensor: session.sensor,
        },
    )
    .map_err(|e| other(format!("evcatch.toml: {e}")))?;
    let cfg_path = dir.join("evcatch.toml");
    std::fs::write(&cfg_path, &text).map_err(|e| other(format!("{}: {e}", cfg_path.display())))?;
    // What it wrote must be a valid deployment config.
    let written = evcatch_runtime::ConfigFile::load(&cfg_path)?;
    super::config::check(&written)?;

    let report = serde_json::json!({
        "setup": setup_json(setup),
        "inferred": fitted,
        "throws": session.full.len(),
        "folds": folds.len(),
        "folds_by": split.by().as_str(),
        "sources": a.recordings.iter().chain(&a.tracks).map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "calibration": calibration.map(|(pairs, c)| serde_json::json!({
            "file": "calibration.toml", "model": c.model.name(), "pairs": pairs.len() })),
        "candidates": candidates,
        "home": home,
        "chosen": { "sampling": main.sampling, "name": candidates[main.index].name, "model": model, "why": main.why },
        "per_sampling": per_sampling.iter().map(|(c, m)| serde_json::json!({
            "sampling": c.sampling, "name": candidates[c.index].name, "model": m, "why": c.why })).collect::<Vec<_>>(),
    });
    std::fs::write(
        dir.join("setup.json"),
        serde_json::to_string_pretty(&report).map_err(other)? + "\n",
    )
    .map_err(|e| other(format!("setup.json: {e}")))?;
    Ok(())
}

fn setup_json(s: &SetupConfig) -> serde_json::Value {
    serde_json::json!({
        "interception_x_px": s.interception_x_px,
        "direction": s.direction.as_str(),
        "table_row_px": s.table_row_px,
        "px_per_m": s.px_per_m,
        "ball_radius_m": s.ball_radius_m,
    })
}
