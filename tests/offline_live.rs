//! Offline equals live: a deployment whose camera replays a recording publishes on `track`,
//! `prediction` and `command` what `evcatch replay --dump-samples` computes for the same
//! recording and config (DESIGN.md: "for the same input and config they must produce the same
//! samples").
//!
//! The live camera sends 4 ms batches while the offline chain reads 1 ms windows, so the test
//! also shows that batching does not change what the cores compute:
//!
//! - **track samples** are equal field for field, f32 positions bit for bit (the tracker's
//!   output depends on the events alone: a lost-ball timeout noticed at a batch end would be
//!   noticed at the next event too);
//! - **predictions** are equal field for field, f32 ŷ_F and γ bit for bit (the predictor sees
//!   the same wire samples in the same order);
//! - **commands** are the same commands in the same order — sequence, kind, trajectory,
//!   target height and start time bit for bit — because the planner decides from predictions
//!   alone while the robot waits at home (every first move) and, once it has moved,
//!   re-targets on predictions alone. A first move's arrival time is equal too: it is planned
//!   from rest at home in both. The exception is the stop height of a re-target that passes
//!   through its target (closed-loop, when stopping there would be late): like the arrival
//!   below, it depends on the state the move starts from.
//!
//! A re-target's **arrival time** cannot be equal, and no fixed tolerance bounds it: it is
//! planned from the robot's state at that moment, which offline is the simulated robot at the
//! sample's data time exactly and live the newest 1 kHz state the planner has read, of a robot
//! that applied each earlier re-target when it arrived over IPC (a pipeline latency after the
//! sample) rather than at the sample's data time. The time-optimal jerk-limited duration is not
//! a smooth function of that state: a few ms of lateness moved arrivals by 40–90 ms on a loaded
//! machine (the median is a few ms). So the test checks what is exact: every live re-target's
//! arrival and stop height are what the planner core computes from a robot state the driver
//! really published just before it; and the live gripper settles on each throw's final
//! target.
//!
//! The camera runs at real time (`speed = 1`): `speed = 0` would publish the recording in a
//! fraction of a second, beyond the 64-batch queue of a tracker on a loaded machine, and a
//! lost batch is a different input (the tracker counts it as dropped; this test fails saying
//! so). The services are started one by one, the camera last once the others are ready: the
//! supervisor starts them all at once, and events the tracker has not subscribed to yet would
//! also be a different input (its detection starts from the first event it sees).

use crate::harness::Sandbox;
use evcatch_planner::config::PlannerConfig;
use evcatch_planner::plan::{Command, PredictionIn, planning_state};
use evcatch_runtime::ConfigFile;
use ipc_schema::channels::{Commands, HealthCh, Predictions, RobotStates, Track};
use ipc_schema::{
    CommandKind, HealthState, Prediction, RobotCommand, RobotState, ServiceKind, Stamp, TrackSample,
};
use serde_json::Value;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The live tracker numbers trajectories from `generation << 20`: ids are compared below it.
const TRAJECTORY_MASK: u32 = 0xF_FFFF;

/// Robot states every this many 1 kHz ticks: a 640 ms queue for the test's own reader.
const STATE_EVERY_TICKS: i64 = 10;

/// A re-target was planned from one of the robot states the driver published last before it:
/// the newest, unless the planner had not read it yet (half a second of states at 100 Hz;
/// on an idle machine it is always the newest).
const RECENT_STATES: usize = 50;

fn int(v: &Value, k: &str) -> i64 {
    v[k].as_i64()
        .unwrap_or_else(|| panic!("{k} is not an integer in {v}"))
}

/// A float field of a JSON line, parsed from its text by `str::parse` (correctly rounded:
/// serde_json's default float parser may be one ulp off, and this test compares bits).
fn float(line: &str, k: &str) -> f64 {
    let key = format!("\"{k}\":");
    let at = line
        .find(&key)
        .unwrap_or_else(|| panic!("no {k} in {line}"))
        + key.len();
    let text = line[at..].split([',', '}']).next().unwrap_or_default();
    // Non-finite floats are written as null.
    if text == "null" {
        return f64::NAN;
    }
    text.parse()
        .unwrap_or_else(|e| panic!("{k} = {text:?} in {line}: {e}"))
}

fn stamp(v: &Value) -> Stamp {
    Stamp {
        data_time_us: int(&v["stamp"], "data_time_us"),
        publish_time_ns: int(&v["stamp"], "publish_time_ns") as u64,
    }
}

fn track_from(line: &str, v: &Value) -> TrackSample {
    TrackSample {
        stamp: stamp(v),
        sequence: int(v, "sequence") as u64,
        trajectory_id: int(v, "trajectory_id") as u32,
        sampling: int(v, "sampling") as u8,
        flags: int(v, "flags") as u8,
        _pad: [0; 2],
        t_us: int(v, "t_us"),
        dt_us: int(v, "dt_us"),
        x_px: float(line, "x_px") as f32,
        y_px: float(line, "y_px") as f32,
    }
}

fn prediction_from(line: &str, v: &Value) -> Prediction {
    Prediction {
        stamp: stamp(v),
        sequence: int(v, "sequence") as u64,
        track_sequence: int(v, "track_sequence") as u64,
        trajectory_id: int(v, "trajectory_id") as u32,
        generation: int(v, "generation") as u32,
        t_f_us: int(v, "t_f_us"),
        model_id: int(v, "model_id") as u64,
        y_f_px: float(line, "y_f_px") as f32,
        gamma: float(line, "gamma") as f32,
        compute_ns: int(v, "compute_ns") as u32,
        _pad: [0; 4],
    }
}

fn command_from(line: &str, v: &Value) -> RobotCommand {
    RobotCommand {
        stamp: stamp(v),
        sequence: int(v, "sequence") as u64,
        trajectory_id: int(v, "trajectory_id") as u32,
        strategy: int(v, "strategy") as u8,
        kind: int(v, "kind") as u8,
        _pad: [0; 2],
        target_z_m: float(line, "target_z_m"),
        start_time_us: int(v, "start_time_us"),
        arrival_time_us: int(v, "arrival_time_us"),
    }
}

/// What `evcatch replay --dump-samples` wrote, per channel.
#[derive(Default)]
struct Channels {
    track: Vec<TrackSample>,
    predictions: Vec<Prediction>,
    commands: Vec<RobotCommand>,
}

fn read_dump(text: &str) -> Channels {
    let mut c = Channels::default();
    for line in text.lines() {
        let v: Value = serde_json::from_str(line).expect("a JSON line");
        match v["channel"].as_str() {
            Some("track") => c.track.push(track_from(line, &v)),
            Some("prediction") => c.predictions.push(prediction_from(line, &v)),
            Some("command") => c.commands.push(command_from(line, &v)),
            other => panic!("unknown channel {other:?} in {line}"),
        }
    }
    c
}

/// Bit-exact float equality (NaN equals NaN).
fn same32(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn compare_track(live: &[TrackSample], offline: &[TrackSample]) {
    assert_eq!(live.len(), offline.len(), "track samples live / offline");
    let base = live
        .first()
        .map_or(0, |s| s.trajectory_id & !TRAJECTORY_MASK);
    for (l, o) in live.iter().zip(offline) {
        assert_eq!(
            l.trajectory_id & !TRAJECTORY_MASK,
            base,
            "one id base: {l:?}"
        );
        let same = l.sequence == o.sequence
            && l.trajectory_id & TRAJECTORY_MASK == o.trajectory_id
            && l.sampling == o.sampling
            && l.flags == o.flags
            && l.t_us == o.t_us
            && l.dt_us == o.dt_us
            && l.stamp.data_time_us == o.stamp.data_time_us
            && same32(l.x_px, o.x_px)
            && same32(l.y_px, o.y_px);
        assert!(
            same,
            "track sample differs:\n live    {l:?}\n offline {o:?}"
        );
    }
}

fn compare_predictions(live: &[Prediction], offline: &[Prediction]) {
    assert_eq!(live.len(), offline.len(), "predictions live / offline");
    for (l, o) in live.iter().zip(offline) {
        let same = l.sequence == o.sequence
            && l.track_sequence == o.track_sequence
            && l.trajectory_id & TRAJECTORY_MASK == o.trajectory_id
            && l.generation == 0
            && l.stamp.data_time_us == o.stamp.data_time_us
            && l.t_f_us == o.t_f_us
            && l.model_id == o.model_id
            && same32(l.y_f_px, o.y_f_px)
            && same32(l.gamma, o.gamma);
        assert!(same, "prediction differs:\n live    {l:?}\n offline {o:?}");
    }
}

/// Commands: equal decisions; arrivals as the doc comment says. `states` is every robot state
/// the driver published, in order; `planner` recomputes a re-target's arrival — and, for one
/// that passes through its target, its stop height — from one, answering the prediction of
/// `predictions` the command answers.
fn compare_commands(
    live: &[RobotCommand],
    offline: &[RobotCommand],
    states: &[RobotState],
    predictions: &[Prediction],
    planner: &evcatch_planner::plan::Planner,
) {
    assert_eq!(live.len(), offline.len(), "commands live / offline");
    let mut diffs_us: Vec<i64> = vec![];
    let mut unverifiable = 0;
    let mut deepest = 0;
    for (l, o) in live.iter().zip(offline) {
        let same = l.sequence == o.sequence
            && l.trajectory_id & TRAJECTORY_MASK == o.trajectory_id
            && l.kind == o.kind
            && l.strategy == o.strategy
            && l.start_time_us == o.start_time_us
            && l.stamp.data_time_us == o.stamp.data_time_us;
        // A re-target that passes through its target stops beyond it, as far as the state it
        // starts from needs (checked below, with its arrival); every other command stops at
        // ŷ_F's height, whatever the timing.
        let same_target = l.target_z_m.to_bits() == o.target_z_m.to_bits();
        assert!(
            same && (same_target || l.kind == CommandKind::Retarget as u8),
            "command differs:\n live    {l:?}\n offline {o:?}"
        );
        if l.kind == CommandKind::Move as u8 {
            assert_eq!(
                l.arrival_time_us, o.arrival_time_us,
                "a first move is planned from rest at home in both: {l:?}"
            );
            continue;
        }
        // The live planner planned from a state the driver published before this command:
        // the newest one, unless it had not read that yet. Find the one whose planned motion
        // gives the live arrival exactly.
        let request = Command::from_payload(l).expect("a valid command");
        let answered = predictions
            .iter()
            .find(|p| p.stamp.data_time_us == l.stamp.data_time_us)
            .map(PredictionIn::from)
            .expect("every command answers a prediction");
        let before = states.partition_point(|s| s.stamp.publish_time_ns < l.stamp.publish_time_ns);
        let window = &states[before.saturating_sub(RECENT_STATES)..before];
        let back = window.iter().rev().position(|s| {
            planning_state(s).is_some_and(|robot| {
                let arrival = planner.profile_for(&request, &robot).is_some_and(|p| {
                    l.start_time_us + (p.duration() * 1e6).round() as i64 == l.arrival_time_us
                });
                let stop = planner
                    .command_target(&answered, &robot)
                    .is_some_and(|z| z.to_bits() == l.target_z_m.to_bits());
                arrival && stop
            })
        });
        let used = back.is_some();
        deepest = deepest.max(back.unwrap_or(0));
        // The test's own reader may have lost states on a loaded machine (a sequence gap):
        // then the one used may be among them.
        let gap = window
            .windows(2)
            .any(|w| w[1].sequence != w[0].sequence + 1);
        assert!(
            used || gap,
            "no robot state the driver published gives the live arrival and stop of {l:?}"
        );
        unverifiable += usize::from(!used);
        diffs_us.push((l.arrival_time_us - o.arrival_time_us).abs());
    }
    // The live gripper settles on each throw's final target (it waits there before going
    // home).
    let mut finals: BTreeMap<u32, f64> = BTreeMap::new();
    for c in live {
        finals.insert(c.trajectory_id, c.target_z_m);
    }
    for (trajectory, z) in &finals {
        assert!(
            states.iter().any(|s| s.trajectory_id == *trajectory
                && (s.gripper_z_m - z).abs() < 1e-4
                && s.gripper_vz_mps.abs() < 1e-3),
            "the live gripper never settled on trajectory {trajectory}'s final target {z} m"
        );
    }
    diffs_us.sort_unstable();
    eprintln!(
        "re-target arrivals, live vs offline: {} compared, |difference| median {} µs, max {} µs; \
         each planned from the newest robot state published before it or at most {deepest} \
         older; {unverifiable} not verifiable (states lost by the test's reader)",
        diffs_us.len(),
        diffs_us.get(diffs_us.len() / 2).copied().unwrap_or(0),
        diffs_us.last().copied().unwrap_or(0),
    );
}

#[test]
fn a_replaying_deployment_publishes_what_evcatch_replay_computes() {
    let mut sb = Sandbox::new("");
    let rec = sb.dir.join("rec.evt3");
    let base = std::fs::read_to_string(&sb.config).expect("config");
    let cfg = sb.write(
        "live.toml",
        &format!(
            "{base}[camera]\nsource = \"replay\"\nbatch_us = 4000\nspeed = 1.0\n[camera.replay]\nfile = \"{}\"\n[planner]\nstrategy = \"closed-loop\"\n[franka]\nstate_every_ticks = {STATE_EVERY_TICKS}\n",
            rec.display()
        ),
    );

    // The recording, and what the offline chain computes for it.
    let mut sim = sb.evcatch();
    sim.args(["simulate", "--throws", "3", "--seed", "21", "--out"])
        .arg(&rec)
        .arg("--truth")
        .arg(sb.dir.join("rec.truth.csv"))
        .arg("-c")
        .arg(&cfg);
    let made = sb.run(sim, Duration::from_secs(60));
    assert!(made.status.success(), "simulate: {}", made.stderr);
    let dump = sb.dir.join("offline.jsonl");
    let mut replay = sb.evcatch();
    replay
        .arg("replay")
        .arg(&rec)
        .arg("--json")
        .arg("-c")
        .arg(&cfg)
        .arg("--dump-samples")
        .arg(&dump);
    let done = sb.run(replay, Duration::from_secs(60));
    assert!(done.status.success(), "replay: {}", done.stderr);
    let offline = read_dump(&std::fs::read_to_string(&dump).expect("the dump"));
    assert!(
        offline
            .track
            .iter()
            .filter(|s| s.flags & ipc_schema::TRACK_FIRST != 0)
            .count()
            == 3
            && offline
                .commands
                .iter()
                .filter(|c| c.kind == CommandKind::Move as u8)
                .count()
                == 3,
        "three throws tracked and moved for offline"
    );

    // The live deployment: the test subscribes first, then the services start downstream
    // first and the camera once every other one is ready.
    let ipc = sb.ipc("test-offline-live");
    let track = ipc.inbox::<Track>().expect("track inbox");
    let predictions = ipc.inbox::<Predictions>().expect("prediction inbox");
    let commands = ipc.inbox::<Commands>().expect("command inbox");
    let states = ipc.inbox::<RobotStates>().expect("robot state inbox");
    let health = ipc.inbox::<HealthCh>().expect("health inbox");
    let mut children = BTreeMap::new();
    for name in ["franka", "planner", "predictor", "tracker"] {
        let mut cmd = sb.evcatch();
        cmd.args(["service", name, "--config"]).arg(&cfg);
        children.insert(name, sb.spawn_logged(cmd, name));
    }
    let mut live = Channels::default();
    let mut robot: Vec<RobotState> = vec![];
    let mut tracker_dropped = 0u64;
    let mut ready = std::collections::BTreeSet::new();
    let mut drain = |live: &mut Channels,
                     robot: &mut Vec<RobotState>,
                     ready: &mut std::collections::BTreeSet<u8>| {
        track.drain(|s| live.track.push(s)).expect("track");
        predictions
            .drain(|p| live.predictions.push(p))
            .expect("predictions");
        commands.drain(|c| live.commands.push(c)).expect("commands");
        states.drain(|s| robot.push(s)).expect("states");
        health
            .drain(|h| {
                if h.state == HealthState::Ready as u8 {
                    ready.insert(h.service);
                }
                if h.service == ServiceKind::Tracker as u8 {
                    tracker_dropped = tracker_dropped.max(h.dropped);
                }
            })
            .expect("health");
    };
    let start = Instant::now();
    while ready.len() < 4 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "services not ready: {ready:?}\n{}",
            sb.log("tracker", "err")
        );
        drain(&mut live, &mut robot, &mut ready);
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut cmd = sb.evcatch();
    cmd.args(["service", "camera", "--config"]).arg(&cfg);
    children.insert("camera", sb.spawn_logged(cmd, "camera"));
    // Until every sample the offline chain computed has arrived live (the end of the
    // recording) and the robot's clock has passed the last planned arrival (the gripper has
    // settled), then a moment for anything the live run computes beyond.
    let start = Instant::now();
    let mut complete_at: Option<Instant> = None;
    while complete_at.is_none_or(|t| t.elapsed() < Duration::from_millis(500))
        && start.elapsed() < Duration::from_secs(60)
    {
        drain(&mut live, &mut robot, &mut ready);
        let last_arrival = live.commands.iter().map(|c| c.arrival_time_us).max();
        let settled = robot
            .last()
            .zip(last_arrival)
            .is_some_and(|(s, t)| s.stamp.data_time_us > t + 50_000);
        if complete_at.is_none()
            && live.track.len() >= offline.track.len()
            && live.predictions.len() >= offline.predictions.len()
            && live.commands.len() >= offline.commands.len()
            && settled
        {
            complete_at = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    for name in ["camera", "tracker", "predictor", "planner", "franka"] {
        sb.signal(children[name], libc::SIGTERM);
        let status = sb.wait_logged(children[name], Duration::from_secs(20));
        assert!(
            status.success(),
            "{name}: {status:?}\n{}",
            sb.log(name, "err")
        );
    }
    drop((track, predictions, commands, states, health));
    drop(ipc);
    assert_eq!(
        tracker_dropped, 0,
        "the live tracker lost event batches (machine too loaded for real time): a different input"
    );

    compare_track(&live.track, &offline.track);
    compare_predictions(&live.predictions, &offline.predictions);
    let file = ConfigFile::load(&cfg).expect("config");
    let planner_cfg: PlannerConfig = file.section("planner").expect("[planner]");
    let setup: evcatch_geometry::SetupConfig = file.section("setup").expect("[setup]");
    let (planner, _) =
        evcatch_planner::shell::planner_for(&file, &planner_cfg, &setup).expect("the planner");
    compare_commands(
        &live.commands,
        &offline.commands,
        &robot,
        &live.predictions,
        &planner,
    );
    eprintln!(
        "live = offline: {} track samples, {} predictions, {} commands",
        live.track.len(),
        live.predictions.len(),
        live.commands.len()
    );
    sb.finish();
}
