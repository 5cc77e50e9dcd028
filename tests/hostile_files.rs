//! The third hostile sweep: special files where a file is read (a FIFO with no writer blocked
//! `open` for ever; /dev/zero was read until memory ran out), flags with no upper bound that
//! panicked, aborted or ran for ever, iceoryx2 roots that cannot be a folder, and `setup`
//! inputs that fitted one lab over two cameras or one recording twice. Each row must end with
//! its code and one `evcatch: error:` line within the harness's timeout.

use crate::harness::Sandbox;
use crate::harness::cases::{case, run_cases};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.to_str().expect("utf-8 path")).expect("no NUL");
    // SAFETY: mkfifo on a NUL-terminated path in the sandbox.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
}

#[test]
fn special_files_unbounded_flags_and_impossible_roots_end_with_one_line() {
    let mut sb = Sandbox::new("");
    let dir = sb.dir.clone();
    let d = |name: &str| dir.join(name).display().to_string();
    mkfifo(&sb.dir.join("fifo"));
    let track = "trajectory,t_us,x_px,y_px\n1,0,10,20\n1,5000,20,22\n1,10000,30,25\n";
    sb.write("t.csv", track);
    sb.write("afile", "x\n");
    sb.write(
        "three.txt",
        "0.000001 5 5 1\n0.000002 6 6 0\n0.000003 7 7 1\n",
    );
    let base = std::fs::read_to_string(&sb.config).expect("sandbox config");
    let root = |name: &str, root: &str| {
        // The sandbox's own root line replaced (a second key would be a TOML error).
        let text: String = base
            .lines()
            .map(|l| {
                if l.starts_with("iceoryx2_root") {
                    format!("iceoryx2_root = \"{root}\"\n")
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        sb.write(name, &text).display().to_string()
    };
    let empty_root = root("empty-root.toml", "");
    let file_root = root("file-root.toml", &format!("{}/iox2", d("afile")));
    let named_fifo = sb
        .write(
            "fifo-model.toml",
            &format!("{base}[predictor]\nmodel = \"fifo\"\n"),
        )
        .display()
        .to_string();
    let models = sb.dir.join("models");
    std::fs::create_dir_all(&models).expect("models folder");
    let setup = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["setup", "--interception-x", "290", "--models"]
            .iter()
            .map(|s| s.to_string())
            .chain([models.display().to_string()])
            .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let fifo = d("fifo");
    let t = d("t.csv");
    let mut rows = vec![
        case("a FIFO as recording", &["info", &fifo], 1, "pipe or socket"),
        // Each dropped event was counted twice (the source's drops are in its report too).
        case(
            "a sensor too small for every event",
            &["track", &d("three.txt"), "--sensor", "2x2"],
            1,
            "all 3 events were dropped",
        ),
        case("a FIFO as config", &["config", &fifo], 2, "pipe or socket"),
        case(
            "/dev/zero as config",
            &["config", "/dev/zero"],
            2,
            "is a device",
        ),
        case(
            "a FIFO as model",
            &["predict", &t, "--model", &fifo],
            1,
            "pipe or socket",
        ),
        case(
            "a FIFO named as the config's model",
            &["config", &named_fifo],
            2,
            "pipe or socket",
        ),
        case(
            "a FIFO as calibration pairs",
            &["calibrate", &fifo],
            1,
            "pipe or socket",
        ),
        case(
            "/dev/urandom as track CSV",
            &["predict", "/dev/urandom", "--model", "physics"],
            1,
            "is a device",
        ),
        case(
            "an empty iceoryx2 root",
            &["config", &empty_root],
            2,
            "iceoryx2_root",
        ),
        case(
            "an iceoryx2 root under a file",
            &["config", &file_root],
            2,
            "is not a folder",
        ),
        case(
            "bench formats --throws 0 (for ever, to the simulator)",
            &[
                "bench",
                "formats",
                "--throws",
                "0",
                "--python",
                "/bin/false",
            ],
            2,
            "--throws",
        ),
        case(
            "bench lstm --hidden 100000",
            &[
                "bench",
                "lstm",
                "--hidden",
                "100000",
                "--python",
                "/bin/false",
            ],
            2,
            "--hidden",
        ),
        case(
            "bench ipc --iterations u64::MAX",
            &["bench", "ipc", "--iterations", "18446744073709551615"],
            2,
            "--iterations",
        ),
    ];
    let out = d("lab");
    for (what, extra, says) in [
        (
            "setup --threads 100000",
            vec!["--tracks", &t, "--threads", "100000", "--out", &out],
            "--threads",
        ),
        (
            "setup --epochs 1e9",
            vec!["--tracks", &t, "--epochs", "1000000000", "--out", &out],
            "--epochs",
        ),
        (
            "setup with one track file twice",
            vec!["--tracks", &t, &t, "--out", &out],
            "the same file",
        ),
        (
            "setup --out under a file",
            vec!["--tracks", &t, "--out", &format!("{t}/lab")],
            "is a file, not a folder",
        ),
    ] {
        rows.push(crate::harness::cases::Case {
            what,
            args: setup(&extra),
            code: 2,
            says,
        });
    }
    // Checked once the throws are read (their errors come first), before any fitting.
    let throws = sb
        .write(
            "throws.csv",
            &crate::setup::closed_form_tracks(16, 190.0, 170.0, 0.8, 0.1),
        )
        .display()
        .to_string();
    rows.push(case(
        "setup from a models folder that is not there",
        &[
            "setup",
            "--tracks",
            &throws,
            "--interception-x",
            "25",
            "--models",
            &d("no-models"),
            "--out",
            &out,
        ],
        2,
        "no such folder",
    ));
    // A bad `--calibration` is the file's error, not the config's `[planner] calibration`.
    let rec = sb.simulate("r.evt3", (1, 5), &[]).display().to_string();
    let bad_cal = sb.write("bad.calib.csv", "garbage\n").display().to_string();
    rows.push(case(
        "replay --calibration of a file that is no calibration",
        &["replay", &rec, "--calibration", &bad_cal],
        1,
        "bad.calib.csv: line 1: expected the header",
    ));
    // The fourth sweep: settings and counts that aborted, hung or answered for the wrong data.
    let one_throw = sb
        .write("one.toml", &format!("{base}[camera.sim]\nthrows = 1\n"))
        .display()
        .to_string();
    let hot = sb
        .write(
            "hot.toml",
            &format!("{base}[camera.sim.sensor]\nhot_pixels = 10000\nhot_pixel_rate_hz = 1e6\n"),
        )
        .display()
        .to_string();
    let events_model = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/events.safetensors")
        .display()
        .to_string();
    let ten_hz_model = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/events10hz.safetensors")
        .display()
        .to_string();
    let events_csv = sb
        .write(
            "events.csv",
            "trajectory,t_us,dt_us,x_px,y_px,y_f_px,t_f_us\n1,0,0,10,20,100,500000\n",
        )
        .display()
        .to_string();
    let camera_only = sb
        .write(
            "camera-only.toml",
            &format!("{base}[supervisor]\nservices = [\"camera\"]\n"),
        )
        .display()
        .to_string();
    rows.extend([
        case(
            "run --throws beyond the simulated camera's",
            &["run", "-c", &one_throw, "--throws", "3"],
            2,
            "draws only 1",
        ),
        // clap's own errors came over three to five lines.
        case(
            "a negative count",
            &["run", "--throws", "-1"],
            2,
            "unexpected argument '-1'",
        ),
        case(
            "an unknown service",
            &["service", "bogus"],
            2,
            "[possible values: camera",
        ),
        // Nothing judges a throw without the sim Franka's referee: it waited for ever.
        case(
            "run --throws with no referee",
            &["run", "-c", &camera_only, "--throws", "1"],
            2,
            "nothing in this deployment judges throws: no franka runs",
        ),
        case(
            "hot pixels beyond any sensor's bandwidth",
            &[
                "simulate",
                "-c",
                &hot,
                "--throws",
                "1",
                "--out",
                &d("hot.aedat4"),
            ],
            2,
            "hot_pixel_rate_hz",
        ),
        case(
            "a table far below the image",
            &[
                "simulate",
                "--table-row",
                "8000",
                "--throws",
                "1",
                "--out",
                &d("low.aedat4"),
            ],
            2,
            "table_row_px",
        ),
        case(
            "replay --sampling of another model's",
            &[
                "replay",
                &rec,
                "--sampling",
                "events10hz",
                "--model",
                &events_model,
            ],
            2,
            "trained for `events` samples",
        ),
        case(
            "accuracy of a 10 Hz model on an events CSV",
            &["accuracy", "--model", &ten_hz_model, "--", &events_csv],
            2,
            "holds `events` ones",
        ),
        case(
            "dataset --train u32::MAX",
            &[
                "dataset",
                "--out",
                &d("ds"),
                "--train",
                "4294967295",
                "--val",
                "1",
                "--test",
                "1",
            ],
            2,
            "--train",
        ),
        case(
            "eval --throws u32::MAX",
            &["eval", "--out", &d("ev"), "--throws", "4294967295"],
            2,
            "--throws",
        ),
        case(
            "eval with a field session twice",
            &["eval", "--out", &d("ev"), "--field-sessions", "08,08"],
            2,
            "names 08 twice",
        ),
    ]);
    let failures = run_cases(&mut sb, &rows, Duration::from_secs(60), |_, _| None);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    for never in ["hot.aedat4", "low.aedat4", "ds", "ev"] {
        assert!(!sb.dir.join(never).exists(), "{never} was written");
    }
    assert!(!sb.dir.join("lab").exists(), "setup wrote its folder");
    assert_eq!(
        std::fs::read_to_string(sb.dir.join("t.csv")).expect("read"),
        track
    );
    sb.finish();
}

/// A write past the shell's file-size limit (`ulimit -f`) used to kill the process with
/// SIGXFSZ, its temporary left behind; now the write fails, and the output rules clean up.
#[test]
fn a_write_past_the_file_size_limit_fails_and_leaves_no_temporary() {
    let mut sb = Sandbox::new("");
    let rec = sb.simulate("s.aedat4", (2, 3), &[]);
    let out = sb.dir.join("big.evt3");
    let mut sh = Command::new("sh");
    // 64 kB: far less than two throws of events.
    sh.arg("-c")
        .arg("ulimit -f 128; exec \"$0\" convert \"$1\" \"$2\"")
        .arg(env!("CARGO_BIN_EXE_evcatch"))
        .arg(&rec)
        .arg(&out);
    let done = sb.run(sh, Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
    let lines = done.stderr_lines();
    assert_eq!(lines.len(), 1, "{}", done.stderr);
    assert!(lines[0].starts_with("evcatch: error:"), "{}", done.stderr);
    let left: Vec<String> = std::fs::read_dir(&sb.dir)
        .expect("sandbox")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial") || n == "big.evt3")
        .collect();
    assert!(left.is_empty(), "left {left:?}");
    sb.finish();
}

/// A simulated camera asked for more than it can render (1000× real time) used to publish
/// without ever returning to its loop: no heartbeat, so the supervisor killed it as hung,
/// again and again, and the run still ended 0. It now yields every 20 ms and keeps up its
/// heartbeat, however far behind real time it falls.
#[test]
fn a_camera_behind_its_speed_keeps_its_heartbeat() {
    let mut sb = Sandbox::new("[camera]\nspeed = 1000.0\n");
    let mut run = sb.evcatch();
    run.args(["run", "--duration", "4", "-c"]).arg(&sb.config);
    let done = sb.run(run, Duration::from_secs(60));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(!done.stderr.contains("hung"), "{}", done.stderr);
    assert!(!done.stderr.contains("restarting in"), "{}", done.stderr);
    sb.finish();
}
