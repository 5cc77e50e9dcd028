//! Real logs read right, as a user meets them through `evcatch info` and `evcatch convert`: a
//! stereo YARP log's channels, a sensor override that contradicts the file, a file whose last
//! event is far in the future.

use crate::harness::Sandbox;
use std::time::Duration;

/// A YARP `AE` log of `left` events on the left camera and `right` on the right (bit 22),
/// interleaved as a stereo dump is; 80 ns ticks, 1 ms apart.
fn stereo_log(left: usize, right: usize) -> String {
    let mut words = Vec::new();
    let (mut l, mut r) = (0, 0);
    let mut k = 0u32;
    while l < left || r < right {
        let right_turn = r < right && (l >= left || k % 2 == 1);
        let (x, y) = (k % 300, (k / 300) % 240);
        let addr = (y << 12) | (x << 1) | (k & 1) | if right_turn { 1 << 22 } else { 0 };
        words.push(format!("{} {addr}", 12_500 * (k + 1)));
        if right_turn {
            r += 1;
        } else {
            l += 1;
        }
        k += 1;
    }
    words
        .chunks(20)
        .enumerate()
        .map(|(i, c)| format!("{i} 1612345678.{i:03} AE ({})\n", c.join(" ")))
        .collect()
}

fn run(sb: &mut Sandbox, args: &[&str]) -> crate::harness::Finished {
    let mut c = sb.evcatch();
    c.args(args);
    sb.run(c, Duration::from_secs(60))
}

#[test]
fn a_right_camera_yarp_log_is_read_whole_and_a_wrong_channel_says_why() {
    let mut sb = Sandbox::new("");
    let log = sb.write("data.log", &stereo_log(0, 325));
    let log = log.to_str().expect("utf-8");
    let info = run(&mut sb, &["info", log, "--sensor", "304x240"]);
    assert!(info.status.success(), "{}", info.stderr);
    assert!(info.stdout.contains("events    325 "), "{}", info.stdout);
    assert!(info.stdout.contains("left 0, right 325"), "{}", info.stdout);
    assert!(
        info.stdout.contains("only the right camera"),
        "{}",
        info.stdout
    );
    // Asked for the left camera: info still summarises, with the reason for the 0.
    let left = run(
        &mut sb,
        &["info", log, "--sensor", "304x240", "--channel", "left"],
    );
    assert!(left.status.success(), "{}", left.stderr);
    assert!(left.stdout.contains("events    0 "), "{}", left.stdout);
    assert!(left.stdout.contains("--channel right"), "{}", left.stdout);
    // convert refuses to write an empty file for it: one line, exit 1, no output file.
    let out = sb.dir.join("left.txt");
    let out_s = out.to_str().expect("utf-8");
    let conv = run(
        &mut sb,
        &[
            "convert",
            log,
            out_s,
            "--sensor",
            "304x240",
            "--channel",
            "left",
        ],
    );
    assert_eq!(conv.status.code(), Some(1), "{}", conv.stderr);
    assert_eq!(conv.stderr_lines().len(), 1, "{}", conv.stderr);
    assert!(
        conv.stderr
            .contains("left camera holds no events; the right holds 325")
    );
    assert!(!out.exists());
    // By default: the one channel present.
    let conv = run(&mut sb, &["convert", log, out_s, "--sensor", "304x240"]);
    assert!(conv.status.success(), "{}", conv.stderr);
    let lines = std::fs::read_to_string(&out)
        .expect("written")
        .lines()
        .count();
    assert_eq!(lines, 325);
    sb.finish();
}

#[test]
fn a_stereo_yarp_log_reads_the_left_with_a_note_and_both_on_request() {
    let mut sb = Sandbox::new("");
    let log = sb.write("data.log", &stereo_log(40, 60));
    let log = log.to_str().expect("utf-8");
    let info = run(&mut sb, &["info", log, "--sensor", "304x240", "--json"]);
    assert!(info.status.success(), "{}", info.stderr);
    let j: serde_json::Value = serde_json::from_str(info.stdout.trim()).expect("json");
    assert_eq!(j["events"], 40);
    assert_eq!(j["channels"]["left"], 40);
    assert_eq!(j["channels"]["right"], 60);
    let note = j["notes"][0].as_str().expect("a note");
    assert!(
        note.contains("reading the left (40 events); the right holds 60"),
        "{note}"
    );
    let both = run(
        &mut sb,
        &[
            "info",
            log,
            "--sensor",
            "304x240",
            "--channel",
            "both",
            "--json",
        ],
    );
    let j: serde_json::Value = serde_json::from_str(both.stdout.trim()).expect("json");
    assert_eq!(j["events"], 100);
    // --channel is for YARP logs only.
    let ecd = sb.write("e.txt", "0.000001 1 1 1\n");
    let bad = run(
        &mut sb,
        &["info", ecd.to_str().expect("utf-8"), "--channel", "right"],
    );
    assert_eq!(bad.status.code(), Some(1), "{}", bad.stderr);
    assert!(
        bad.stderr.contains("applies to stereo YARP logs"),
        "{}",
        bad.stderr
    );
    sb.finish();
}

#[test]
fn a_sensor_override_that_contradicts_the_file_is_refused() {
    let mut sb = Sandbox::new("");
    let ecd = sb.write("e.txt", "0.000001 600 400 1\n0.000002 5 5 0\n");
    let evt3 = sb.dir.join("e.evt3");
    let (ecd_s, evt3_s) = (ecd.to_str().expect("utf-8"), evt3.to_str().expect("utf-8"));
    let made = run(&mut sb, &["convert", ecd_s, evt3_s, "--sensor", "640x480"]);
    assert!(made.status.success(), "{}", made.stderr);
    for verb in ["info", "convert"] {
        let mut args = vec![verb, evt3_s];
        let out = sb.dir.join("o.txt");
        if verb == "convert" {
            args.push(out.to_str().expect("utf-8"));
        }
        args.extend(["--sensor", "10x10"]);
        let r = run(&mut sb, &args);
        assert_eq!(r.status.code(), Some(2), "{verb}: {}", r.stderr);
        assert_eq!(r.stderr_lines().len(), 1, "{verb}: {}", r.stderr);
        assert!(
            r.stderr.contains("declares a 640x480 sensor"),
            "{}",
            r.stderr
        );
    }
    let same = run(&mut sb, &["info", evt3_s, "--sensor", "640x480"]);
    assert!(same.status.success(), "{}", same.stderr);
    sb.finish();
}

#[test]
fn info_and_convert_step_over_a_jump_of_a_hundred_million_seconds() {
    // Walking 10^8 s in 50 ms windows would take 2·10^9 steps; the harness's timeout fails it.
    let mut sb = Sandbox::new("");
    let seed = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../services/camera/fuzz/seeds/ecd/time-jump.txt");
    let seed = seed.to_str().expect("utf-8");
    let info = run(&mut sb, &["info", seed, "--sensor", "304x240", "--json"]);
    assert!(info.status.success(), "{}", info.stderr);
    let j: serde_json::Value = serde_json::from_str(info.stdout.trim()).expect("json");
    assert_eq!(j["events"], 3);
    assert_eq!(j["last_t_us"], 100_000_000_000_000i64);
    let out = sb.dir.join("jump.aedat4");
    let conv = run(
        &mut sb,
        &[
            "convert",
            seed,
            out.to_str().expect("utf-8"),
            "--sensor",
            "304x240",
        ],
    );
    assert!(conv.status.success(), "{}", conv.stderr);
    assert!(conv.stderr.contains("3 events written"), "{}", conv.stderr);
    sb.finish();
}

#[test]
fn the_camera_service_at_full_speed_steps_over_the_jump_too() {
    let mut sb = Sandbox::new("");
    let seed = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../services/camera/fuzz/seeds/ecd/time-jump.txt");
    let base = std::fs::read_to_string(&sb.config).expect("config");
    let cfg = sb.write(
        "jump.toml",
        &format!(
            "{base}[camera]\nsource = \"replay\"\nspeed = 0\n[camera.replay]\nfile = \"{}\"\nsensor = [304, 240]\n",
            seed.display()
        ),
    );
    let ipc = sb.ipc("test-jump");
    let inbox = ipc.events_inbox().expect("inbox");
    let mut cam = sb.evcatch();
    cam.args(["service", "camera", "--config"]).arg(&cfg);
    let cam = sb.spawn_logged(cam, "camera");
    // 10^8 s in 1 ms batches would be 10^11 batches: only stepping over the gap gets the
    // last event out before the deadline.
    let mut got = Vec::new();
    let start = std::time::Instant::now();
    while got.len() < 3 && start.elapsed() < Duration::from_secs(30) {
        while let Some(()) = inbox
            .receive_batch(|_, ev| got.extend(ev.iter().map(|e| e.t_us)))
            .expect("rx")
        {}
        std::thread::sleep(Duration::from_millis(1));
    }
    sb.signal(cam, libc::SIGTERM);
    let status = sb.wait_logged(cam, Duration::from_secs(10));
    assert!(status.success(), "{}", sb.log("camera", "err"));
    assert_eq!(got, vec![1, 2, 100_000_000_000_000]);
    drop(inbox);
    drop(ipc);
    sb.finish();
}
