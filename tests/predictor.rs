//! The predictor as a process: exactly one prediction per valid track sample, in order,
//! tagged with its generation and model.

use crate::harness::Sandbox;
use ipc_schema::channels::Predictions;
use std::time::{Duration, Instant};

/// Runs a predictor service (generation 4) with `config` beside the sandbox's, publishes the
/// 60-sample test pattern, and returns every prediction that came back.
fn predictions_of(config: &str) -> Vec<ipc_schema::Prediction> {
    let mut sb = Sandbox::new(config);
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
    drop(preds);
    drop(ipc);
    sb.finish();
    got
}

/// Exactly one prediction per sample, in order, tagged with the generation.
fn check_order(got: &[ipc_schema::Prediction]) {
    assert_eq!(got.len(), 60, "exactly one prediction per sample");
    for (i, p) in got.iter().enumerate() {
        assert_eq!(p.track_sequence, i as u64);
        assert_eq!(p.sequence, i as u64);
        assert_eq!(p.trajectory_id, i as u32 / 10 + 1);
        assert_eq!(p.generation, 4);
        assert!(p.y_f_px.is_finite(), "{p:?}");
        assert_eq!(p.stamp.data_time_us, 1_000_000 + 1_000 * i as i64);
    }
}

#[test]
fn one_prediction_per_track_sample_in_order() {
    let got = predictions_of("");
    check_order(&got);
    assert!(
        got.iter().all(|p| p.model_id == 0),
        "the physics baseline has no weights"
    );
}

/// The shipped physics-informed model runs as a service like any model: the physics inside it
/// steps on the same samples, its answers carry the model's id, and the pattern's samples of
/// other samplings than its own are refused (counted and skipped), not answered.
#[test]
fn the_physics_informed_model_answers_its_samplings_samples_as_a_service() {
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/events-pi.safetensors"
    );
    let got = predictions_of(&format!("[predictor]\nmodel = \"{model}\"\n"));
    let events = ipc_schema::Sampling::Events as u8;
    // The pattern's sample i is sampled with code i mod 6 (tools/src/pattern.rs).
    let expected: Vec<u64> = (0..60).filter(|&i| (i % 6) as u8 == events).collect();
    assert!(!expected.is_empty());
    let answered: Vec<u64> = got.iter().map(|p| p.track_sequence).collect();
    assert_eq!(
        answered, expected,
        "one answer per `events` sample, in order"
    );
    for p in &got {
        assert_eq!(p.generation, 4);
        assert!(p.model_id != 0, "the model's id: {p:?}");
        assert!(p.y_f_px.is_finite(), "{p:?}");
    }
}

/// `[predictor.per_sampling]` as a service: with the tracker at 10 Hz the service runs the
/// entry's model, not `model` (physics, which would answer every sample), so only the
/// pattern's 10 Hz samples are answered, with the model's id.
#[test]
fn the_per_sampling_model_of_the_trackers_sampling_is_the_one_served() {
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/events10hz-pi.safetensors"
    );
    let got = predictions_of(&format!(
        "[tracker]\nsampling = \"events10hz\"\n[predictor]\nmodel = \"physics\"\n[predictor.per_sampling]\nevents10hz = \"{model}\"\n"
    ));
    let ten = ipc_schema::Sampling::Events10Hz as u8;
    let expected: Vec<u64> = (0..60).filter(|&i| (i % 6) as u8 == ten).collect();
    assert!(!expected.is_empty());
    let answered: Vec<u64> = got.iter().map(|p| p.track_sequence).collect();
    assert_eq!(answered, expected, "one answer per 10 Hz sample, in order");
    assert!(got.iter().all(|p| p.model_id != 0), "the model's id");
}
