//! The reduced precisions against f32 on the shipped models (`models/*.safetensors`), along
//! realistic tracks: simulated throws run through the real tracker (four per sampling), or
//! the `evcatch dataset` CSVs in `$EVCATCH_PRECISION_DATA` (e.g. `/tmp/ds/test`) when set.
//! Differences are of the de-normalised outputs: rows still to travel (px) and time still to
//! go (µs). Run with `--nocapture` to see the table.

use evcatch_camera::CameraConfig;
use evcatch_pipeline::dataset::simulate;
use evcatch_predictor::accuracy;
use evcatch_predictor::encoder::Encoder;
use evcatch_predictor::labelled::{Labelled, read_csv};
use evcatch_predictor::lstm::cell::{LstmStep, Precision};
use evcatch_predictor::lstm::kernels::Isa;
use evcatch_predictor::lstm_predictor::LstmPredictor;
use evcatch_predictor::model::Model;
use evcatch_tracker::TrackerConfig;
use ipc_schema::Sampling;
use std::path::Path;

const MODELS: [&str; 3] = ["events", "events33hz", "events10hz"];
/// The file suffixes of the two learned kinds: the seed's plain LSTM, the physics-informed one.
const KINDS: [&str; 2] = ["", "-pi"];
const SAMPLINGS: [Sampling; 3] = [Sampling::Events, Sampling::Events33Hz, Sampling::Events10Hz];

/// Worst and mean |Δ| against f32 over every step of every track.
#[derive(Debug, Default, Clone, Copy)]
struct Diff {
    steps: usize,
    max_px: f64,
    sum_px: f64,
    max_us: f64,
    sum_us: f64,
}

fn tracks() -> Vec<Vec<Labelled>> {
    match std::env::var("EVCATCH_PRECISION_DATA") {
        Ok(dir) => SAMPLINGS
            .iter()
            .map(|s| {
                read_csv(&Path::new(&dir).join(format!("{}.csv", s.as_str()))).expect("dataset CSV")
            })
            .collect(),
        Err(_) => simulate(
            &CameraConfig::default(),
            &evcatch_geometry::SetupConfig::default(),
            &TrackerConfig::default(),
            &SAMPLINGS,
            7,
            4,
            |_| {},
        )
        .expect("simulates"),
    }
}

#[test]
fn reduced_precisions_stay_within_half_a_pixel_and_half_a_millisecond_of_f32_on_the_shipped_models()
{
    let sets = tracks();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models");
    for ((model_name, items), kind) in MODELS
        .iter()
        .zip(&sets)
        .flat_map(|m| KINDS.iter().map(move |k| (m, k)))
    {
        let name = format!("{model_name}{kind}");
        let path = Path::new(dir).join(format!("{name}.safetensors"));
        let Ok(model) = Model::load(&path) else {
            eprintln!("{}: not present, skipped", path.display());
            continue;
        };
        let mut enc = Encoder::new(&model.meta);
        let mut reference = LstmStep::with_precision(&model.weights, Precision::F32);
        // Every kernel of each reduced precision that this CPU runs (forced in turn).
        let mut reduced: Vec<(LstmStep, Diff)> = [Precision::F16, Precision::I16]
            .into_iter()
            .flat_map(|p| Isa::available(p).into_iter().map(move |isa| (p, isa)))
            .filter_map(|(p, isa)| LstmStep::with_kernel(&model.weights, p, isa))
            .map(|s| (s, Diff::default()))
            .collect();
        for l in items {
            reference.reset();
            enc.reset();
            reduced.iter_mut().for_each(|(s, _)| s.reset());
            for (k, s) in l.samples.iter().enumerate() {
                let mut s = *s;
                if k == 0 {
                    s.dt_us = 0;
                }
                // One encoding (and physics step) per sample, decoded for each step's output.
                let x = enc.encode(&s);
                let x = &x[..enc.inputs()];
                let want = enc.decode(reference.step(x), &s);
                for (step, d) in reduced.iter_mut() {
                    let got = enc.decode(step.step(x), &s);
                    let px = (got.y_f_px - want.y_f_px).abs();
                    let us = (got.t_f_us - want.t_f_us).abs() as f64;
                    d.steps += 1;
                    d.max_px = d.max_px.max(px);
                    d.sum_px += px;
                    d.max_us = d.max_us.max(us);
                    d.sum_us += us;
                }
            }
        }
        for (step, d) in &reduced {
            let p = step.precision();
            let acc = |p: Precision| {
                accuracy::measure(&mut LstmPredictor::with_precision(model.clone(), p), items)
            };
            let (a32, ap) = (acc(Precision::F32), acc(p));
            eprintln!(
                "{name:<11} {:<3} {:<8} vs f32 over {} steps of {} tracks: |Δy| max {:.4} px mean {:.4} px, |Δt| max {:.1} µs mean {:.1} µs; \
                 mean |ŷ_F − y_F| at 25/50/75/90 %: f32 {:.2?} px, {} {:.2?} px; |t̂_F − t_F| f32 {:.2?} ms, {} {:.2?} ms",
                p.name(),
                step.kernel().name(),
                d.steps,
                items.len(),
                d.max_px,
                d.sum_px / d.steps.max(1) as f64,
                d.max_us,
                d.sum_us / d.steps.max(1) as f64,
                a32.y_error_px,
                p.name(),
                ap.y_error_px,
                a32.t_error_ms,
                p.name(),
                ap.t_error_ms,
            );
            assert!(
                d.max_px < 0.5 && d.max_us < 500.0,
                "{name} {p:?} {:?} drifts from f32: {d:?}",
                step.kernel()
            );
        }
    }
}
