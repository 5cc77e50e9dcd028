//! The second hostile sweep: outputs onto files a verb reads without naming them on the
//! command line (the config, what it names, files found beside a recording, a dataset
//! folder), settings `evcatch config` used to accept that then hung or panicked, and numbers
//! that overflowed. Each row must exit with its code and one `evcatch: error:` line, within
//! the harness's timeout, and every file it read must be unchanged afterwards.

use crate::harness::Sandbox;
use crate::harness::cases::{Case, case, run_cases};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The shipped model `name`.
fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

#[test]
fn outputs_never_replace_what_a_verb_reads_and_absurd_settings_end_cleanly() {
    let mut sb = Sandbox::new("");
    let d = |name: &str| sb.dir.join(name).display().to_string();
    let rec = "0.000001 10 10 1\n0.000500 11 10 1\n0.001000 12 11 0\n";
    sb.write("r.txt", rec);
    let truth = "throw,t_start_us,t_cross_us,y_cross_px,x_cross_px,duration_s,speed_mps\n\
                 0,0,500,100,290,0.5,2\n";
    sb.write("r.truth.csv", truth);
    let track = "trajectory,t_us,x_px,y_px\n1,0,10,20\n1,5000,20,22\n1,10000,30,25\n";
    sb.write("t.csv", track);
    sb.write(
        "late.csv",
        "trajectory,t_us,x_px,y_px\n1,9223372036854775000,10,20\n1,9223372036854775800,20,22\n",
    );
    std::fs::copy(
        shipped("events10hz.safetensors"),
        sb.dir.join("m.safetensors"),
    )
    .expect("copy a model");
    let base = std::fs::read_to_string(&sb.config).expect("sandbox config");
    let cfg = |name: &str, body: &str| {
        sb.write(name, &format!("{base}{body}\n"))
            .display()
            .to_string()
    };
    let plain = cfg("plain.toml", "");
    let names_model = cfg("named.toml", "[predictor]\nmodel = \"m.safetensors\"\n");
    let reach = cfg("reach.toml", "[franka.motion]\nheight_max_m = 1e17\n");
    let crawl = cfg("crawl.toml", "[franka.motion]\nmax_velocity_mps = 1e-9\n");
    let never = cfg(
        "never.toml",
        "[camera.sim.distribution]\nduration_s = [0.0, 0.0]\n",
    );
    // An iceoryx2 config that is not UTF-8 text (iceoryx2 would parse it unchecked).
    std::fs::write(
        sb.dir.join("binary-iox.toml"),
        b"[global]\r\xff\xfe\x00prefix",
    )
    .expect("write");
    let text = base.replacen(
        "[deployment]\n",
        "[deployment]\niceoryx2_config = \"binary-iox.toml\"\n",
        1,
    );
    let binary_iox = sb.write("binary.toml", &text).display().to_string();
    let ds = sb.dir.join("ds");
    for split in ["train", "val"] {
        std::fs::create_dir_all(ds.join(split)).expect("dataset folder");
    }
    let labelled = "trajectory,t_us,dt_us,x_px,y_px,y_f_px,t_f_us\n";
    let ds_train = ds.join("train/events10hz.csv");
    std::fs::write(&ds_train, labelled).expect("write");
    let ds_arg = ds.display().to_string();
    let ds_train_arg = ds_train.display().to_string();

    let replay = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["replay", &d("r.txt"), "--sensor", "304x240"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let rows = vec![
        Case {
            what: "replay --dump-samples onto the truth found beside the recording",
            args: replay(&["--model", "physics", "--dump-samples", &d("r.truth.csv")]),
            code: 2,
            says: "is the input",
        },
        Case {
            what: "replay --dump-samples onto its --model",
            args: replay(&[
                "--model",
                &d("m.safetensors"),
                "--dump-samples",
                &d("m.safetensors"),
            ]),
            code: 2,
            says: "is the input",
        },
        Case {
            what: "replay --dump-samples onto its -c config",
            args: replay(&["-c", &plain, "--dump-samples", &plain]),
            code: 2,
            says: "is the input",
        },
        case(
            "predict -o onto the model its config names",
            &[
                "predict",
                "-c",
                &names_model,
                &d("t.csv"),
                "-o",
                &d("m.safetensors"),
            ],
            2,
            "is the input",
        ),
        case(
            "predict -o onto its config",
            &[
                "predict",
                "--model",
                "physics",
                "-c",
                &plain,
                &d("t.csv"),
                "-o",
                &plain,
            ],
            2,
            "is the input",
        ),
        case(
            "train -o into its dataset",
            &[
                "train",
                "--data",
                &ds_arg,
                "--sampling",
                "events10hz",
                "--epochs",
                "1",
                "--hidden",
                "4",
                "-o",
                &ds_train_arg,
            ],
            2,
            "inside the input folder",
        ),
        case(
            "train -o into a missing folder fails before training",
            &[
                "train",
                "--data",
                &ds_arg,
                "--sampling",
                "events10hz",
                "-o",
                &d("missing/m.safetensors"),
            ],
            2,
            "does not exist",
        ),
        case(
            "train --hidden 0",
            &[
                "train",
                "--data",
                &ds_arg,
                "--sampling",
                "events10hz",
                "--hidden",
                "0",
                "-o",
                &d("h.safetensors"),
            ],
            2,
            "--hidden",
        ),
        case(
            "dataset --threads 100000",
            &[
                "dataset",
                "--out",
                &d("dset"),
                "--train",
                "1",
                "--val",
                "1",
                "--test",
                "1",
                "--threads",
                "100000",
            ],
            2,
            "--threads",
        ),
        case(
            "dataset --out a folder that is no dataset",
            &[
                "dataset", "--out", &ds_arg, "--train", "1", "--val", "1", "--test", "1",
            ],
            2,
            "holds no dataset",
        ),
        case(
            "config: a line 1e17 m high",
            &["config", &reach],
            2,
            "height_max_m",
        ),
        case(
            "config: an arm at 1 nm/s",
            &["config", &crawl],
            2,
            "max_velocity_mps",
        ),
        case(
            "simulate a distribution that accepts no throw",
            &[
                "simulate",
                "-c",
                &never,
                "--throws",
                "1",
                "--out",
                &d("s.txt"),
            ],
            1,
            "no throw satisfies",
        ),
        case(
            "config: a binary iceoryx2 config",
            &["config", &binary_iox],
            2,
            "not UTF-8",
        ),
        case(
            "accuracy on a header-only dataset CSV",
            &["accuracy", &ds_train_arg, "--model", "physics"],
            1,
            "no labelled trajectories",
        ),
        case(
            "predict a track at i64::MAX µs",
            &["predict", "--model", &d("m.safetensors"), &d("late.csv")],
            1,
            "line 2",
        ),
    ];
    let failures = run_cases(&mut sb, &rows, Duration::from_secs(60), |_, _| None);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // Every file a row read is as it was.
    let read = |p: &Path| std::fs::read(p).expect("still there");
    assert_eq!(read(&sb.dir.join("r.truth.csv")), truth.as_bytes());
    assert_eq!(read(&sb.dir.join("t.csv")), track.as_bytes());
    assert_eq!(read(&ds_train), labelled.as_bytes());
    assert_eq!(
        read(&sb.dir.join("m.safetensors")),
        read(&shipped("events10hz.safetensors"))
    );
    assert_eq!(read(Path::new(&plain)), format!("{base}\n").as_bytes());
    for never in ["s.txt", "h.safetensors", "dset", "missing"] {
        assert!(!sb.dir.join(never).exists(), "{never} was written");
    }
    sb.finish();
}

/// A simulated camera whose distribution admits no throw fails the same way every time: the
/// run stops with 2 and the camera's one line, instead of restarting it for ever.
#[test]
fn a_camera_that_can_draw_no_throw_stops_the_run_as_a_config_error() {
    let mut sb = Sandbox::new("");
    let text = std::fs::read_to_string(&sb.config).expect("sandbox config");
    let config = sb.write(
        "never.toml",
        &format!("{text}[camera.sim.distribution]\nduration_s = [0.0, 0.0]\n"),
    );
    let mut run = sb.evcatch();
    run.args(["run", "--duration", "20", "-c"]).arg(&config);
    let done = sb.run(run, Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(2), "{}", done.stderr);
    assert!(
        done.stderr.contains("no throw satisfies"),
        "{}",
        done.stderr
    );
    assert!(!done.stderr.contains("restarting in"), "{}", done.stderr);
    sb.finish();
}
