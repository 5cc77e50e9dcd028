//! `evcatch setup` on a lab nobody wrote code for: a session simulated with the camera on the
//! other side of the table (right to left), the table at row 160, 180 px/m, the robot at column
//! 30. The setup must find that geometry from the events alone, write a deployment config that
//! `evcatch config` accepts, and a replay with only `-c` must then catch the lab's throws; bad
//! sessions end with one error line and exit 2, and leave no folder.

use crate::harness::Sandbox;
use std::time::Duration;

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

    // No learned models to fine-tune (a folder without them): the physics candidates only,
    // which keeps the debug build fast; the learned path is the same code `finetune` runs.
    let out = sb.dir.join("lab");
    let mut setup = sb.evcatch();
    setup
        .arg("setup")
        .arg(&rec)
        .arg("--calibration")
        .arg(&pairs)
        .args(["--interception-x", "30", "--models"])
        .arg(sb.dir.join("no-models"))
        .arg("--out")
        .arg(&out);
    let done = sb.run(setup, Duration::from_secs(300));
    assert!(done.status.success(), "{}", done.stderr);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("setup.json")).expect("setup.json"))
            .expect("JSON");
    let lab = &report["setup"];
    assert_eq!(lab["direction"], "right-to-left", "{report}");
    let px_per_m = lab["px_per_m"].as_f64().expect("px_per_m");
    let table = lab["table_row_px"].as_f64().expect("table_row_px");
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
    let cases: [(&[&str], &str); 3] = [
        (&["--interception-x", "5000"], "--interception-x"),
        (
            &["--interception-x", "150", "--hold-out-every", "1"],
            "hold-out",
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
