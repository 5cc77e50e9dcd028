//! The LSTM cell shared by inference and training, and the allocation-free run-time step.
//!
//! The gate pre-activations z = W_ih·x + b_ih + W_hh·h + b_hh come from a matrix-vector
//! product at run time and from a GEMM in training; what happens to them — the nonlinearities
//! and the state update — is `cell`, the same code on both paths.

use super::weights::LstmWeights;

/// e^x for f32, branch-free so the gate loops vectorise (libm's `expf` is a call per value,
/// which was a third of the run-time step). Cody–Waite reduction x = n·ln2 + r, |r| ≤ ln2/2,
/// a degree-6 Taylor polynomial for e^r (relative error < 2e-7), and 2^n put into the
/// exponent bits. Inputs are clamped to ±87, where f32 saturates anyway.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 87.0);
    let n = (x * std::f32::consts::LOG2_E).round();
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    f32::from_bits(((n as i32 + 127) as u32) << 23) * p
}

/// The logistic function.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// tanh through e^{2x}: 1 − 2/(e^{2x} + 1) (absolute error < 3e-7).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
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
    // Separate straight loops over slices: each one vectorises.
    zi.iter_mut().for_each(|v| *v = sigmoid(*v));
    zf.iter_mut().for_each(|v| *v = sigmoid(*v));
    zg.iter_mut().for_each(|v| *v = tanh(*v));
    zo.iter_mut().for_each(|v| *v = sigmoid(*v));
    for k in 0..n {
        c[k] = zf[k] * c[k] + zi[k] * zg[k];
    }
    for k in 0..n {
        tanh_c[k] = tanh(c[k]);
    }
    for k in 0..n {
        h[k] = zo[k] * tanh_c[k];
    }
}

/// Rows of the fused matrix are padded to a multiple of this many f32 (one AVX register).
const LANES: usize = 8;

/// How the run-time step stores its fused weight matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32, as trained.
    #[default]
    F32,
    /// IEEE half precision, converted to f32 on the fly: half the memory traffic of a step
    /// that is bound by cache bandwidth. Products and sums stay in f32.
    F16,
}

#[derive(Debug, Clone)]
enum Fused {
    F32(Vec<f32>, DotFn),
    F16(Vec<u16>, DotF16Fn),
}

type DotF16Fn = fn(&[u16], &[f32]) -> f32;

fn dot_f16_portable(a: &[u16], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for j in 0..LANES {
            acc[j] += half::f16::from_bits(ca[j]).to_f32() * cb[j];
        }
    }
    acc.iter().sum()
}

/// The sum of the eight lanes of `v` (the end of every dot-product kernel).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn hsum(v: std::arch::x86_64::__m256) -> f32 {
    use std::arch::x86_64::*;
    let q = _mm_add_ps(_mm256_extractf128_ps(v, 1), _mm256_castps256_ps128(v));
    let d = _mm_add_ps(q, _mm_movehl_ps(q, q));
    _mm_cvtss_f32(_mm_add_ss(d, _mm_shuffle_ps(d, d, 1)))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn dot_f16_avx2_impl(a: &[u16], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len()) / LANES * LANES;
    // SAFETY (whole block): loads stay inside `a[..n]` and `b[..n]`; the features are enabled
    // for this function and the caller checked the CPU has them.
    unsafe {
        let (mut s0, mut s1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        while i + 2 * LANES <= n {
            let w0 = _mm256_cvtph_ps(_mm_loadu_si128(a.as_ptr().add(i).cast()));
            let w1 = _mm256_cvtph_ps(_mm_loadu_si128(a.as_ptr().add(i + LANES).cast()));
            s0 = _mm256_fmadd_ps(w0, _mm256_loadu_ps(b.as_ptr().add(i)), s0);
            s1 = _mm256_fmadd_ps(w1, _mm256_loadu_ps(b.as_ptr().add(i + LANES)), s1);
            i += 2 * LANES;
        }
        if i < n {
            let w0 = _mm256_cvtph_ps(_mm_loadu_si128(a.as_ptr().add(i).cast()));
            s0 = _mm256_fmadd_ps(w0, _mm256_loadu_ps(b.as_ptr().add(i)), s0);
        }
        hsum(_mm256_add_ps(s0, s1))
    }
}

/// Four rows at once (`w` holds rows r..r+4 of length `k`): eight independent FMA chains
/// hide the FMA latency that a single row's two chains cannot.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn dot4_f16_avx2_impl(w: &[u16], k: usize, b: &[f32], out: &mut [f32; 4]) {
    use std::arch::x86_64::*;
    let n = k.min(b.len()) / LANES * LANES;
    assert!(w.len() >= 3 * k + n && b.len() >= n);
    // SAFETY (whole block): the assert bounds every load (row j reads w[j·k .. j·k + n] and
    // b[..n]); the features are enabled here and were detected by the caller.
    unsafe {
        let mut acc = [_mm256_setzero_ps(); 8];
        let p = w.as_ptr();
        let mut i = 0;
        while i + 2 * LANES <= n {
            let v0 = _mm256_loadu_ps(b.as_ptr().add(i));
            let v1 = _mm256_loadu_ps(b.as_ptr().add(i + LANES));
            for j in 0..4 {
                let r = p.add(j * k + i);
                acc[2 * j] = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(r.cast())), v0, acc[2 * j]);
                acc[2 * j + 1] = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(r.add(LANES).cast())), v1, acc[2 * j + 1]);
            }
            i += 2 * LANES;
        }
        if i < n {
            let v0 = _mm256_loadu_ps(b.as_ptr().add(i));
            for j in 0..4 {
                let r = p.add(j * k + i);
                acc[2 * j] = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(r.cast())), v0, acc[2 * j]);
            }
        }
        for j in 0..4 {
            out[j] = hsum(_mm256_add_ps(acc[2 * j], acc[2 * j + 1]));
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn dot_f16_avx2(a: &[u16], b: &[f32]) -> f32 {
    // SAFETY: selected only after `is_x86_feature_detected!` confirmed AVX2, FMA and F16C.
    unsafe { dot_f16_avx2_impl(a, b) }
}

fn has_f16_simd() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("f16c")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn select_dot_f16() -> DotF16Fn {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") && std::is_x86_feature_detected!("f16c") {
        return dot_f16_avx2;
    }
    dot_f16_portable
}

/// The run-time predictor state: fused weights [W_ih | W_hh], summed biases, the state and
/// every scratch buffer, allocated once. `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct LstmStep {
    input: usize,
    hidden: usize,
    output: usize,
    k: usize,
    w: Fused,
    b: Vec<f32>,
    head_w: Vec<f32>,
    head_b: Vec<f32>,
    v: Vec<f32>,
    c: Vec<f32>,
    z: Vec<f32>,
    tanh_c: Vec<f32>,
    out: Vec<f32>,
    /// The four-row f16 kernel may run (AVX2 + FMA + F16C present).
    simd4: bool,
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
        hsum(_mm256_add_ps(s0, s1))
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
    /// Prepares the run-time form of `w` (fused, padded rows, f32) with a zero state.
    pub fn new(w: &LstmWeights) -> Self {
        Self::with_precision(w, Precision::F32)
    }

    /// As `new`, storing the fused matrix in `precision`.
    pub fn with_precision(w: &LstmWeights, precision: Precision) -> Self {
        let (i, h, o) = (w.input, w.hidden, w.output);
        let k = (i + h).div_ceil(LANES) * LANES;
        let mut fused = vec![0f32; 4 * h * k];
        for r in 0..4 * h {
            fused[r * k..r * k + i].copy_from_slice(&w.weight_ih[r * i..(r + 1) * i]);
            fused[r * k + i..r * k + i + h].copy_from_slice(&w.weight_hh[r * h..(r + 1) * h]);
        }
        let b = w.bias_ih.iter().zip(&w.bias_hh).map(|(a, b)| a + b).collect();
        let w_store = match precision {
            Precision::F32 => Fused::F32(fused, select_dot()),
            Precision::F16 => Fused::F16(fused.iter().map(|v| half::f16::from_f32(*v).to_bits()).collect(), select_dot_f16()),
        };
        LstmStep {
            input: i,
            hidden: h,
            output: o,
            k,
            w: w_store,
            b,
            head_w: w.head_weight.clone(),
            head_b: w.head_bias.clone(),
            v: vec![0.0; k],
            c: vec![0.0; h],
            z: vec![0.0; 4 * h],
            tanh_c: vec![0.0; h],
            out: vec![0.0; o],
            simd4: has_f16_simd(),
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
        let k = self.k;
        match &self.w {
            Fused::F32(w, dot) => {
                for (r, z) in self.z.iter_mut().enumerate() {
                    *z = dot(&w[r * k..(r + 1) * k], &self.v) + self.b[r];
                }
            }
            Fused::F16(w, dot) => {
                let rows = self.z.len();
                let mut r = 0;
                #[cfg(target_arch = "x86_64")]
                if self.simd4 {
                    let mut four = [0f32; 4];
                    while r + 4 <= rows {
                        // SAFETY: `simd4` is set only when AVX2, FMA and F16C were detected.
                        unsafe { dot4_f16_avx2_impl(&w[r * k..(r + 4) * k], k, &self.v, &mut four) };
                        for j in 0..4 {
                            self.z[r + j] = four[j] + self.b[r + j];
                        }
                        r += 4;
                    }
                }
                while r < rows {
                    self.z[r] = dot(&w[r * k..(r + 1) * k], &self.v) + self.b[r];
                    r += 1;
                }
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_sigmoid_and_tanh_match_libm() {
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for k in -20_000..=20_000 {
            let x = k as f32 * 0.004;
            let e = (exp(x) as f64 - (x as f64).exp()).abs() / (x as f64).exp();
            let s = (sigmoid(x) as f64 - 1.0 / (1.0 + (-(x as f64)).exp())).abs();
            let t = (tanh(x) as f64 - (x as f64).tanh()).abs();
            worst = (worst.0.max(e), worst.1.max(s), worst.2.max(t));
        }
        assert!(worst.0 < 5e-7 && worst.1 < 3e-7 && worst.2 < 5e-7, "{worst:?}");
        assert!(exp(-200.0) >= 0.0 && exp(200.0).is_finite());
        assert_eq!(sigmoid(0.0), 0.5);
    }

    #[test]
    fn the_portable_and_simd_dot_products_agree_and_f16_stays_close() {
        let w = LstmWeights::init(3, 37, 2, 5);
        let (mut a, mut b) = (LstmStep::new(&w), LstmStep::with_precision(&w, Precision::F16));
        let a_v: Vec<f32> = (0..48).map(|k| (k as f32 * 0.37).sin()).collect();
        let b_v: Vec<f32> = (0..48).map(|k| (k as f32 * 0.11).cos()).collect();
        assert!((dot_portable(&a_v, &b_v) - select_dot()(&a_v, &b_v)).abs() < 1e-5);
        let h: Vec<u16> = a_v.iter().map(|v| half::f16::from_f32(*v).to_bits()).collect();
        assert!((dot_f16_portable(&h, &b_v) - select_dot_f16()(&h, &b_v)).abs() < 1e-5);
        let mut one_row = b.clone();
        one_row.simd4 = false;
        for k in 0..50 {
            let x = [k as f32 / 50.0, 0.5, 0.03];
            let (oa, ob) = (a.step(&x).to_vec(), b.step(&x).to_vec());
            let oc = one_row.step(&x).to_vec();
            for (p, q) in ob.iter().zip(&oc) {
                assert!((p - q).abs() < 1e-5, "four-row kernel {p} vs one-row {q}");
            }
            for (p, q) in oa.iter().zip(&ob) {
                assert!((p - q).abs() < 2e-3, "f16 drifted: {p} vs {q}");
            }
        }
    }
}
