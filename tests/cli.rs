//! Every verb answers `--help`, and bad input to the offline verbs is one line and a
//! non-zero exit, never a panic or a half-written file.

use crate::harness::Sandbox;
use std::time::Duration;

const VERBS: &[&[&str]] = &[
    &["run"],
    &["service"],
    &["probe", "list"],
    &["probe", "echo"],
    &["probe", "pub"],
    &["schema"],
    &["config"],
    &["clean"],
    &["info"],
    &["convert"],
    &["simulate"],
    &["track"],
    &["dataset"],
    &["train"],
    &["finetune"],
    &["predict"],
    &["accuracy"],
    &["bench", "ipc"],
    &["bench", "formats"],
    &["bench", "tracker"],
    &["bench", "lstm"],
    &["bench", "chaos"],
    &["bench", "pipeline"],
    &["bench", "all"],
    &["eval"],
    &["replay"],
    &["calibrate"],
    &["posture"],
    &["ctl", "status"],
    &["ctl", "restart"],
    &["ctl", "stop"],
    &["swap"],
    &["probe", "hz"],
    &["probe", "bw"],
    &["probe", "record"],
    &["probe", "play"],
];

#[test]
fn every_verb_has_help() {
    let mut sb = Sandbox::new("");
    for v in VERBS {
        let mut c = sb.evcatch();
        c.args(*v).arg("--help");
        let done = sb.run(c, Duration::from_secs(20));
        assert!(done.status.success(), "{v:?} --help: {}", done.stderr);
        assert!(done.stdout.contains("Usage:"), "{v:?}: {}", done.stdout);
    }
    sb.finish();
}

#[test]
fn bad_files_give_one_line_and_leave_no_partial_output() {
    let mut sb = Sandbox::new("");
    let junk = sb.write("junk.raw", "% evt 3.0\n% end\n\u{1}\u{2}\u{3}");
    let garbage = sb.write("garbage.bin", "not a recording at all\n");
    let bad_model = sb.write("bad.safetensors", "{}");
    let track = sb.write("t.csv", "trajectory,t_us,x_px,y_px\n1,0,1,2\n1,-5,nan,3\n");
    let bad_pairs = sb.write("pairs.csv", "pixel_y,robot_z_m\n100,0.5\n120,NaN\n");
    let out = sb.dir.join("out.txt");
    let cases: Vec<Vec<String>> = vec![
        vec!["info".into(), garbage.display().to_string()],
        vec![
            "convert".into(),
            junk.display().to_string(),
            out.display().to_string(),
        ],
        vec!["track".into(), garbage.display().to_string()],
        vec![
            "predict".into(),
            "--model".into(),
            bad_model.display().to_string(),
            track.display().to_string(),
        ],
        vec![
            "predict".into(),
            "--model".into(),
            "physics".into(),
            track.display().to_string(),
        ],
        vec![
            "simulate".into(),
            "--throws".into(),
            "0".into(),
            "--out".into(),
            out.display().to_string(),
        ],
        vec![
            "replay".into(),
            garbage.display().to_string(),
            "--model".into(),
            "physics".into(),
        ],
        vec![
            "replay".into(),
            junk.display().to_string(),
            "--model".into(),
            "physics".into(),
            "--truth".into(),
            track.display().to_string(),
        ],
        vec![
            "replay".into(),
            junk.display().to_string(),
            "--strategy".into(),
            "later".into(),
        ],
        vec![
            "calibrate".into(),
            track.display().to_string(),
            "-o".into(),
            out.display().to_string(),
        ],
        vec![
            "calibrate".into(),
            bad_pairs.display().to_string(),
            "-o".into(),
            out.display().to_string(),
        ],
        vec![
            "swap".into(),
            "predictor".into(),
            "--model".into(),
            sb.dir.join("missing.safetensors").display().to_string(),
        ],
        vec!["ctl".into(), "restart".into(), "robot".into()],
        vec![
            "ctl".into(),
            "status".into(),
            "--config".into(),
            sb.config.display().to_string(),
        ],
    ];
    for args in &cases {
        let mut c = sb.evcatch();
        c.args(args);
        let done = sb.run(c, Duration::from_secs(30));
        assert!(!done.status.success(), "{args:?} should fail");
        let lines = done.stderr_lines();
        assert_eq!(lines.len(), 1, "{args:?}: one line, got:\n{}", done.stderr);
        assert!(
            lines[0].starts_with("evcatch: error:") && !done.stderr.contains("panicked"),
            "{args:?}: {}",
            done.stderr
        );
        assert!(!out.exists(), "{args:?} left {}", out.display());
        let partial: Vec<_> = std::fs::read_dir(&sb.dir)
            .expect("dir")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains("partial"))
            .collect();
        assert!(partial.is_empty(), "{args:?} left a partial file");
    }
    sb.finish();
}

#[test]
fn replay_of_a_simulated_recording_reports_every_throw_as_json() {
    let mut sb = Sandbox::new("");
    let rec = sb.dir.join("sim.evt3");
    let truth = sb.dir.join("sim.truth.csv");
    let pairs = sb.dir.join("sim.calib.csv");
    let mut sim = sb.evcatch();
    sim.args(["simulate", "--throws", "3", "--seed", "4", "--out"])
        .arg(&rec)
        .arg("--truth")
        .arg(&truth)
        .arg("--calibration")
        .arg(&pairs);
    assert!(sb.run(sim, Duration::from_secs(60)).status.success());
    let toml = sb.dir.join("calibration.toml");
    let mut cal = sb.evcatch();
    cal.arg("calibrate").arg(&pairs).arg("-o").arg(&toml);
    let done = sb.run(cal, Duration::from_secs(30));
    assert!(
        done.status.success() && done.stdout.contains("chosen"),
        "{}",
        done.stderr
    );
    for strategy in ["conv", "dec", "closed-loop"] {
        let mut r = sb.evcatch();
        r.arg("replay")
            .arg(&rec)
            .args([
                "--model",
                "physics",
                "--strategy",
                strategy,
                "--json",
                "--calibration",
            ])
            .arg(&toml);
        let done = sb.run(r, Duration::from_secs(60));
        assert!(done.status.success(), "{}", done.stderr);
        let lines = done.stdout_json();
        let (summary, throws) = lines.split_last().expect("summary");
        assert_eq!(summary["summary"], true);
        assert_eq!(summary["throws"], 3, "{summary}");
        let judged: Vec<&serde_json::Value> =
            throws.iter().filter(|t| !t["hit"].is_null()).collect();
        assert_eq!(judged.len(), 3, "{throws:?}");
        for t in &judged {
            for key in [
                "trajectory",
                "t_first_us",
                "t_conv_us",
                "t_decision_us",
                "y_f_px",
                "t_f_us",
                "z_target_m",
                "t_arrive_us",
                "feasible",
                "reason",
            ] {
                assert!(t.get(key).is_some(), "{key} missing in {t}");
            }
        }
        if strategy == "closed-loop" {
            assert!(
                summary["hits"].as_u64().is_some_and(|h| h >= 2),
                "closed-loop with physics catches most: {summary}"
            );
        }
    }
    sb.finish();
}

#[test]
fn eval_writes_the_summary_keys_the_figures_and_refuses_bad_input() {
    let mut sb = Sandbox::new("");
    let out = sb.dir.join("eval");
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut e = sb.evcatch();
    e.arg("eval")
        .arg("--out")
        .arg(&out)
        .args(["--throws", "4", "--seed", "7", "--models"])
        .arg(&models)
        .arg("-c")
        .arg(&sb.config);
    let done = sb.run(e, Duration::from_secs(300));
    assert!(done.status.success(), "{}", done.stderr);
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    assert_eq!(s["test_throws"], 4, "{s}");
    for k in ["events", "events33hz", "events10hz"] {
        assert!(
            s["not_converged_in_time"][k]
                .as_u64()
                .is_some_and(|n| n <= 4),
            "{k}: {s}"
        );
        for f in ["25", "50", "75", "90"] {
            assert!(
                s["y_error_px_at"][k][f].as_f64().is_some_and(|v| v >= 0.0),
                "{k} {f}: {s}"
            );
            // Each learned predictor against physics on the same 4 throws: a difference, an
            // interval, and every throw ahead, behind or tied.
            for learned in ["lstm", "lstm+physics"] {
                let d = &s["by_predictor"][learned]["y_median_vs_physics_px_at"][k][f];
                let (px, lo, hi) = (
                    d["px"].as_f64(),
                    d["interval_px"][0].as_f64(),
                    d["interval_px"][1].as_f64(),
                );
                assert!(
                    matches!((px, lo, hi), (Some(p), Some(l), Some(h)) if p.is_finite() && l <= h),
                    "{learned} {k} {f}: {d}"
                );
                let counted = d["learned_ahead"].as_u64().unwrap_or(99)
                    + d["learned_behind"].as_u64().unwrap_or(99);
                assert!(counted <= 4, "{learned} {k} {f}: {d}");
            }
        }
        assert!(
            s["by_predictor"]["physics"]
                .get("y_median_vs_physics_px_at")
                .is_none()
        );
    }
    for k in [
        "events",
        "events33hz",
        "events10hz",
        "frames60hz",
        "frames30hz",
    ] {
        for st in ["conv", "dec", "closed-loop"] {
            assert!(
                s["success"][k][st]
                    .as_f64()
                    .is_some_and(|r| (0.0..=1.0).contains(&r)),
                "{k} {st}: {s}"
            );
            for learned in ["lstm", "lstm+physics"] {
                assert!(
                    s["by_predictor"][learned]["success"][k][st].is_number(),
                    "{learned} {k} {st}: {s}"
                );
            }
        }
    }
    for f in [
        "fig3_y_error_sim_physics.png",
        "fig3_t_error_sim_lstm.png",
        "fig4_tconv_tdec_sim_physics.png",
        "fig8_success_sim_lstm.png",
        "fig3_y_error_sim_lstm+physics.png",
    ] {
        let bytes = std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
    let csv = std::fs::read_to_string(out.join("throws.csv")).expect("throws.csv");
    // 4 throws × 5 samplings × 3 strategies × 3 predictors (physics, the seed's LSTM, the
    // physics-informed one), plus the header.
    assert_eq!(csv.lines().count(), 1 + 4 * 5 * 3 * 3);
    assert!(std::fs::read_dir(&out).expect("out").all(|f| {
        !f.expect("entry")
            .file_name()
            .to_string_lossy()
            .ends_with(".partial")
    }));
    let mut bad = sb.evcatch();
    bad.arg("eval")
        .arg("--out")
        .arg(sb.dir.join("e2"))
        .args(["--throws", "2", "--models"])
        .arg(sb.dir.join("no-models"));
    let done = sb.run(bad, Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
    assert_eq!(done.stderr.lines().count(), 1, "{}", done.stderr);
    assert!(done.stderr.contains("no such model"), "{}", done.stderr);
    let mut zero = sb.evcatch();
    zero.arg("eval")
        .arg("--out")
        .arg(sb.dir.join("e3"))
        .args(["--throws", "0"]);
    assert_eq!(sb.run(zero, Duration::from_secs(60)).status.code(), Some(2));
    sb.finish();
}

/// `evcatch replay` run from the checkout (which reads `deploy/evcatch.toml`), with that file
/// named by `-c`, and from a folder with no config (built-in defaults) judges the same system:
/// the same per-throw results all three ways.
#[test]
fn replay_judges_the_same_system_with_the_checkout_config_and_without() {
    let mut sb = Sandbox::new("");
    let truth = sb.dir.join("sim.truth.csv");
    let rec = sb.simulate(
        "sim.evt3",
        (3, 11),
        &["--truth".as_ref(), truth.as_os_str()],
    );
    let checkout = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let deploy = checkout.join("deploy/evcatch.toml");
    let elsewhere = sb.dir.clone();
    let runs = [(&checkout, false), (&checkout, true), (&elsewhere, false)];
    let mut outputs = vec![];
    for (cwd, explicit) in runs {
        let mut r = sb.evcatch();
        r.current_dir(cwd).arg("replay").arg(&rec).arg("--json");
        if explicit {
            r.arg("-c").arg(&deploy);
        }
        let done = sb.run(r, Duration::from_secs(60));
        assert!(done.status.success(), "{}", done.stderr);
        // Per throw; the summary's run time differs from run to run.
        let throws: Vec<String> = done
            .stdout
            .lines()
            .filter(|l| !l.contains("\"summary\""))
            .map(str::to_string)
            .collect();
        assert_eq!(throws.len(), 3, "{}", done.stdout);
        outputs.push(throws);
    }
    assert_eq!(
        outputs[0], outputs[1],
        "from the checkout vs -c deploy/evcatch.toml"
    );
    assert_eq!(
        outputs[0], outputs[2],
        "from the checkout vs built-in defaults"
    );
    sb.finish();
}

/// `evcatch accuracy --json` prints JSON lines only, and a model after the first carries its
/// paired comparison with the first on the same throws: the same predictor twice differs by
/// exactly 0, an interval of one point, at every fraction.
#[test]
fn accuracy_compares_later_models_with_the_first_on_the_same_throws() {
    let mut sb = Sandbox::new("");
    // Closed-form flights without a bounce (g = 1962 px/s², 600 px/s), labelled where they
    // cross the default column x = 290.
    let mut csv = String::from("trajectory,t_us,dt_us,x_px,y_px,y_f_px,t_f_us\n");
    for k in 0..12 {
        let (vy, y0) = (-150.0 + 20.0 * k as f64, 80.0 + 3.0 * k as f64);
        let y = |t: f64| y0 + vy * t + 0.5 * 1962.0 * t * t;
        let t_f = (290.0 - 10.0) / 600.0;
        let mut prev = 0i64;
        for i in 0..120 {
            let t = i as f64 * 0.003;
            let t_us = (t * 1e6).round() as i64;
            let x = 10.0 + 600.0 * t;
            if x >= 290.0 {
                break;
            }
            let dt = if i == 0 { 0 } else { t_us - prev };
            prev = t_us;
            csv.push_str(&format!(
                "{},{t_us},{dt},{x:.3},{:.3},{:.3},{}\n",
                k + 1,
                y(t),
                y(t_f),
                (t_f * 1e6).round() as i64
            ));
        }
    }
    let data = sb.write("flights.csv", &csv);
    let mut cmd = sb.evcatch();
    cmd.args(["accuracy", "--model", "physics", "physics", "--json"])
        .arg(&data);
    let done = sb.run(cmd, Duration::from_secs(60));
    assert!(done.status.success(), "{}", done.stderr);
    let lines = done.stdout_json();
    assert_eq!(lines.len(), 2, "{}", done.stdout);
    assert!(lines[0].get("versus").is_none(), "{}", lines[0]);
    assert_eq!(lines[1]["accuracy"]["trajectories"], 12, "{}", lines[1]);
    let diffs = lines[1]["versus"]["median_difference"]
        .as_array()
        .expect("four fractions");
    assert_eq!(diffs.len(), 4);
    for d in diffs {
        assert_eq!(d["px"], 0.0, "{d}");
        assert_eq!(d["interval_px"], serde_json::json!([0.0, 0.0]), "{d}");
        assert_eq!(
            (d["b_ahead"].as_u64(), d["b_behind"].as_u64()),
            (Some(0), Some(0))
        );
    }
    // A broken later model is one error before any line: no half table.
    let broken = sb.write("broken.safetensors", "not a model");
    let mut cmd = sb.evcatch();
    cmd.args(["accuracy", "--model", "physics"])
        .arg(&broken)
        .arg("--")
        .arg(&data);
    let done = sb.run(cmd, Duration::from_secs(60));
    assert_eq!(done.status.code(), Some(1), "{}", done.stderr);
    assert_eq!(done.stdout, "", "printed before the error");
    assert!(
        done.stderr.contains("broken.safetensors"),
        "{}",
        done.stderr
    );
    sb.finish();
}

/// `evcatch accuracy` (like `finetune`) tracks recordings with the deployment's `[tracker]`:
/// a coarser spatial sampling gives other samples, so other errors, on the same throws.
#[test]
fn accuracy_tracks_recordings_with_the_configs_tracker() {
    let mut sb = Sandbox::new("");
    let rec = sb.simulate("sim.evt3", (3, 5), &[]);
    let coarse = sb.write("coarse.toml", "[tracker.com]\ndelta_px = 8.0\n");
    let mut errors = vec![];
    for cfg in [None, Some(&coarse)] {
        let mut cmd = sb.evcatch();
        cmd.args(["accuracy", "--model", "physics", "--json"])
            .arg(&rec);
        if let Some(c) = cfg {
            cmd.arg("-c").arg(c);
        }
        let done = sb.run(cmd, Duration::from_secs(60));
        assert!(done.status.success(), "{}", done.stderr);
        let line = done.stdout_json().remove(0);
        assert_eq!(line["accuracy"]["trajectories"], 3, "{line}");
        errors.push(line["accuracy"]["y_error_px"].clone());
    }
    assert_ne!(errors[0], errors[1], "the config's tracker was not used");
    sb.finish();
}

/// Any verb whose stdout reader has gone (`| head`) ends quietly with 141, as a SIGPIPE death
/// would, instead of panicking with a backtrace.
#[test]
fn a_closed_stdout_ends_a_verb_quietly() {
    let mut sh = std::process::Command::new("bash");
    sh.arg("-c")
        .arg("set -o pipefail; for i in 1 2 3 4 5 6 7 8; do \"$0\" schema; done | true")
        .arg(env!("CARGO_BIN_EXE_evcatch"));
    let out = sh.output().expect("bash");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(141), "{err}");
}

/// `evcatch posture`: the default posture is where its own search ends; a line placed
/// elsewhere gets a faster posture as a config line the config check accepts; a posture too
/// near a joint bound is one error line.
#[test]
fn posture_scores_the_configured_line_and_prints_a_faster_posture_as_config() {
    let mut sb = Sandbox::new("");
    let base = std::fs::read_to_string(&sb.config).expect("sandbox config");
    // The sandbox config with `line` as its `[franka.line]`, written to `name`.
    let with_line = |sb: &Sandbox, name: &str, line: &str| -> std::path::PathBuf {
        sb.write(name, &format!("{base}[franka.line]\n{line}\n"))
    };
    let posture = |sb: &mut Sandbox, config: &std::path::Path| {
        let mut c = sb.evcatch();
        c.arg("posture").arg("-c").arg(config);
        sb.run(c, Duration::from_secs(30))
    };
    let config = sb.config.clone();
    let done = posture(&mut sb, &config);
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        done.stdout.contains("configured [2.24, -1.43") && done.stdout.contains("keep it"),
        "{}",
        done.stdout
    );
    let elsewhere = "x_m = 0.55\ny_m = 0.0\ntable_z_m = -0.1";
    let config = with_line(&sb, "elsewhere.toml", elsewhere);
    let done = posture(&mut sb, &config);
    assert!(done.status.success(), "{}", done.stderr);
    let found = done
        .stdout
        .lines()
        .find(|l| l.starts_with("reference_rad = ["))
        .unwrap_or_else(|| panic!("no config line: {}", done.stdout));
    assert!(
        done.stdout.contains("% over the crossings"),
        "{}",
        done.stdout
    );
    let adopted = with_line(&sb, "adopted.toml", &format!("{elsewhere}\n{found}"));
    let mut c = sb.evcatch();
    c.arg("config").arg(&adopted);
    let done = sb.run(c, Duration::from_secs(30));
    assert!(done.status.success(), "{found}: {}", done.stderr);
    let near = with_line(
        &sb,
        "near.toml",
        "reference_rad = [2.24, -1.43, -1.6, -1.98, 0.0, 1.57, 2.75]",
    );
    let done = posture(&mut sb, &near);
    let lines = done.stderr_lines();
    assert!(
        done.status.code() == Some(1)
            && lines.len() == 1
            && lines[0].starts_with("evcatch: error: posture: joint"),
        "{:?}: {}",
        done.status,
        done.stderr
    );
    sb.finish();
}
