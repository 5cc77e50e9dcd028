//! A wrong config gets one line naming the problem and exit code 2 — from `evcatch run`,
//! from a service started alone, and from `evcatch config`.

use crate::harness::Sandbox;
use std::time::Duration;

/// (what is wrong, TOML appended to the sandbox config, text the error line must contain)
const CASES: &[(&str, &str, &[&str])] = &[
    (
        // Without the `usb` feature: no USB support; with it: no such camera type.
        "usb camera of an unknown type",
        "[camera]\nsource = \"usb:evk9\"\n",
        &["[camera] source", "usb:evk9"],
    ),
    (
        "network source without a port",
        "[camera]\nsource = \"tcp://localhost\"\n",
        &["[camera]", "tcp://HOST:PORT"],
    ),
    (
        "unknown YARP channel",
        "[camera.replay]\nchannel = \"middle\"\n",
        &["[camera]", "middle"],
    ),
    (
        "unknown key",
        "[tracker]\nroi_widht = 80\n",
        &["[tracker]", "roi_widht"],
    ),
    (
        "unknown section",
        "[trackr]\n",
        &["unknown section [trackr]"],
    ),
    (
        "wrong type",
        "[supervisor]\nready_timeout_ms = \"soon\"\n",
        &["[supervisor] ready_timeout_ms", "invalid type"],
    ),
    (
        "out of range",
        "[supervisor]\nstop_timeout_ms = 0\n",
        &["[supervisor] stop_timeout_ms", "outside"],
    ),
    (
        "unknown service",
        "[supervisor]\nservices = [\"camera\", \"robot\"]\n",
        &["services", "unknown service `robot`"],
    ),
    (
        "no service at all",
        "[supervisor]\nservices = []\n",
        &["services", "no service to start"],
    ),
    (
        "a table above the image",
        "[setup]\ntable_row_px = -1\n",
        &["[setup] table_row_px", "outside"],
    ),
    (
        // The sandbox's heartbeat is 20 ms: a 30 ms deadline kills healthy services.
        "a heartbeat deadline shorter than three heartbeats",
        "[supervisor]\nheartbeat_deadline_ms = 30\n",
        &[
            "[supervisor] heartbeat_deadline_ms",
            "3 × [deployment] heartbeat_ms",
        ],
    ),
    (
        // Three sandbox heartbeats (60 ms) fit, but not a busy machine's delays.
        "a heartbeat deadline no busy machine can meet",
        "[supervisor]\nheartbeat_deadline_ms = 80\n",
        &["[supervisor] heartbeat_deadline_ms", "less than 100 ms"],
    ),
    (
        "an exec that does not exist",
        "[supervisor.exec]\npredictor = \"/nonexistent/evcatch-predictor\"\n",
        &["[supervisor] exec", "not an executable file"],
    ),
    (
        "a lens that sees no calibration height",
        "[camera.sim.lens]\nroll_deg = 45.0\npitch_deg = 45.0\nyaw_deg = 45.0\n",
        &["[planner] calibration"],
    ),
    (
        "bad wait mode",
        "[planner]\nwait = \"sometimes\"\n",
        &["[planner]", "sometimes"],
    ),
    (
        "a per-sampling predictor for an unknown sampling",
        "[predictor.per_sampling]\nevents5hz = \"physics\"\n",
        &["[predictor] per_sampling", "events5hz"],
    ),
    (
        "unknown strategy",
        "[planner]\nstrategy = \"later\"\n",
        &["[planner] strategy", "later"],
    ),
    (
        "NaN threshold",
        "[planner]\ngamma_star_px_s = nan\n",
        &["[planner] gamma_star_px_s"],
    ),
    (
        "pass-through beyond the range",
        "[planner]\npass_through_max_m = 2.0\n",
        &["[planner] pass_through_max_m", "0–1 m"],
    ),
    (
        "unreachable line",
        "[franka.line]\nx_m = 3.0\n",
        &["[franka] line", "not reachable"],
    ),
    (
        "a reference posture outside the joint limits",
        "[franka.line]\nreference_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
        &["[franka] line", "reference posture joint 4"],
    ),
    (
        "a reference posture of three joints",
        "[franka.line]\nreference_rad = [0.0, 0.0, 0.0]\n",
        &["reference_rad"],
    ),
    (
        "over a Franka limit",
        "[franka.motion]\nmax_jerk_mps3 = 9000.0\n",
        &["[franka] motion", "max_jerk_mps3"],
    ),
    (
        "bad restart policy",
        "[supervisor.restart]\nrestart = \"sometimes\"\n",
        &["[supervisor]", "sometimes"],
    ),
    (
        "unknown override",
        "[supervisor.restart_overrides.robot]\nintensity = 1\n",
        &["restart_overrides", "robot"],
    ),
];

fn assert_one_line_exit_2(
    sb: &mut Sandbox,
    args: &[&str],
    config: &std::path::Path,
    expect: &[&str],
    what: &str,
) {
    let mut cmd = sb.evcatch();
    cmd.args(args).arg(config);
    let done = sb.run(cmd, Duration::from_secs(20));
    assert_eq!(
        done.status.code(),
        Some(2),
        "{what}: {args:?} exit; stderr:\n{}",
        done.stderr
    );
    let lines = done.stderr_lines();
    assert_eq!(
        lines.len(),
        1,
        "{what}: {args:?} must print exactly one line, got:\n{}",
        done.stderr
    );
    for e in expect {
        assert!(lines[0].contains(e), "{what}: `{}` lacks `{e}`", lines[0]);
    }
    assert!(
        lines[0].contains(config.to_str().expect("utf-8 path")),
        "{what}: names the file: {}",
        lines[0]
    );
}

#[test]
fn every_kind_of_config_error_is_one_line_and_exit_2() {
    let mut sb = Sandbox::new("");
    let base = std::fs::read_to_string(&sb.config).expect("read base config");
    for (i, (what, extra, expect)) in CASES.iter().enumerate() {
        let path = sb.write(&format!("bad{i}.toml"), &format!("{base}{extra}"));
        assert_one_line_exit_2(&mut sb, &["run", "--config"], &path, expect, what);
        assert_one_line_exit_2(&mut sb, &["config"], &path, expect, what);
    }
    sb.finish();
}

#[test]
fn a_service_started_alone_checks_its_own_section_and_the_deployment() {
    let mut sb = Sandbox::new("");
    let base = std::fs::read_to_string(&sb.config).expect("read base config");
    let p = sb.write("t.toml", &format!("{base}[tracker]\nroi_widht = 80\n"));
    assert_one_line_exit_2(
        &mut sb,
        &["service", "tracker", "--config"],
        &p,
        &["[tracker]", "roi_widht"],
        "tracker key",
    );
    let p = sb.write(
        "d.toml",
        &base.replace("heartbeat_ms = 20", "heartbeat_ms = -5"),
    );
    assert_one_line_exit_2(
        &mut sb,
        &["service", "predictor", "--config"],
        &p,
        &["[deployment]"],
        "negative heartbeat",
    );
    let p = sb.write(
        "i.toml",
        &base.replace("instance = \"", "instance = \"bad name "),
    );
    assert_one_line_exit_2(
        &mut sb,
        &["service", "camera", "--config"],
        &p,
        &["[deployment] instance"],
        "instance",
    );
    // What `evcatch config` refuses across sections, a service refuses too (it used to run).
    let p = sb.write(
        "x.toml",
        &format!("{base}[setup]\ninterception_x_px = 500.0\n"),
    );
    assert_one_line_exit_2(
        &mut sb,
        &["service", "tracker", "--config"],
        &p,
        &["[setup] interception_x_px", "outside"],
        "a column outside the sensor",
    );
    // `EnvFilter` takes a bare typo as a target name, which would log nothing.
    let p = sb.write(
        "l.toml",
        &base.replace("tick_ms = 10\n", "tick_ms = 10\nlog = \"inof\"\n"),
    );
    assert_one_line_exit_2(
        &mut sb,
        &["service", "planner", "--config"],
        &p,
        &["[deployment] log", "`inof` is not a level"],
        "log typo",
    );
    sb.finish();
}

#[test]
fn syntax_errors_and_missing_files_name_the_place() {
    let mut sb = Sandbox::new("");
    let p = sb.write(
        "syntax.toml",
        "[deployment]\ninstance = \"x\"\nheartbeat_ms = = 3\n",
    );
    assert_one_line_exit_2(&mut sb, &["run", "--config"], &p, &["line 3"], "syntax");
    let missing = sb.dir.join("nope.toml");
    assert_one_line_exit_2(
        &mut sb,
        &["run", "--config"],
        &missing,
        &["cannot read"],
        "missing",
    );
    assert_one_line_exit_2(
        &mut sb,
        &["service", "franka", "--config"],
        &missing,
        &["cannot read"],
        "missing",
    );
    sb.finish();
}

/// A `per_sampling` model must fit its key's sampling, and `model` the tracker's unless an
/// entry overrides it there: a 10 Hz deployment may keep an events model as `model`.
#[test]
fn per_sampling_models_are_checked_against_the_sampling_they_serve() {
    let mut sb = Sandbox::new("");
    let base = std::fs::read_to_string(&sb.config).expect("read base config");
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let m = |f: &str| models.join(f).display().to_string();
    let wrong = sb.write(
        "wrong.toml",
        &format!(
            "{base}[predictor.per_sampling]\nevents10hz = \"{}\"\n",
            m("events33hz.safetensors")
        ),
    );
    assert_one_line_exit_2(
        &mut sb,
        &["config"],
        &wrong,
        &[
            "[predictor] per_sampling.events10hz",
            "trained for `events33hz`",
        ],
        "a 33 Hz model for 10 Hz",
    );
    let fits = sb.write(
        "fits.toml",
        &format!(
            "{base}[tracker]\nsampling = \"events10hz\"\n[predictor]\nmodel = \"{}\"\n[predictor.per_sampling]\nevents10hz = \"{}\"\n",
            m("events.safetensors"),
            m("events10hz-pi.safetensors")
        ),
    );
    let mut cmd = sb.evcatch();
    cmd.arg("config").arg(&fits);
    let done = sb.run(cmd, Duration::from_secs(20));
    assert!(done.status.success(), "{}", done.stderr);
    sb.finish();
}

#[test]
fn the_shipped_config_is_valid() {
    let mut sb = Sandbox::new("");
    let mut cmd = sb.evcatch();
    cmd.arg("config").arg(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../deploy/evcatch.toml"
    ));
    let done = sb.run(cmd, Duration::from_secs(20));
    assert!(done.status.success(), "{}", done.stderr);
    sb.finish();
}
