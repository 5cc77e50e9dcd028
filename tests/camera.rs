//! The camera service as a process: simulated and replayed events arrive over shared memory
//! exactly as the offline tools read them.

use crate::harness::Sandbox;
use ipc_schema::channels::TruthCh;
use std::time::{Duration, Instant};

/// Collects every event batch until `n_events` arrived or `timeout`; checks batch order.
fn collect_events(
    sb: &Sandbox,
    n_events: u64,
    timeout: Duration,
) -> (u64, u64, Vec<ipc_schema::Event>) {
    let ipc = sb.ipc("test-events");
    let inbox = ipc.events_inbox().expect("events inbox");
    let truth = ipc.inbox::<TruthCh>().expect("truth inbox");
    let start = Instant::now();
    let (mut events, mut truth_n, mut last_seq) = (vec![], 0u64, None::<u64>);
    let mut batches = 0u64;
    while (events.len() as u64) < n_events && start.elapsed() < timeout {
        while let Some(()) = inbox
            .receive_batch(|h, ev| {
                if let Some(l) = last_seq {
                    assert_eq!(h.sequence, l + 1, "batches arrive in order without gaps");
                }
                last_seq = Some(h.sequence);
                assert_eq!(h.count as usize, ev.len());
                assert!(h.width == 304 && h.height == 240);
                events.extend_from_slice(ev);
                batches += 1;
            })
            .expect("receive")
        {}
        truth_n += truth.drain(|_| {}).expect("truth");
        std::thread::sleep(Duration::from_millis(1));
    }
    (batches, truth_n, events)
}

#[test]
fn the_simulated_camera_publishes_ordered_batches_and_truth() {
    let mut sb =
        Sandbox::new("[camera]\nspeed = 4.0\n[camera.sim]\nthrows = 1\nfirst_throw_s = 0.1\n");
    let mut cmd = sb.evcatch();
    cmd.args(["service", "camera", "--config"]).arg(&sb.config);
    let cam = sb.spawn(cmd);
    let (batches, truth, events) = collect_events(&sb, 20_000, Duration::from_secs(30));
    sb.signal(cam, libc::SIGTERM);
    let done = sb.wait(cam, Duration::from_secs(10));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        events.len() >= 20_000,
        "{} events in {batches} batches",
        events.len()
    );
    assert!(truth > 100, "truth samples: {truth}");
    assert!(
        events.windows(2).all(|w| w[0].t_us <= w[1].t_us),
        "time-ordered across batches"
    );
    assert!(events.iter().all(|e| e.x < 304 && e.y < 240));
    sb.finish();
}

/// Replays `rec` through a camera service at `speed`, subscribing before it starts or, with
/// `late`, that long after; collects events until `n` arrived (or 60 s) and stops the camera.
/// A recording in the sandbox is named relative to the config's folder, and the camera runs
/// in `/` (as under systemd): the path must resolve against the config, not the working
/// directory. Returns the events and the camera's stderr.
fn replay_through_camera(
    sb: &mut Sandbox,
    rec: &std::path::Path,
    speed: f64,
    late: Option<Duration>,
    n: usize,
) -> (Vec<ipc_schema::Event>, String) {
    let base = std::fs::read_to_string(&sb.config).expect("config");
    let cfg = sb.write(
        "replay.toml",
        &format!("{base}[camera]\nsource = \"replay\"\nspeed = {speed:?}\n[camera.replay]\nfile = \"{}\"\nsensor = [304, 240]\n", rec.strip_prefix(&sb.dir).unwrap_or(rec).display()),
    );
    let mut cmd = sb.evcatch();
    cmd.args(["service", "camera", "--config"])
        .arg(&cfg)
        .current_dir("/");
    let early = late.is_none().then(|| {
        let ipc = sb.ipc("test-replay");
        let inbox = ipc.events_inbox().expect("inbox");
        (ipc, inbox)
    });
    let cam = sb.spawn(cmd);
    if let Some(d) = late {
        std::thread::sleep(d);
    }
    let (ipc, inbox) = early.unwrap_or_else(|| {
        let ipc = sb.ipc("test-replay");
        let inbox = ipc.events_inbox().expect("inbox");
        (ipc, inbox)
    });
    let mut got = vec![];
    let start = Instant::now();
    while got.len() < n && start.elapsed() < Duration::from_secs(60) {
        while let Some(()) = inbox
            .receive_batch(|_, ev| got.extend_from_slice(ev))
            .expect("rx")
        {}
        std::thread::sleep(Duration::from_millis(1));
    }
    sb.signal(cam, libc::SIGTERM);
    let done = sb.wait(cam, Duration::from_secs(10));
    assert!(done.status.success(), "{}", done.stderr);
    drop(inbox);
    drop(ipc);
    (got, done.stderr)
}

#[test]
fn a_replayed_recording_arrives_event_for_event() {
    let mut sb = Sandbox::new("");
    let rec = sb.simulate("rec.txt", (1, 5), &[]);
    let text = std::fs::read_to_string(&rec).expect("recording");
    let expected: Vec<(i64, u16, u16, u8)> = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let t: f64 = f[0].parse().expect("t");
            (
                (t * 1e6).round() as i64,
                f[1].parse().expect("x"),
                f[2].parse().expect("y"),
                f[3].parse().expect("p"),
            )
        })
        .collect();
    let (events, _) = replay_through_camera(&mut sb, &rec, 5.0, None, expected.len());
    let got: Vec<(i64, u16, u16, u8)> = events
        .iter()
        .map(|e| (e.t_us, e.x, e.y, e.polarity))
        .collect();
    assert_eq!(got.len(), expected.len());
    assert!(got == expected, "the live stream equals the file");
    sb.finish();
}

/// A recording with a 27-hour time jump replayed at the recorded pace: the jump is a gap the
/// camera skips, so the events after it arrive in seconds, not a day later.
#[test]
fn a_time_jump_in_a_paced_replay_is_skipped_not_waited_for() {
    let mut sb = Sandbox::new("");
    let rec = sb.write(
        "jump.txt",
        "0.000001 10 10 1\n0.000002 11 10 1\n100000.0 12 10 1\n100000.000001 13 10 0\n",
    );
    let (events, stderr) = replay_through_camera(&mut sb, &rec, 1.0, None, 4);
    let got: Vec<(i64, u16)> = events.iter().map(|e| (e.t_us, e.x)).collect();
    assert_eq!(
        got,
        vec![
            (1, 10),
            (2, 11),
            (100_000_000_000, 12),
            (100_000_000_001, 13)
        ],
        "every event, the ones after the jump included: {stderr}"
    );
    assert!(stderr.contains("time jump"), "the skip is logged: {stderr}");
    sb.finish();
}

/// A first camera starts its clock when its first subscriber is there: a tracker that comes up
/// a second after the camera still gets the recording from its first event.
#[test]
fn a_replay_waits_for_its_first_subscriber() {
    let mut sb = Sandbox::new("");
    let rec = sb.write(
        "early.txt",
        "0.000001 10 10 1\n0.000002 11 10 1\n0.2 12 10 1\n0.4 13 10 0\n",
    );
    let (events, _) =
        replay_through_camera(&mut sb, &rec, 1.0, Some(Duration::from_millis(1500)), 4);
    let got: Vec<u16> = events.iter().map(|e| e.x).collect();
    assert_eq!(got, vec![10, 11, 12, 13], "every event from the first on");
    sb.finish();
}
