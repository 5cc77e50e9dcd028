//! The Rust LSTM against PyTorch: outputs, final states, loss and every gradient of a small
//! model, and one run-time step, from `tests/fixtures/lstm_small.safetensors` (made by
//! `tools/py/make_lstm_fixture.py` with PyTorch in float64). Tolerance 1e-5.

use evcatch_predictor::lstm::LstmWeights;
use evcatch_predictor::lstm::cell::LstmStep;
use evcatch_predictor::lstm::train::{Batch, Cache, Sequence, backward, forward};
use safetensors::SafeTensors;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/lstm_small.safetensors"
);
const TOL: f32 = 1e-5;

fn f32s(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st
        .tensor(name)
        .unwrap_or_else(|_| panic!("fixture lacks {name}"));
    t.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= TOL * (1.0 + w.abs()),
            "{what}[{k}]: rust {g}, pytorch {w}"
        );
    }
}

#[test]
fn forward_loss_states_and_gradients_match_pytorch() {
    let bytes = std::fs::read(FIXTURE).expect("fixture present");
    let st = SafeTensors::deserialize(&bytes).expect("fixture parses");
    let (h, i, o, b_n, t_n) = (5usize, 3usize, 2usize, 3usize, 7usize);
    let w = LstmWeights {
        input: i,
        hidden: h,
        output: o,
        weight_ih: f32s(&st, "lstm.weight_ih_l0"),
        weight_hh: f32s(&st, "lstm.weight_hh_l0"),
        bias_ih: f32s(&st, "lstm.bias_ih_l0"),
        bias_hh: f32s(&st, "lstm.bias_hh_l0"),
        head_weight: f32s(&st, "head.weight"),
        head_bias: f32s(&st, "head.bias"),
    };
    w.check().expect("shapes");
    let lengths: Vec<usize> = st
        .tensor("lengths")
        .expect("lengths")
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as usize)
        .collect();
    let (x, y) = (f32s(&st, "x"), f32s(&st, "y"));
    let seqs: Vec<Sequence> = (0..b_n)
        .map(|b| Sequence {
            inputs: x[b * t_n * i..(b * t_n + lengths[b]) * i].to_vec(),
            targets: y[b * t_n * o..(b * t_n + lengths[b]) * o].to_vec(),
        })
        .collect();
    let refs: Vec<&Sequence> = seqs.iter().collect();
    let batch = Batch::new(&refs, i, o);
    assert_eq!(batch.steps, t_n);
    let mut cache = Cache::default();
    let loss = forward(&w, &batch, &mut cache);
    close("loss", &[loss as f32], &f32s(&st, "loss"));
    let pred = f32s(&st, "pred");
    for b in 0..b_n {
        for t in 0..lengths[b] {
            close(
                &format!("pred[{b},{t}]"),
                cache.output(t, b, b_n, o),
                &pred[(b * t_n + t) * o..(b * t_n + t + 1) * o],
            );
        }
        close(
            &format!("h_final[{b}]"),
            cache.hidden(lengths[b] - 1, b, b_n, h),
            &f32s(&st, "h_final")[b * h..(b + 1) * h],
        );
        close(
            &format!("c_final[{b}]"),
            cache.cell_state(lengths[b] - 1, b, b_n, h),
            &f32s(&st, "c_final")[b * h..(b + 1) * h],
        );
    }
    let mut g = LstmWeights::zeros(i, h, o);
    backward(&w, &batch, &cache, &mut g);
    close(
        "grad weight_ih",
        &g.weight_ih,
        &f32s(&st, "grad.lstm.weight_ih_l0"),
    );
    close(
        "grad weight_hh",
        &g.weight_hh,
        &f32s(&st, "grad.lstm.weight_hh_l0"),
    );
    close(
        "grad bias_ih",
        &g.bias_ih,
        &f32s(&st, "grad.lstm.bias_ih_l0"),
    );
    close(
        "grad bias_hh",
        &g.bias_hh,
        &f32s(&st, "grad.lstm.bias_hh_l0"),
    );
    close(
        "grad head.weight",
        &g.head_weight,
        &f32s(&st, "grad.head.weight"),
    );
    close("grad head.bias", &g.head_bias, &f32s(&st, "grad.head.bias"));

    // The run-time step from a given state.
    let mut step = LstmStep::new(&w);
    step.set_state(&f32s(&st, "step.h0"), &f32s(&st, "step.c0"));
    let out = step.step(&f32s(&st, "step.x")).to_vec();
    close("step.out", &out, &f32s(&st, "step.out"));
    close("step.h1", step.h(), &f32s(&st, "step.h1"));
    close("step.c1", step.c(), &f32s(&st, "step.c1"));
}
