//! Every verb answers `--help`, and bad input to the offline verbs is one line and a
//! non-zero exit, never a panic or a half-written file.

mod harness;

use harness::Sandbox;
use std::time::Duration;

const VERBS: &[&[&str]] = &[
    &["run"], &["service"], &["probe", "list"], &["probe", "echo"], &["probe", "pub"], &["schema"], &["config"],
    &["clean"], &["info"], &["convert"], &["simulate"], &["track"], &["dataset"], &["train"], &["finetune"],
    &["predict"], &["accuracy"], &["bench", "ipc"], &["bench", "formats"], &["bench", "tracker"], &["bench", "lstm"],
    &["bench", "chaos"], &["replay"], &["calibrate"], &["ctl", "status"], &["ctl", "restart"], &["ctl", "stop"], &["swap"],
    &["probe", "hz"], &["probe", "bw"], &["probe", "record"], &["probe", "play"],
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
        vec!["convert".into(), junk.display().to_string(), out.display().to_string()],
        vec!["track".into(), garbage.display().to_string()],
        vec!["predict".into(), "--model".into(), bad_model.display().to_string(), track.display().to_string()],
        vec!["predict".into(), "--model".into(), "physics".into(), track.display().to_string()],
        vec!["simulate".into(), "--throws".into(), "0".into(), "--out".into(), out.display().to_string()],
        vec!["replay".into(), garbage.display().to_string(), "--model".into(), "physics".into()],
        vec!["replay".into(), junk.display().to_string(), "--model".into(), "physics".into(), "--truth".into(), track.display().to_string()],
        vec!["replay".into(), junk.display().to_string(), "--strategy".into(), "later".into()],
        vec!["calibrate".into(), track.display().to_string(), "-o".into(), out.display().to_string()],
        vec!["calibrate".into(), bad_pairs.display().to_string(), "-o".into(), out.display().to_string()],
        vec!["swap".into(), "predictor".into(), "--model".into(), sb.dir.join("missing.safetensors").display().to_string()],
        vec!["ctl".into(), "restart".into(), "robot".into()],
        vec!["ctl".into(), "status".into(), "--config".into(), sb.config.display().to_string()],
    ];
    for args in &cases {
        let mut c = sb.evcatch();
        c.args(args);
        let done = sb.run(c, Duration::from_secs(30));
        assert!(!done.status.success(), "{args:?} should fail");
        let lines = done.stderr_lines();
        assert_eq!(lines.len(), 1, "{args:?}: one line, got:\n{}", done.stderr);
        assert!(lines[0].starts_with("evcatch: error:") && !done.stderr.contains("panicked"), "{args:?}: {}", done.stderr);
        assert!(!out.exists(), "{args:?} left {}", out.display());
        let partial: Vec<_> = std::fs::read_dir(&sb.dir).expect("dir").flatten().filter(|e| e.file_name().to_string_lossy().contains("partial")).collect();
        assert!(partial.is_empty(), "{args:?} left a partial file");
    }
    sb.finish();
}
