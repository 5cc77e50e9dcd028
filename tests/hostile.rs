//! The hostile-input sweep of issue 17, one table row per case: a time jump in a recording, an
//! output that is a device, a symlink, an input or another output, config files that name
//! missing or broken files, options that used to panic or abort, a signal mid-write, CSVs that
//! used to be read silently wrong, values outside the sensor, and a second `run`. Each row says
//! which exit code (0, 1 or 2) it must give; a failure is one `evcatch: error:` line, and no
//! temporary is ever left behind.

use crate::harness::Sandbox;
use crate::harness::cases::{case, run_cases};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// ECD text with one event ~3 years after the others (the flipped-byte case).
const TIME_JUMP: &str = "0.000001 10 10 1\n0.000002 11 10 1\n100000000.0 12 10 1\n";

/// The models shipped in the repository.
fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

/// Names in the sandbox folder that look like an output's temporary.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("sandbox dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect()
}

#[test]
fn hostile_inputs_get_the_documented_exit_code_and_one_line() {
    let mut sb = Sandbox::new("");
    let d = |name: &str| sb.dir.join(name).display().to_string();
    sb.write("jump.txt", TIME_JUMP);
    let small = "0.000001 10 10 1\n0.000500 11 10 1\n0.001000 12 11 0\n";
    sb.write("small.txt", small);
    sb.write(
        "interleaved.csv",
        "trajectory,t_us,x_px,y_px\n1,0,10,20\n2,5000,200,20\n1,10000,20,22\n2,15000,210,22\n1,20000,30,25\n",
    );
    sb.write("huge.csv", "trajectory,t_us,x_px,y_px\n1,0,1e30,20\n");
    sb.write(
        "big-ids.csv",
        "trajectory,t_us,x_px,y_px\n4294967295,0,10,20\n4294967295,5000,20,22\n",
    );
    let truth_head = "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps\n";
    sb.write(
        "dup.truth.csv",
        &format!("{truth_head}0,0,500,100,290,0.5,2\n0,0,500,100,290,0.5,2\n"),
    );
    sb.write(
        "early.truth.csv",
        &format!("{truth_head}0,2000000,500,100,290,0.5,2\n"),
    );
    sb.write(
        "far.calib.csv",
        "pixel_y,robot_z_m\n100,0.5\n5000,0.2\n150,0.4\n",
    );
    let truncated = std::fs::read(model("events.safetensors")).expect("a shipped model");
    std::fs::write(
        sb.dir.join("trunc.safetensors"),
        &truncated[..truncated.len() / 3],
    )
    .expect("write");
    let cfg = |name: &str, body: &str| {
        let text = std::fs::read_to_string(&sb.config).expect("sandbox config");
        sb.write(name, &format!("{text}{body}\n"))
            .display()
            .to_string()
    };
    let no_model = cfg(
        "no_model.toml",
        "[predictor]\nmodel = \"missing.safetensors\"\n",
    );
    let trunc_model = cfg("trunc.toml", "[predictor]\nmodel = \"trunc.safetensors\"\n");
    let no_cal = cfg("no_cal.toml", "[planner]\ncalibration = \"missing.csv\"\n");
    let no_iox = cfg_dep(
        &sb,
        "no_iox.toml",
        "iceoryx2_config = \"missing-iceoryx2.toml\"",
    );
    let column = cfg("column.toml", "[setup]\ninterception_x_px = 5000.0\n");
    let bad_planner = sb
        .write("planner.toml", "[planner]\nstrategy = \"sideways\"\n")
        .display()
        .to_string();
    let e33 = model("events33hz.safetensors").display().to_string();
    let events_track = cfg("events.toml", "[tracker]\nsampling = \"events\"\n");
    let config = sb.config.display().to_string();

    let cases = vec![
        // 1. A time jump is a gap: these finish at once.
        case(
            "convert a time jump",
            &[
                "convert",
                &d("jump.txt"),
                &d("jump-out.txt"),
                "--sensor",
                "304x240",
            ],
            0,
            "",
        ),
        case(
            "track a time jump",
            &[
                "track",
                &d("jump.txt"),
                "--sensor",
                "304x240",
                "-o",
                &d("jump.csv"),
            ],
            0,
            "",
        ),
        case(
            "info on a time jump",
            &["info", &d("jump.txt"), "--sensor", "304x240"],
            0,
            "",
        ),
        case(
            "replay a time jump",
            &[
                "replay",
                &d("jump.txt"),
                "--sensor",
                "304x240",
                "--model",
                "physics",
            ],
            0,
            "",
        ),
        // 2. Outputs: devices written, inputs and doubled outputs refused.
        case(
            "-o /dev/null",
            &[
                "track",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "-o",
                "/dev/null",
            ],
            0,
            "",
        ),
        case(
            "convert -o /dev/null --format",
            &[
                "convert",
                &d("small.txt"),
                "/dev/null",
                "--sensor",
                "304x240",
                "--format",
                "evt3",
            ],
            0,
            "",
        ),
        case(
            "simulate --out /dev/null without a format",
            &["simulate", "--throws", "1", "--out", "/dev/null"],
            2,
            "--format",
        ),
        case(
            "track REC -o REC",
            &[
                "track",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "-o",
                &d("small.txt"),
            ],
            2,
            "is the input",
        ),
        case(
            "--out X --truth X",
            &[
                "simulate",
                "--throws",
                "1",
                "--out",
                &d("x.txt"),
                "--truth",
                &d("x.txt"),
            ],
            2,
            "two different outputs",
        ),
        case(
            "convert onto itself",
            &[
                "convert",
                &d("small.txt"),
                &d("small.txt"),
                "--sensor",
                "304x240",
            ],
            2,
            "is the input",
        ),
        // 3. Every file a config names is checked, before anything runs.
        case(
            "config: missing model",
            &["config", &no_model],
            2,
            "missing.safetensors",
        ),
        case(
            "config: truncated model",
            &["config", &trunc_model],
            2,
            "trunc.safetensors",
        ),
        case(
            "config: missing calibration",
            &["config", &no_cal],
            2,
            "missing.csv",
        ),
        case(
            "config: missing iceoryx2 config",
            &["config", &no_iox],
            2,
            "iceoryx2_config",
        ),
        case(
            "run: missing model",
            &["run", "-c", &no_model, "--duration", "1"],
            2,
            "missing.safetensors",
        ),
        // 4. No panic, no abort.
        case(
            "probe echo --timeout=-1",
            &["probe", "echo", "track", "--timeout=-1", "-c", &config],
            2,
            "--timeout",
        ),
        case(
            "probe echo --timeout=NaN",
            &["probe", "echo", "track", "--timeout=NaN", "-c", &config],
            2,
            "--timeout",
        ),
        case(
            "probe echo --timeout=1e300",
            &["probe", "echo", "track", "--timeout=1e300", "-c", &config],
            2,
            "--timeout",
        ),
        case(
            "probe pub --wait NaN",
            &["probe", "pub", "track", "--wait", "NaN", "-c", &config],
            2,
            "--wait",
        ),
        case(
            "probe pub --wait -3",
            &["probe", "pub", "track", "--wait=-3", "-c", &config],
            2,
            "--wait",
        ),
        case(
            "probe pub --keep-alive NaN",
            &[
                "probe",
                "pub",
                "track",
                "--keep-alive",
                "NaN",
                "-c",
                &config,
            ],
            2,
            "--keep-alive",
        ),
        case(
            "run --duration 1e300",
            &["run", "-c", &config, "--duration", "1e300"],
            2,
            "--duration",
        ),
        case(
            "predict --gamma-n 2^32",
            &[
                "predict",
                "--model",
                "physics",
                &d("interleaved.csv"),
                "--gamma-n",
                "4294967296",
            ],
            2,
            "--gamma-n",
        ),
        case(
            "predict --gamma-n 0",
            &[
                "predict",
                "--model",
                "physics",
                &d("interleaved.csv"),
                "--gamma-n",
                "0",
            ],
            2,
            "--gamma-n",
        ),
        // 6. Silently wrong answers are errors now.
        case(
            "truth with a duplicated row",
            &[
                "replay",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "--model",
                "physics",
                "--truth",
                &d("dup.truth.csv"),
            ],
            1,
            "already on line",
        ),
        case(
            "truth crossing before its start",
            &[
                "replay",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "--model",
                "physics",
                "--truth",
                &d("early.truth.csv"),
            ],
            1,
            "before its start",
        ),
        // 7. Out of range.
        case(
            "track point at 1e30 px",
            &["predict", "--model", "physics", &d("huge.csv")],
            1,
            "line 2",
        ),
        case(
            "--interception-x 5000 on 304 px",
            &[
                "replay",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "--model",
                "physics",
                "--interception-x",
                "5000",
            ],
            2,
            "outside",
        ),
        case(
            "calibration pair at pixel 5000",
            &["calibrate", &d("far.calib.csv")],
            1,
            "5000",
        ),
        case(
            "interception column outside the simulated sensor",
            &["config", &column],
            2,
            "interception_x_px",
        ),
        case(
            "swap to a 33 Hz model on an events track",
            &["swap", "predictor", "--model", &e33, "-c", &events_track],
            2,
            "events33hz",
        ),
        // 8. Clear errors.
        case(
            "finetune --val-every 1",
            &[
                "finetune",
                "--model",
                &e33,
                "--tracks",
                &d("interleaved.csv"),
                "--val-every",
                "1",
                "-o",
                &d("ft.safetensors"),
            ],
            2,
            "--val-every",
        ),
        case(
            "finetune --val-recordings 1 of one input",
            &[
                "finetune",
                "--model",
                &e33,
                "--tracks",
                &d("interleaved.csv"),
                "--val-recordings",
                "1",
                "-o",
                &d("ft.safetensors"),
            ],
            2,
            "--val-recordings",
        ),
        case(
            "finetune on two track files, one with an id past the per-file offset",
            &[
                "finetune",
                "--model",
                &e33,
                "--tracks",
                &d("interleaved.csv"),
                &d("big-ids.csv"),
                "-o",
                &d("ft.safetensors"),
            ],
            2,
            "below 10000",
        ),
        case(
            "accuracy of a 33 Hz model on 10 Hz tracks",
            &[
                "accuracy",
                &d("interleaved.csv"),
                "--model",
                &e33,
                "--sampling",
                "events10hz",
            ],
            2,
            "answers only its own sampling",
        ),
        case(
            "finetune --threads 0",
            &[
                "finetune",
                "--model",
                &e33,
                "--tracks",
                &d("interleaved.csv"),
                "--threads",
                "0",
                "-o",
                &d("ft.safetensors"),
            ],
            2,
            "--threads",
        ),
        case(
            "convert to a live stream address",
            &[
                "convert",
                &d("small.txt"),
                "tcp://127.0.0.1:9",
                "--sensor",
                "304x240",
            ],
            2,
            "read, not written",
        ),
        case(
            "convert to .mp4",
            &[
                "convert",
                &d("small.txt"),
                &d("y.mp4"),
                "--sensor",
                "304x240",
            ],
            2,
            "extension",
        ),
        case(
            "dataset of no throws",
            &[
                "dataset",
                "--out",
                &d("ds"),
                "--train",
                "0",
                "--val",
                "0",
                "--test",
                "0",
            ],
            2,
            "nothing to make",
        ),
        case(
            "setup -c with a bad [planner]",
            &[
                "setup",
                &d("small.txt"),
                "--sensor",
                "304x240",
                "--interception-x",
                "290",
                "--out",
                &d("lab"),
                "-c",
                &bad_planner,
            ],
            2,
            "planner",
        ),
        case(
            "simulate -c with a bad [planner]",
            &[
                "simulate",
                "--throws",
                "1",
                "--out",
                &d("s.txt"),
                "-c",
                &bad_planner,
            ],
            2,
            "planner",
        ),
    ];
    let failures = run_cases(&mut sb, &cases, Duration::from_secs(30), |sb, c| {
        let left = temporaries(&sb.dir);
        (!left.is_empty()).then(|| format!("{}: left {left:?}", c.what))
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // What the successful rows wrote.
    let null = std::fs::metadata("/dev/null").expect("exists");
    assert!(std::os::unix::fs::FileTypeExt::is_char_device(
        &null.file_type()
    ));
    assert_eq!(
        std::fs::read_to_string(sb.dir.join("small.txt")).expect("read"),
        small,
        "the recording was overwritten"
    );
    assert!(
        std::fs::read_to_string(sb.dir.join("jump-out.txt"))
            .expect("converted")
            .lines()
            .count()
            >= 3
    );
    for never in ["x.txt", "s.txt", "ft.safetensors", "lab", "ds"] {
        assert!(!sb.dir.join(never).exists(), "{never} was written");
    }
    sb.finish();
}

/// A config with the sandbox's `[deployment]` plus `line` in it.
fn cfg_dep(sb: &Sandbox, name: &str, line: &str) -> String {
    let text = std::fs::read_to_string(&sb.config).expect("sandbox config");
    let text = text.replacen("[deployment]\n", &format!("[deployment]\n{line}\n"), 1);
    sb.write(name, &text).display().to_string()
}

#[test]
fn outputs_follow_symlinks_keep_hard_links_and_report_a_full_device() {
    let mut sb = Sandbox::new("");
    let rec = sb.write("r.txt", "0.000001 10 10 1\n0.000500 11 10 1\n");
    let real = sb.write("real.csv", "old\n");
    let link = sb.dir.join("link.csv");
    std::os::unix::fs::symlink(&real, &link).expect("symlink");
    let mut c = sb.evcatch();
    c.arg("track")
        .arg(&rec)
        .args(["--sensor", "304x240", "-o"])
        .arg(&link);
    assert!(sb.run(c, Duration::from_secs(30)).status.success());
    assert!(
        std::fs::symlink_metadata(&link)
            .expect("exists")
            .file_type()
            .is_symlink()
    );
    assert!(
        std::fs::read_to_string(&real)
            .expect("read")
            .starts_with("trajectory,")
    );
    let hard = sb.dir.join("hard.csv");
    std::fs::hard_link(&real, &hard).expect("hard link");
    std::fs::write(&real, "old\n").expect("reset");
    let mut c = sb.evcatch();
    c.arg("track")
        .arg(&rec)
        .args(["--sensor", "304x240", "-o"])
        .arg(&hard);
    assert!(sb.run(c, Duration::from_secs(30)).status.success());
    assert!(
        std::fs::read_to_string(&real)
            .expect("read")
            .starts_with("trajectory,")
    );
    if Path::new("/dev/full").exists() {
        let mut c = sb.evcatch();
        c.arg("track")
            .arg(&rec)
            .args(["--sensor", "304x240", "-o", "/dev/full"]);
        let done = sb.run(c, Duration::from_secs(30));
        assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
    }
    // Replay's sample dump and a trained model follow a link to a device and write it: the
    // link is never replaced by a file (as root, a rename onto /dev/full replaced the device).
    let sim = sb.simulate("sim.evt3", (3, 4), &[]);
    if Path::new("/dev/full").exists() {
        let full = sb.dir.join("full.jsonl");
        std::os::unix::fs::symlink("/dev/full", &full).expect("symlink");
        let mut c = sb.evcatch();
        c.arg("replay").arg(&sim).arg("--dump-samples").arg(&full);
        let done = sb.run(c, Duration::from_secs(60));
        assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
        assert!(done.stderr.contains("No space left"), "{}", done.stderr);
        assert!(std::fs::symlink_metadata(&full).expect("link").is_symlink());
    }
    let null = sb.dir.join("null.safetensors");
    std::os::unix::fs::symlink("/dev/null", &null).expect("symlink");
    let mut c = sb.evcatch();
    c.args(["finetune", "--epochs", "1", "--val-every", "2", "--model"])
        .arg(model("events10hz-pi.safetensors"))
        .arg("--out")
        .arg(&null)
        .arg(&sim);
    let done = sb.run(c, Duration::from_secs(120));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(std::fs::symlink_metadata(&null).expect("link").is_symlink());
    assert!(
        !sb.dir.join("null.loss.csv").exists(),
        "no curve beside a device"
    );
    assert!(temporaries(&sb.dir).is_empty());
    sb.finish();
}

#[test]
fn a_signal_during_a_long_write_leaves_no_temporary() {
    let mut sb = Sandbox::new("");
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let mut c = sb.evcatch();
        c.args(["simulate", "--throws", "100000", "--out"])
            .arg(sb.dir.join("long.evt3"));
        let i = sb.spawn(c);
        // Wait until the temporary exists, so the signal lands mid-write.
        let start = std::time::Instant::now();
        while temporaries(&sb.dir).is_empty() && start.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(
            !temporaries(&sb.dir).is_empty(),
            "simulate never started writing"
        );
        sb.signal(i, signal);
        let done = sb.wait(i, Duration::from_secs(20));
        assert!(
            !done.status.success(),
            "interrupted simulate reported success"
        );
        assert!(
            temporaries(&sb.dir).is_empty(),
            "left {:?}",
            temporaries(&sb.dir)
        );
        assert!(!sb.dir.join("long.evt3").exists());
    }
    sb.finish();
}

#[test]
fn a_second_run_of_an_instance_says_who_runs_it() {
    let mut sb = Sandbox::new("");
    let mut first = sb.evcatch();
    first
        .args(["run", "--duration", "30", "-c"])
        .arg(&sb.config);
    let i = sb.spawn(first);
    let pid = sb.pid(i);
    // The lock is taken before any service starts.
    let start = std::time::Instant::now();
    let locked = || {
        crate::harness::files_under(&sb.dir.join("iox2"))
            .iter()
            .any(|p| p.to_string_lossy().ends_with(".supervisor.lock"))
    };
    while !locked() && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut second = sb.evcatch();
    second
        .args(["run", "--duration", "5", "-c"])
        .arg(&sb.config);
    let done = sb.run(second, Duration::from_secs(30));
    let lines = done.stderr_lines();
    assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
    assert_eq!(
        lines,
        vec![format!(
            "evcatch: error: a deployment named {} is already running (pid {pid})",
            sb.instance
        )],
    );
    sb.signal(i, libc::SIGINT);
    let first = sb.wait(i, Duration::from_secs(30));
    assert!(first.status.success(), "{}", first.stderr);
    sb.finish();
}

#[test]
fn clean_removes_the_lock_a_killed_supervisor_left() {
    let mut sb = Sandbox::new("");
    let root = sb.dir.join("iox2");
    std::fs::create_dir_all(&root).expect("root");
    // What a SIGKILLed `evcatch run` leaves: its lock file, held by nobody.
    let lock = root.join(format!("{}{}.supervisor.lock", sb.prefix, sb.instance));
    std::fs::write(&lock, "4242\n").expect("stale lock");
    let mut clean = sb.evcatch();
    clean.args(["clean", "-c"]).arg(&sb.config);
    let done = sb.run(clean, Duration::from_secs(30));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        done.stdout.contains("stale supervisor lock removed"),
        "{}",
        done.stdout
    );
    assert!(!lock.exists());
    sb.finish();
}

#[test]
fn a_service_that_exits_with_a_config_error_stops_the_run_instead_of_looping() {
    let mut sb = Sandbox::new("");
    let script = sb.write(
        "bad-tracker.sh",
        "#!/bin/sh\necho 'evcatch-tracker: error: config broken' >&2\nexit 2\n",
    );
    std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755))
        .expect("chmod");
    let text = std::fs::read_to_string(&sb.config).expect("sandbox config");
    let config = sb.write(
        "exec.toml",
        &format!(
            "{text}[supervisor.exec]\ntracker = \"{}\"\n",
            script.display()
        ),
    );
    let mut run = sb.evcatch();
    run.args(["run", "--duration", "20", "-c"]).arg(&config);
    let done = sb.run(run, Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("not restarted"), "{}", done.stderr);
    assert!(!done.stderr.contains("restarting in"), "{}", done.stderr);
    sb.finish();
}
