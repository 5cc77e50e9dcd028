//! `evcatch setup` on a lab nobody wrote code for: a session simulated with the camera on the
//! other side of the table (right to left), the table at row 160, 180 px/m, the robot at column
//! 30. The setup must find that geometry from the events alone, write a deployment config that
//! `evcatch config` accepts, and a replay with only `-c` must then catch the lab's throws; bad
//! sessions end with one error line and exit 2, and leave no folder.

use crate::harness::Sandbox;
use std::time::Duration;

/// Runs `evcatch setup SOURCES… --out OUT` with no learned models to fine-tune (a folder
/// without them: the physics candidates only, which keeps the debug build fast; the learned
/// path is the same code `finetune` runs), checks it succeeded and found a right-to-left lab,
/// and returns its `setup.json` with the inferred px/m and table row, and what it printed.
fn set_up(
    sb: &mut Sandbox,
    sources: &[&std::ffi::OsStr],
    models: &std::path::Path,
    out: &std::path::Path,
) -> (serde_json::Value, f64, f64, String) {
    let mut setup = sb.evcatch();
    setup
        .arg("setup")
        .args(sources)
        .arg("--models")
        .arg(models)
        .arg("--out")
        .arg(out);
    let done = sb.run(setup, Duration::from_secs(300));
    assert!(done.status.success(), "{}", done.stderr);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("setup.json")).expect("setup.json"))
            .expect("JSON");
    let lab = &report["setup"];
    assert_eq!(lab["direction"], "right-to-left", "{report}");
    let px_per_m = lab["px_per_m"].as_f64().expect("px_per_m");
    let table = lab["table_row_px"].as_f64().expect("table_row_px");
    (report, px_per_m, table, done.stderr)
}

#[test]
fn a_right_to_left_lab_is_set_up_from_its_recorded_session() {
    let mut sb = Sandbox::new("");
    let rec = sb.dir.join("lab.evt3");
    let pairs = sb.dir.join("lab.calib.csv");
    let mut sim = sb.evcatch();
    sim.args([
        "simulate",
        "--throws",
        "14",
        "--seed",
        "21",
        "--direction",
        "right-to-left",
        "--interception-x",
        "30",
        "--table-row",
        "160",
        "--px-per-m",
        "180",
        "--out",
    ])
    .arg(&rec)
    .arg("--truth")
    .arg(sb.dir.join("lab.truth.csv"))
    .arg("--calibration")
    .arg(&pairs);
    let made = sb.run(sim, Duration::from_secs(120));
    assert!(made.status.success(), "{}", made.stderr);

    let out = sb.dir.join("lab");
    // One shipped model, the quickest to fine-tune: a shipped and a fine-tuned candidate.
    let models = sb.dir.join("models");
    std::fs::create_dir_all(&models).expect("models folder");
    std::fs::copy(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../models/events10hz-pi.safetensors"),
        models.join("events10hz-pi.safetensors"),
    )
    .expect("copy a shipped model");
    // A truncated model is no candidate, said once, and the setup goes on.
    let shipped = std::fs::read(models.join("events10hz-pi.safetensors")).expect("read");
    std::fs::write(models.join("events33hz-pi.safetensors"), &shipped[..1000]).expect("write");
    let (report, px_per_m, table, said) = set_up(
        &mut sb,
        &[
            rec.as_os_str(),
            "--calibration".as_ref(),
            pairs.as_os_str(),
            "--interception-x".as_ref(),
            "30".as_ref(),
        ],
        &models,
        &out,
    );
    // The simulator's geometry, within what a perspective lens and the tracker's centroid
    // allow (the first lab's 200 px/m and row 222 come back as 200.9 and 223.2).
    assert!((px_per_m - 180.0).abs() < 180.0 * 0.03, "px/m {px_per_m}");
    assert!((table - 160.0).abs() < 3.0, "table row {table}");
    let e = report["inferred"]["restitution"]["mean"]
        .as_f64()
        .expect("e");
    assert!(
        (0.65..=0.88).contains(&e),
        "the simulator draws e in 0.65–0.88: {e}"
    );
    assert!(
        report["candidates"]
            .as_array()
            .is_some_and(|c| c.len() >= 2)
    );
    assert!(report["chosen"]["why"].as_str().is_some());
    // Every file setup.json names is in the folder (a shipped candidate is copied only when
    // chosen), and both kinds of learned candidate were measured.
    let cands = report["candidates"].as_array().expect("candidates");
    for c in cands {
        if let Some(f) = c["file"].as_str() {
            assert!(out.join(f).is_file(), "{f} named but not written");
        }
    }
    // Every throw was held out once (four folds), and with calibration pairs every candidate
    // also ran in the closed loop on the held-out throws of each sampling it was measured at;
    // the choice says how many it caught.
    assert_eq!(report["folds"], 4, "{report}");
    for c in cands {
        let (acc, caught) = (&c["held_out"], &c["held_out_catches"]);
        let samplings: Vec<&String> = acc.as_object().expect("held_out").keys().collect();
        assert!(!samplings.is_empty(), "{c}");
        for s in samplings {
            assert_eq!(acc[s]["trajectories"], 14, "{s}: {c}");
            assert_eq!(caught[s]["judged"], 14, "{s}: {c}");
            assert!(caught[s]["caught"].as_u64().is_some_and(|k| k <= 14), "{c}");
        }
    }
    assert_eq!(
        said.matches("no lstm+physics candidate for events33hz")
            .count(),
        1,
        "{said}"
    );
    // The folds' models are gone; the deployable ones are in models/.
    assert!(!out.join(".folds").exists());
    // The waiting heights tried with the chosen predictor, every held-out throw at each: the
    // configured 0.28 m among them, and the one chosen is one of them.
    let home = &report["home"];
    let tried = home["tried"].as_array().expect("tried");
    assert!(tried.len() >= 3, "{home}");
    assert!(tried.iter().all(|t| t["catches"]["judged"] == 14), "{home}");
    assert_eq!(home["configured_m"], 0.28, "{home}");
    assert!(
        tried.iter().any(|t| t["home_height_m"] == home["chosen_m"]),
        "{home}"
    );
    let why = report["chosen"]["why"].as_str().unwrap_or_default();
    assert!(why.contains("caught in the closed loop"), "{why}");
    for name in ["events10hz (shipped)", "events10hz (fine-tuned here)"] {
        assert!(
            cands
                .iter()
                .any(|c| c["name"].as_str().is_some_and(|n| n.ends_with(name))),
            "a candidate `… {name}`: {cands:?}"
        );
    }

    let cfg = out.join("evcatch.toml");
    let mut check = sb.evcatch();
    check.arg("config").arg(&cfg);
    let checked = sb.run(check, Duration::from_secs(30));
    assert!(checked.status.success(), "{}", checked.stderr);

    // The set-up lab needs no other flag: the replay tracks its throws and catches them.
    let mut replay = sb.evcatch();
    replay
        .arg("replay")
        .arg(&rec)
        .arg("-c")
        .arg(&cfg)
        .arg("--json");
    let replayed = sb.run(replay, Duration::from_secs(120));
    assert!(replayed.status.success(), "{}", replayed.stderr);
    let summary: serde_json::Value =
        serde_json::from_str(replayed.stdout.lines().last().expect("summary line")).expect("JSON");
    assert_eq!(summary["trajectories"], 14, "{summary}");
    assert!(
        summary["hits"].as_u64().is_some_and(|h| h >= 11),
        "a set-up lab catches most of its throws: {summary}"
    );

    // Bad sessions: one line, exit 2, no folder.
    let cases: [(&[&str], &str); 4] = [
        (&["--interception-x", "5000"], "--interception-x"),
        (
            &["--interception-x", "150", "--hold-out-every", "1"],
            "hold-out",
        ),
        (
            &["--interception-x", "30", "--hold-out-every", "8"],
            "every fold needs two throws",
        ),
        (&["--interception-x", "300"], "no throw crosses"),
    ];
    for (k, (args, says)) in cases.iter().enumerate() {
        let dir = sb.dir.join(format!("bad{k}"));
        let mut c = sb.evcatch();
        c.arg("setup").arg(&rec).args(*args).arg("--out").arg(&dir);
        let f = sb.run(c, Duration::from_secs(120));
        assert_eq!(f.status.code(), Some(2), "{args:?}: {}", f.stderr);
        // Progress lines may precede it; the error is one line, the last.
        let last = f.stderr_lines().last().copied().unwrap_or_default();
        assert!(last.contains(says), "{args:?}: {}", f.stderr);
        assert!(!dir.exists(), "{args:?} left {}", dir.display());
    }
    sb.finish();
}

/// Closed-form throws of a right-to-left lab at `px_per_m`, bouncing on `table_row` (ball
/// centre one radius above it) with restitution `e` and tangential loss `loss`, sampled every
/// 2 ms with ±0.3 px of deterministic jitter, as another tracker would write them.
pub(crate) fn closed_form_tracks(
    n: usize,
    px_per_m: f64,
    table_row: f64,
    e: f64,
    loss: f64,
) -> String {
    let g = 9.81 * px_per_m;
    let bounce_row = table_row - 0.025 * px_per_m;
    let mut csv = String::from("trajectory,t_us,x_px,y_px\n");
    for k in 0..n {
        let f = k as f64 / n as f64;
        let (mut x, mut y) = (300.0, bounce_row - (0.25 + 0.3 * f) * px_per_m);
        let (mut vx, mut vy) = (-(1.6 + 0.8 * f) * px_per_m, (-0.5 + f) * px_per_m);
        let t0 = 3_000_000 * k as i64;
        let dt = 0.0005;
        for step in 0.. {
            if x < 5.0 {
                break;
            }
            if step % 4 == 0 {
                let jitter = 0.3 * ((step as f64 * 1.7 + k as f64).sin());
                csv.push_str(&format!(
                    "{},{},{:.3},{:.3}\n",
                    k + 1,
                    t0 + (step as f64 * dt * 1e6) as i64,
                    x + jitter,
                    y - jitter
                ));
            }
            x += vx * dt;
            vy += g * dt;
            y += vy * dt;
            if y > bounce_row && vy > 0.0 {
                y = bounce_row - (y - bounce_row) * e;
                vy *= -e;
                vx *= 1.0 - loss;
            }
        }
    }
    csv
}

/// `--tracks` from another tracker and no calibration: the geometry comes back from the closed
/// form it was drawn from, the predictor is set up, and no calibration is written.
#[test]
fn a_lab_is_set_up_from_track_csvs_alone() {
    // The base config's own settings, and its relative paths, must survive into the lab's.
    let mut sb = Sandbox::new(
        "[franka.motion]\nmax_velocity_mps = 1.5\n[camera.replay]\nfile = \"rec.evt3\"\n",
    );
    let base = sb.config.clone();
    // Two sessions' track files, the candidates measured holding out each one whole.
    let tracks = sb.dir.join("tracks.csv");
    std::fs::write(&tracks, closed_form_tracks(16, 190.0, 170.0, 0.8, 0.1)).expect("write");
    let more = sb.dir.join("more.csv");
    std::fs::write(&more, closed_form_tracks(12, 190.0, 170.0, 0.78, 0.1)).expect("write");
    let out = sb.dir.join("lab");
    let no_models = sb.dir.join("no-models");
    std::fs::create_dir_all(&no_models).expect("an empty models folder");
    let (report, px_per_m, table, _) = set_up(
        &mut sb,
        &[
            "--tracks".as_ref(),
            tracks.as_os_str(),
            more.as_os_str(),
            "--interception-x".as_ref(),
            "25".as_ref(),
            "--hold-out-recordings".as_ref(),
            "--config".as_ref(),
            base.as_os_str(),
        ],
        &no_models,
        &out,
    );
    assert!((px_per_m - 190.0).abs() < 190.0 * 0.02, "px/m {px_per_m}");
    assert!((table - 170.0).abs() < 2.0, "table row {table}");
    let e = report["inferred"]["restitution"]["mean"]
        .as_f64()
        .expect("e");
    assert!((e - 0.8).abs() < 0.05, "restitution {e}");
    let loss = report["inferred"]["tangential_loss"]["mean"]
        .as_f64()
        .expect("loss");
    assert!((loss - 0.1).abs() < 0.05, "tangential loss {loss}");
    assert!(report["calibration"].is_null(), "{report}");
    assert!(!out.join("calibration.toml").exists());
    assert_eq!(
        (&report["folds"], &report["folds_by"]),
        (&serde_json::json!(2), &serde_json::json!("recording")),
        "{report}"
    );
    for c in report["candidates"].as_array().expect("candidates") {
        assert_eq!(c["held_out"]["events"]["trajectories"], 28, "{c}");
    }
    // No calibration, no closed loop: the choice is by the end-point errors alone.
    for c in report["candidates"].as_array().expect("candidates") {
        assert!(c.get("held_out_catches").is_none(), "{c}");
    }
    let cfg = out.join("evcatch.toml");
    let mut check = sb.evcatch();
    check.arg("config").arg(&cfg);
    let checked = sb.run(check, Duration::from_secs(30));
    assert!(checked.status.success(), "{}", checked.stderr);
    let written = evcatch_runtime::ConfigFile::load(&cfg).expect("the lab's config");
    let at = |p: &str| written.value_at(p).cloned();
    assert_eq!(
        at("franka.motion.max_velocity_mps"),
        Some(toml::Value::Float(1.5))
    );
    assert_eq!(
        at("deployment.instance").and_then(|v| v.as_str().map(String::from)),
        Some(sb.instance.clone())
    );
    let rec = sb.dir.join("rec.evt3");
    assert_eq!(
        at("camera.replay.file").and_then(|v| v.as_str().map(String::from)),
        Some(rec.display().to_string())
    );

    // Mixed directions in one session: one line, exit 2.
    let mixed = sb.dir.join("mixed.csv");
    let mut text = closed_form_tracks(10, 190.0, 170.0, 0.8, 0.1);
    for line in closed_form_tracks(10, 190.0, 170.0, 0.8, 0.1)
        .lines()
        .skip(1)
    {
        // The same throws mirrored (left to right), as trajectories 101…
        let v: Vec<&str> = line.split(',').collect();
        let (id, t, x, y) = (v[0].parse::<u32>().unwrap_or(0), v[1], v[2], v[3]);
        let x: f64 = x.parse().unwrap_or(0.0);
        text.push_str(&format!("{},{t},{:.3},{y}\n", id + 100, 50.0 + (300.0 - x)));
    }
    std::fs::write(&mixed, text).expect("write");
    let dir = sb.dir.join("bad");
    let mut c = sb.evcatch();
    c.arg("setup")
        .arg("--tracks")
        .arg(&mixed)
        .args(["--interception-x", "150", "--out"])
        .arg(&dir);
    let f = sb.run(c, Duration::from_secs(120));
    assert_eq!(f.status.code(), Some(2), "{}", f.stderr);
    let last = f.stderr_lines().last().copied().unwrap_or_default();
    assert!(last.contains("direction"), "{}", f.stderr);
    assert!(!dir.exists());
    sb.finish();
}
