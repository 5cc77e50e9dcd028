//! The predictor as a process: exactly one prediction per valid track sample, in order,
//! tagged with its generation and model.

use crate::harness::Sandbox;
use ipc_schema::channels::Predictions;
use std::time::{Duration, Instant};

#[test]
fn one_prediction_per_track_sample_in_order() {
    let mut sb = Sandbox::new("");
    let ipc = sb.ipc("test-predictions");
    let preds = ipc.inbox::<Predictions>().expect("prediction inbox");
    let mut svc = sb.evcatch();
    svc.args(["service", "predictor", "--config"])
        .arg(&sb.config)
        .env("EVCATCH_GENERATION", "4");
    let svc = sb.spawn(svc);
    // Wait for the predictor's subscription, then publish the 60-sample test pattern.
    let mut publ = sb.evcatch();
    publ.args([
        "probe", "pub", "track", "-n", "60", "--rate", "500", "--config",
    ])
    .arg(&sb.config);
    let published = sb.run(publ, Duration::from_secs(30));
    assert!(published.status.success(), "{}", published.stderr);
    let mut got = vec![];
    let start = Instant::now();
    while got.len() < 60 && start.elapsed() < Duration::from_secs(20) {
        preds.drain(|p| got.push(p)).expect("receive");
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(Duration::from_millis(100));
    preds.drain(|p| got.push(p)).expect("receive");
    sb.signal(svc, libc::SIGTERM);
    let done = sb.wait(svc, Duration::from_secs(10));
    assert!(done.status.success(), "{}", done.stderr);
    assert_eq!(got.len(), 60, "exactly one prediction per sample");
    for (i, p) in got.iter().enumerate() {
        assert_eq!(p.track_sequence, i as u64);
        assert_eq!(p.sequence, i as u64);
        assert_eq!(p.trajectory_id, i as u32 / 10 + 1);
        assert_eq!(p.generation, 4);
        assert_eq!(p.model_id, 0, "the physics baseline has no weights");
        assert!(p.y_f_px.is_finite(), "{p:?}");
        assert_eq!(p.stamp.data_time_us, 1_000_000 + 1_000 * i as i64);
    }
    drop(preds);
    drop(ipc);
    sb.finish();
}
