//! The LSTM cell shared by inference and training, and the allocation-free run-time step.
//!
//! The gate pre-activations z = W_ih·x + b_ih + W_hh·h + b_hh come from a matrix-vector
//! product at run time and from a GEMM in training; what happens to them — the nonlinearities
//! and the state update — is `cell`, the same code on both paths.

use super::weights::LstmWeights;

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Applies the gate nonlinearities to one unit block `z` = [i | f | g | o] (each `c.len()`
/// long) in place — sigmoid, sigmoid, tanh, sigmoid — then c ← f·c + i·g, h ← o·tanh(c), and
/// leaves tanh(c) in `tanh_c` (training needs it for the backward pass).
#[inline]
pub fn cell(z: &mut [f32], c: &mut [f32], h: &mut [f32], tanh_c: &mut [f32]) {
    let n = c.len();
    let (zi, rest) = z.split_at_mut(n);
    let (zf, rest) = rest.split_at_mut(n);
    let (zg, zo) = rest.split_at_mut(n);
    for k in 0..n {
        let i = sigmoid(zi[k]);
        let f = sigmoid(zf[k]);
        let g = zg[k].tanh();
        let o = sigmoid(zo[k]);
        zi[k] = i;
        zf[k] = f;
        zg[k] = g;
        zo[k] = o;
        let cn = f * c[k] + i * g;
        c[k] = cn;
        let t = cn.tanh();
        tanh_c[k] = t;
        h[k] = o * t;
    }
}

/// Rows of the fused matrix are padded to a multiple of this many f32 (one AVX register).
const LANES: usize = 8;

/// The run-time predictor state: fused weights [W_ih | W_hh], summed biases, the state and
/// every scratch buffer, allocated once. `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct LstmStep {
    input: usize,
    hidden: usize,
    output: usize,
    k: usize,
    w: Vec<f32>,
    b: Vec<f32>,
    head_w: Vec<f32>,
    head_b: Vec<f32>,
    v: Vec<f32>,
    c: Vec<f32>,
    z: Vec<f32>,
    tanh_c: Vec<f32>,
    out: Vec<f32>,
    dot: DotFn,
}

type DotFn = fn(&[f32], &[f32]) -> f32;

fn dot_portable(a: &[f32], b: &[f32]) -> f32 {
    // Eight independent partial sums so the compiler can vectorise without fast-math.
    let mut acc = [0f32; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for j in 0..LANES {
            acc[j] += ca[j] * cb[j];
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_avx2_impl(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len()) / LANES * LANES;
    // SAFETY (whole block): loads stay inside `a[..n]` and `b[..n]`; AVX2/FMA are enabled
    // for this function and the caller checked the CPU supports them.
    unsafe {
        let (mut s0, mut s1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        while i + 2 * LANES <= n {
            s0 = _mm256_fmadd_ps(_mm256_loadu_ps(a.as_ptr().add(i)), _mm256_loadu_ps(b.as_ptr().add(i)), s0);
            s1 = _mm256_fmadd_ps(_mm256_loadu_ps(a.as_ptr().add(i + LANES)), _mm256_loadu_ps(b.as_ptr().add(i + LANES)), s1);
            i += 2 * LANES;
        }
        if i < n {
            s0 = _mm256_fmadd_ps(_mm256_loadu_ps(a.as_ptr().add(i)), _mm256_loadu_ps(b.as_ptr().add(i)), s0);
        }
        let s = _mm256_add_ps(s0, s1);
        let hi = _mm256_extractf128_ps(s, 1);
        let lo = _mm256_castps256_ps128(s);
        let q = _mm_add_ps(hi, lo);
        let d = _mm_add_ps(q, _mm_movehl_ps(q, q));
        let e = _mm_add_ss(d, _mm_shuffle_ps(d, d, 1));
        _mm_cvtss_f32(e)
    }
}

#[cfg(target_arch = "x86_64")]
fn dot_avx2(a: &[f32], b: &[f32]) -> f32 {
    // SAFETY: selected only after `is_x86_feature_detected!` confirmed AVX2 and FMA.
    unsafe { dot_avx2_impl(a, b) }
}

/// The fastest dot product this CPU supports (runtime detection: the binary runs anywhere).
fn select_dot() -> DotFn {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        return dot_avx2;
    }
    dot_portable
}

impl LstmStep {
    /// Prepares the run-time form of `w` (fused, padded rows) with a zero state.
    pub fn new(w: &LstmWeights) -> Self {
        let (i, h, o) = (w.input, w.hidden, w.output);
        let k = (i + h).div_ceil(LANES) * LANES;
        let mut fused = vec![0f32; 4 * h * k];
        for r in 0..4 * h {
            fused[r * k..r * k + i].copy_from_slice(&w.weight_ih[r * i..(r + 1) * i]);
            fused[r * k + i..r * k + i + h].copy_from_slice(&w.weight_hh[r * h..(r + 1) * h]);
        }
        let b = w.bias_ih.iter().zip(&w.bias_hh).map(|(a, b)| a + b).collect();
        LstmStep {
            input: i,
            hidden: h,
            output: o,
            k,
            w: fused,
            b,
            head_w: w.head_weight.clone(),
            head_b: w.head_bias.clone(),
            v: vec![0.0; k],
            c: vec![0.0; h],
            z: vec![0.0; 4 * h],
            tanh_c: vec![0.0; h],
            out: vec![0.0; o],
            dot: select_dot(),
        }
    }

    /// Zero state: the start of a trajectory.
    pub fn reset(&mut self) {
        self.v.iter_mut().for_each(|x| *x = 0.0);
        self.c.iter_mut().for_each(|x| *x = 0.0);
    }

    /// The hidden state h.
    pub fn h(&self) -> &[f32] {
        &self.v[self.input..self.input + self.hidden]
    }

    /// The cell state c.
    pub fn c(&self) -> &[f32] {
        &self.c
    }

    /// Sets the state (h, c), e.g. a state handed over by another process.
    pub fn set_state(&mut self, h: &[f32], c: &[f32]) {
        let n = self.hidden;
        self.v[self.input..self.input + n].copy_from_slice(&h[..n]);
        self.c.copy_from_slice(&c[..n]);
    }

    /// One step: consumes input `x` (len I), updates the state, returns the head's outputs.
    pub fn step(&mut self, x: &[f32]) -> &[f32] {
        let (i, h) = (self.input, self.hidden);
        self.v[..i].copy_from_slice(&x[..i]);
        let dot = self.dot;
        for (r, z) in self.z.iter_mut().enumerate() {
            *z = dot(&self.w[r * self.k..(r + 1) * self.k], &self.v) + self.b[r];
        }
        let (_, rest) = self.v.split_at_mut(i);
        cell(&mut self.z, &mut self.c, &mut rest[..h], &mut self.tanh_c);
        let hv = &self.v[i..i + h];
        for (o, out) in self.out.iter_mut().enumerate() {
            *out = self.head_b[o] + hv.iter().zip(&self.head_w[o * h..(o + 1) * h]).map(|(a, b)| a * b).sum::<f32>();
        }
        &self.out
    }

    /// Outputs per step.
    pub fn outputs(&self) -> usize {
        self.output
    }
}
