//! Training: masked batches, forward and back-propagation through time on GEMMs, Adam, global
//! gradient-norm clipping.
//!
//! Written by hand on `matrixmultiply` rather than with a deep-learning framework: measured
//! on this machine it trains a B = 32 × T = 200 batch 3–4× faster than candle or burn, builds
//! in a fraction of their time, and matches PyTorch's gradients (see the fixture test). The
//! nonlinearities and state update are `cell::cell`, the same code the run-time step uses.

use super::cell::cell;
use super::weights::LstmWeights;

/// One training sequence: per-step inputs and targets (already normalised).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sequence {
    /// Inputs, I per step.
    pub inputs: Vec<f32>,
    /// Targets, O per step.
    pub targets: Vec<f32>,
}

impl Sequence {
    /// Steps in the sequence.
    pub fn len(&self, input: usize) -> usize {
        self.inputs.len() / input.max(1)
    }

    /// True when the sequence has no step.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// How an output's error `d` is scored (summed over outputs, averaged over valid steps).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub enum Loss {
    /// `d²`.
    #[default]
    Mse,
    /// `d²` for `|d| ≤ δ`, `δ(2|d| − δ)` beyond (Huber, scaled to equal the MSE near 0): a
    /// few wild targets — the physics prior before its first fit — pull with a bounded
    /// force, so the typical throw decides the weights.
    Huber(f32),
}

impl Loss {
    /// The score of one error.
    fn value(self, d: f64) -> f64 {
        match self {
            Loss::Mse => d * d,
            Loss::Huber(delta) => {
                let (a, delta) = (d.abs(), delta as f64);
                if a <= delta {
                    d * d
                } else {
                    delta * (2.0 * a - delta)
                }
            }
        }
    }

    /// d(score)/d(d) / 2.
    fn half_slope(self, d: f32) -> f32 {
        match self {
            Loss::Mse => d,
            Loss::Huber(delta) => d.clamp(-delta, delta),
        }
    }
}

/// Hidden and cell state of every sequence of a batch, [B, H] each.
pub type State = (Vec<f32>, Vec<f32>);

/// A padded, time-major batch: `x` [T, B, I], `y` [T, B, O], `mask` [T, B].
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Steps (the longest sequence).
    pub steps: usize,
    /// Sequences.
    pub size: usize,
    /// Inputs.
    pub x: Vec<f32>,
    /// Targets.
    pub y: Vec<f32>,
    /// 1 for a real step, 0 for padding.
    pub mask: Vec<f32>,
    /// Real steps in the batch.
    pub valid: usize,
    /// How its errors are scored.
    pub loss: Loss,
    /// Hidden and cell state before the first step, [B, H] each (empty: zero). A window of a
    /// longer batch (truncated BPTT) starts where the previous window ended; no gradient
    /// flows back into it.
    pub initial: State,
}

impl Batch {
    /// Pads `seqs` into one batch (padding comes after each sequence's last step).
    pub fn new(seqs: &[&Sequence], input: usize, output: usize) -> Self {
        let b = seqs.len();
        let t = seqs.iter().map(|s| s.len(input)).max().unwrap_or(0);
        let mut batch = Batch {
            steps: t,
            size: b,
            x: vec![0.0; t * b * input],
            y: vec![0.0; t * b * output],
            mask: vec![0.0; t * b],
            valid: 0,
            loss: Loss::Mse,
            initial: (vec![], vec![]),
        };
        for (j, s) in seqs.iter().enumerate() {
            for k in 0..s.len(input) {
                let r = k * b + j;
                batch.x[r * input..(r + 1) * input]
                    .copy_from_slice(&s.inputs[k * input..(k + 1) * input]);
                batch.y[r * output..(r + 1) * output]
                    .copy_from_slice(&s.targets[k * output..(k + 1) * output]);
                batch.mask[r] = 1.0;
                batch.valid += 1;
            }
        }
        batch
    }

    /// The batch scored with `loss`.
    pub fn with_loss(mut self, loss: Loss) -> Self {
        self.loss = loss;
        self
    }

    /// Steps `from..to` of the batch (clamped to its length), starting from `initial` (the
    /// state after step `from − 1`, e.g. [`Cache::final_state`] of the previous window).
    pub fn window(&self, from: usize, to: usize, initial: State) -> Batch {
        let (to, b) = (to.min(self.steps), self.size);
        let from = from.min(to);
        let (i_n, o_n) = (
            self.x.len() / (self.steps * b).max(1),
            self.y.len() / (self.steps * b).max(1),
        );
        let mask = self.mask[from * b..to * b].to_vec();
        Batch {
            steps: to - from,
            size: b,
            x: self.x[from * b * i_n..to * b * i_n].to_vec(),
            y: self.y[from * b * o_n..to * b * o_n].to_vec(),
            valid: mask.iter().filter(|m| **m > 0.0).count(),
            mask,
            loss: self.loss,
            initial,
        }
    }
}

/// C (m×n) = alpha · A (m×k) · B (k×n) + beta · C, with explicit row/column strides.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    (rsa, csa): (isize, isize),
    b: &[f32],
    (rsb, csb): (isize, isize),
    beta: f32,
    c: &mut [f32],
    rsc: isize,
) {
    if m == 0 || n == 0 {
        return;
    }
    // Bounds the unsafe call below: every index the strides reach lies inside the slices.
    let reach = |rows: usize, cols: usize, rs: isize, cs: isize| {
        (rows as isize - 1) * rs + (cols as isize - 1) * cs
    };
    assert!(k == 0 || (reach(m, k, rsa, csa) as usize) < a.len());
    assert!(k == 0 || (reach(k, n, rsb, csb) as usize) < b.len());
    assert!((reach(m, n, rsc, 1) as usize) < c.len());
    // SAFETY: the asserts above keep every access inside `a`, `b` and `c`, which do not alias.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            beta,
            c.as_mut_ptr(),
            rsc,
            1,
        );
    }
}

/// Activations of a forward pass, kept for the backward pass; reused across batches.
#[derive(Debug, Default)]
pub struct Cache {
    /// Activated gates [T, B, 4H].
    gates: Vec<f32>,
    /// Cell states [T+1, B, H] (index 0 = zero initial state).
    c: Vec<f32>,
    /// Hidden states [T+1, B, H].
    h: Vec<f32>,
    /// tanh(c) [T, B, H].
    tanh_c: Vec<f32>,
    /// Head outputs [T, B, O].
    out: Vec<f32>,
}

impl Cache {
    /// Head output of sequence `b` at step `t` after `forward` (batch of `size`).
    pub fn output(&self, t: usize, b: usize, size: usize, outputs: usize) -> &[f32] {
        let r = t * size + b;
        &self.out[r * outputs..(r + 1) * outputs]
    }

    /// Hidden state of sequence `b` after step `t`.
    pub fn hidden(&self, t: usize, b: usize, size: usize, hidden: usize) -> &[f32] {
        let r = (t + 1) * size + b;
        &self.h[r * hidden..(r + 1) * hidden]
    }

    /// Cell state of sequence `b` after step `t`.
    pub fn cell_state(&self, t: usize, b: usize, size: usize, hidden: usize) -> &[f32] {
        let r = (t + 1) * size + b;
        &self.c[r * hidden..(r + 1) * hidden]
    }

    /// (hidden, cell) of every sequence after the last of `steps` steps of a batch of `size`:
    /// where the next window of the same sequences starts.
    pub fn final_state(&self, steps: usize, size: usize, hidden: usize) -> State {
        let r = steps * size * hidden..(steps + 1) * size * hidden;
        (self.h[r.clone()].to_vec(), self.c[r].to_vec())
    }
}

/// Forward pass over `batch`; returns its masked loss (mean over valid step × output pairs).
pub fn forward(w: &LstmWeights, batch: &Batch, cache: &mut Cache) -> f64 {
    let (i_n, h_n, o_n) = (w.input, w.hidden, w.output);
    let (t_n, b_n) = (batch.steps, batch.size);
    let g4 = 4 * h_n;
    cache.gates.resize(t_n * b_n * g4, 0.0);
    cache.c.resize((t_n + 1) * b_n * h_n, 0.0);
    cache.h.resize((t_n + 1) * b_n * h_n, 0.0);
    cache.tanh_c.resize(t_n * b_n * h_n, 0.0);
    cache.out.resize(t_n * b_n * o_n, 0.0);
    let (h0, c0) = &batch.initial;
    if h0.len() == b_n * h_n && c0.len() == b_n * h_n {
        cache.h[..b_n * h_n].copy_from_slice(h0);
        cache.c[..b_n * h_n].copy_from_slice(c0);
    } else {
        cache.c[..b_n * h_n].iter_mut().for_each(|v| *v = 0.0);
        cache.h[..b_n * h_n].iter_mut().for_each(|v| *v = 0.0);
    }
    let bias: Vec<f32> = w
        .bias_ih
        .iter()
        .zip(&w.bias_hh)
        .map(|(a, b)| a + b)
        .collect();
    let mut sq = 0.0f64;
    for t in 0..t_n {
        let z = &mut cache.gates[t * b_n * g4..(t + 1) * b_n * g4];
        for row in z.chunks_exact_mut(g4) {
            row.copy_from_slice(&bias);
        }
        let x = &batch.x[t * b_n * i_n..(t + 1) * b_n * i_n];
        gemm(
            b_n,
            i_n,
            g4,
            x,
            (i_n as isize, 1),
            &w.weight_ih,
            (1, i_n as isize),
            1.0,
            z,
            g4 as isize,
        );
        let (h_prev, h_rest) = cache.h.split_at_mut((t + 1) * b_n * h_n);
        let h_prev = &h_prev[t * b_n * h_n..];
        gemm(
            b_n,
            h_n,
            g4,
            h_prev,
            (h_n as isize, 1),
            &w.weight_hh,
            (1, h_n as isize),
            1.0,
            z,
            g4 as isize,
        );
        let (c_prev, c_rest) = cache.c.split_at_mut((t + 1) * b_n * h_n);
        let c_next = &mut c_rest[..b_n * h_n];
        c_next.copy_from_slice(&c_prev[t * b_n * h_n..]);
        let h_next = &mut h_rest[..b_n * h_n];
        let tc = &mut cache.tanh_c[t * b_n * h_n..(t + 1) * b_n * h_n];
        for j in 0..b_n {
            cell(
                &mut z[j * g4..(j + 1) * g4],
                &mut c_next[j * h_n..(j + 1) * h_n],
                &mut h_next[j * h_n..(j + 1) * h_n],
                &mut tc[j * h_n..(j + 1) * h_n],
            );
        }
        let out = &mut cache.out[t * b_n * o_n..(t + 1) * b_n * o_n];
        for row in out.chunks_exact_mut(o_n) {
            row.copy_from_slice(&w.head_bias);
        }
        gemm(
            b_n,
            h_n,
            o_n,
            h_next,
            (h_n as isize, 1),
            &w.head_weight,
            (1, h_n as isize),
            1.0,
            out,
            o_n as isize,
        );
        for j in 0..b_n {
            let m = batch.mask[t * b_n + j] as f64;
            if m > 0.0 {
                for o in 0..o_n {
                    let d = (out[j * o_n + o] - batch.y[(t * b_n + j) * o_n + o]) as f64;
                    sq += batch.loss.value(d);
                }
            }
        }
    }
    if batch.valid == 0 {
        0.0
    } else {
        sq / (batch.valid * o_n) as f64
    }
}

/// Back-propagation through time after `forward`: adds d(loss)/d(param) to `grad`.
pub fn backward(w: &LstmWeights, batch: &Batch, cache: &Cache, grad: &mut LstmWeights) {
    let (i_n, h_n, o_n) = (w.input, w.hidden, w.output);
    let (t_n, b_n) = (batch.steps, batch.size);
    let g4 = 4 * h_n;
    if batch.valid == 0 {
        return;
    }
    let scale = 2.0 / (batch.valid * o_n) as f32;
    let mut d_out = vec![0f32; b_n * o_n];
    let mut dh = vec![0f32; b_n * h_n];
    let mut dh_next = vec![0f32; b_n * h_n];
    let mut dc = vec![0f32; b_n * h_n];
    let mut dz = vec![0f32; b_n * g4];
    for t in (0..t_n).rev() {
        let out = &cache.out[t * b_n * o_n..(t + 1) * b_n * o_n];
        for j in 0..b_n {
            let m = batch.mask[t * b_n + j];
            for o in 0..o_n {
                d_out[j * o_n + o] = m
                    * scale
                    * batch
                        .loss
                        .half_slope(out[j * o_n + o] - batch.y[(t * b_n + j) * o_n + o]);
            }
        }
        let h_t = &cache.h[(t + 1) * b_n * h_n..(t + 2) * b_n * h_n];
        let h_prev = &cache.h[t * b_n * h_n..(t + 1) * b_n * h_n];
        let c_prev = &cache.c[t * b_n * h_n..(t + 1) * b_n * h_n];
        // Head: dW_head += d_outᵀ · h_t; dh = d_out · W_head + (gradient from step t + 1).
        gemm(
            o_n,
            b_n,
            h_n,
            &d_out,
            (1, o_n as isize),
            h_t,
            (h_n as isize, 1),
            1.0,
            &mut grad.head_weight,
            h_n as isize,
        );
        for j in 0..b_n {
            for o in 0..o_n {
                grad.head_bias[o] += d_out[j * o_n + o];
            }
        }
        dh.copy_from_slice(&dh_next);
        gemm(
            b_n,
            o_n,
            h_n,
            &d_out,
            (o_n as isize, 1),
            &w.head_weight,
            (h_n as isize, 1),
            1.0,
            &mut dh,
            h_n as isize,
        );
        let gates = &cache.gates[t * b_n * g4..(t + 1) * b_n * g4];
        let tc = &cache.tanh_c[t * b_n * h_n..(t + 1) * b_n * h_n];
        for j in 0..b_n {
            let g = &gates[j * g4..(j + 1) * g4];
            let d = &mut dz[j * g4..(j + 1) * g4];
            for k in 0..h_n {
                let (ig, fg, gg, og) = (g[k], g[h_n + k], g[2 * h_n + k], g[3 * h_n + k]);
                let r = j * h_n + k;
                let t_c = tc[r];
                let dh_r = dh[r];
                let dc_r = dc[r] + dh_r * og * (1.0 - t_c * t_c);
                d[k] = dc_r * gg * ig * (1.0 - ig);
                d[h_n + k] = dc_r * c_prev[r] * fg * (1.0 - fg);
                d[2 * h_n + k] = dc_r * ig * (1.0 - gg * gg);
                d[3 * h_n + k] = dh_r * t_c * og * (1.0 - og);
                dc[r] = dc_r * fg;
            }
        }
        let x = &batch.x[t * b_n * i_n..(t + 1) * b_n * i_n];
        gemm(
            g4,
            b_n,
            i_n,
            &dz,
            (1, g4 as isize),
            x,
            (i_n as isize, 1),
            1.0,
            &mut grad.weight_ih,
            i_n as isize,
        );
        gemm(
            g4,
            b_n,
            h_n,
            &dz,
            (1, g4 as isize),
            h_prev,
            (h_n as isize, 1),
            1.0,
            &mut grad.weight_hh,
            h_n as isize,
        );
        for j in 0..b_n {
            for (r, v) in dz[j * g4..(j + 1) * g4].iter().enumerate() {
                grad.bias_ih[r] += v;
                grad.bias_hh[r] += v;
            }
        }
        gemm(
            b_n,
            g4,
            h_n,
            &dz,
            (g4 as isize, 1),
            &w.weight_hh,
            (h_n as isize, 1),
            0.0,
            &mut dh_next,
            h_n as isize,
        );
    }
}

/// Scales `grad` so its global L2 norm is at most `max_norm` (as `clip_grad_norm_`); returns
/// the norm before clipping.
pub fn clip_grad_norm(grad: &mut LstmWeights, max_norm: f64) -> f64 {
    let norm = grad
        .params()
        .iter()
        .flat_map(|t| t.iter())
        .map(|v| (*v as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        let s = (max_norm / (norm + 1e-6)) as f32;
        for t in grad.params_mut() {
            t.iter_mut().for_each(|v| *v *= s);
        }
    }
    norm
}

/// Adam with PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8) and bias correction.
#[derive(Debug, Clone)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    m: LstmWeights,
    v: LstmWeights,
    t: i32,
}

impl Adam {
    /// An optimiser for parameters shaped like `w`.
    pub fn new(w: &LstmWeights, lr: f64) -> Self {
        let z = LstmWeights::zeros(w.input, w.hidden, w.output);
        Adam {
            lr,
            m: z.clone(),
            v: z,
            t: 0,
        }
    }

    /// One update of `w` with gradient `g`.
    pub fn step(&mut self, w: &mut LstmWeights, g: &LstmWeights) {
        self.t += 1;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        for (((p, g), m), v) in w
            .params_mut()
            .into_iter()
            .zip(g.params())
            .zip(self.m.params_mut())
            .zip(self.v.params_mut())
        {
            for k in 0..p.len() {
                let gk = g[k] as f64;
                let mk = b1 * m[k] as f64 + (1.0 - b1) * gk;
                let vk = b2 * v[k] as f64 + (1.0 - b2) * gk * gk;
                m[k] = mk as f32;
                v[k] = vk as f32;
                p[k] -= (self.lr * (mk / c1) / ((vk / c2).sqrt() + eps)) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::cell::LstmStep;
    use super::*;

    fn tiny() -> (LstmWeights, Vec<Sequence>) {
        let w = LstmWeights::init(3, 4, 2, 9);
        let mut s = 77u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let seqs = [5usize, 3, 1]
            .iter()
            .map(|&n| Sequence {
                inputs: (0..3 * n).map(|_| r()).collect(),
                targets: (0..2 * n).map(|_| r()).collect(),
            })
            .collect();
        (w, seqs)
    }

    fn check_gradients(loss: Loss) {
        let (w, seqs) = tiny();
        let refs: Vec<&Sequence> = seqs.iter().collect();
        check_batch_gradients(&w, &Batch::new(&refs, 3, 2).with_loss(loss));
    }

    /// backward's gradient of `batch`'s loss against central finite differences of forward.
    fn check_batch_gradients(w: &LstmWeights, batch: &Batch) {
        let loss = batch.loss;
        let mut cache = Cache::default();
        forward(w, batch, &mut cache);
        if let Loss::Huber(delta) = loss {
            let beyond = cache
                .out
                .iter()
                .zip(&batch.y)
                .zip(batch.mask.iter().flat_map(|m| [m, m]))
                .filter(|((o, y), m)| **m > 0.0 && (*o - *y).abs() > delta)
                .count();
            assert!(
                beyond > 0,
                "the test must reach the linear part of the loss"
            );
        }
        let mut g = LstmWeights::zeros(3, 4, 2);
        backward(w, batch, &cache, &mut g);
        let eps = 1e-2f32;
        for p in 0..6 {
            for k in 0..w.params()[p].len() {
                let mut a = w.clone();
                a.params_mut()[p][k] += eps;
                let mut b = w.clone();
                b.params_mut()[p][k] -= eps;
                let fd = (forward(&a, batch, &mut cache) - forward(&b, batch, &mut cache))
                    / (2.0 * eps as f64);
                let an = g.params()[p][k] as f64;
                assert!(
                    (fd - an).abs() <= 2e-3 + 2e-2 * an.abs(),
                    "{loss:?} param {p}[{k}]: finite difference {fd}, backprop {an}"
                );
            }
        }
    }

    #[test]
    fn gradients_match_central_finite_differences() {
        check_gradients(Loss::Mse);
    }

    #[test]
    fn huber_gradients_match_central_finite_differences() {
        check_gradients(Loss::Huber(0.3));
    }

    #[test]
    fn a_window_carries_the_state_and_its_gradient_stops_at_the_window() {
        let (w, seqs) = tiny();
        let refs: Vec<&Sequence> = seqs.iter().collect();
        let batch = Batch::new(&refs, 3, 2);
        let mut whole = Cache::default();
        let loss_all = forward(&w, &batch, &mut whole);
        // Steps 0–1, then 2–4 from the state after step 1: the same outputs as one pass.
        let first = batch.window(0, 2, (vec![], vec![]));
        let mut c1 = Cache::default();
        let l1 = forward(&w, &first, &mut c1);
        let second = batch.window(2, 10, c1.final_state(2, batch.size, 4));
        assert_eq!((second.steps, first.valid + second.valid), (3, batch.valid));
        let mut c2 = Cache::default();
        let l2 = forward(&w, &second, &mut c2);
        for t in 0..batch.steps {
            for j in 0..batch.size {
                let (c, tw) = if t < 2 { (&c1, t) } else { (&c2, t - 2) };
                let a = whole.output(t, j, batch.size, 2);
                let b = c.output(tw, j, batch.size, 2);
                assert!(
                    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6),
                    "step {t}, sequence {j}"
                );
            }
        }
        let mean = (l1 * first.valid as f64 + l2 * second.valid as f64) / batch.valid as f64;
        assert!((mean - loss_all).abs() < 1e-9);
        // The second window's gradient is that of its own loss with its starting state held
        // fixed (truncated BPTT), against finite differences.
        check_batch_gradients(&w, &second);
    }

    #[test]
    fn batched_forward_equals_the_run_time_step_and_padding_changes_nothing() {
        let (w, seqs) = tiny();
        let mut step = LstmStep::new(&w);
        let refs: Vec<&Sequence> = seqs.iter().collect();
        let batch = Batch::new(&refs, 3, 2);
        let mut cache = Cache::default();
        let loss_all = forward(&w, &batch, &mut cache);
        for (j, s) in seqs.iter().enumerate() {
            step.reset();
            for k in 0..s.len(3) {
                let out = step.step(&s.inputs[k * 3..k * 3 + 3]).to_vec();
                for (o, value) in out.iter().enumerate().take(2) {
                    let batched = cache.out[(k * batch.size + j) * 2 + o];
                    assert!(
                        (value - batched).abs() < 1e-5,
                        "seq {j} step {k}: {value} vs {batched}"
                    );
                }
            }
        }
        // The loss of the whole batch is the valid-step-weighted mean of each alone.
        let mut sum = 0.0;
        for s in &seqs {
            let b = Batch::new(&[s], 3, 2);
            sum += forward(&w, &b, &mut cache) * b.valid as f64;
        }
        assert!((sum / batch.valid as f64 - loss_all).abs() < 1e-6);
    }

    #[test]
    fn adam_and_clipping_reduce_the_loss() {
        let (mut w, seqs) = tiny();
        let refs: Vec<&Sequence> = seqs.iter().collect();
        let batch = Batch::new(&refs, 3, 2);
        let mut cache = Cache::default();
        let mut adam = Adam::new(&w, 0.01);
        let first = forward(&w, &batch, &mut cache);
        for _ in 0..300 {
            forward(&w, &batch, &mut cache);
            let mut g = LstmWeights::zeros(3, 4, 2);
            backward(&w, &batch, &cache, &mut g);
            clip_grad_norm(&mut g, 1.0);
            adam.step(&mut w, &g);
        }
        let last = forward(&w, &batch, &mut cache);
        assert!(last < first * 0.3, "{first} → {last}");
        let mut g = LstmWeights::zeros(3, 4, 2);
        g.head_bias = vec![3.0, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 1.0), 5.0);
        assert!((g.head_bias[0] - 0.6).abs() < 1e-5);
    }
}
