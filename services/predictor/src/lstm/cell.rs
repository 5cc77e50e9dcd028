//! The LSTM cell shared by inference and training, and the allocation-free run-time step.
//!
//! The gate pre-activations z = W_ih·x + b_ih + W_hh·h + b_hh come from a matrix-vector
//! product at run time (`super::kernels`, packed weights in f32, f16 or int16) and from a GEMM
//! in training; what happens to them — the nonlinearities and the state update — is `cell`,
//! the same code on both paths. The run-time step compiles `cell` once more inside an
//! AVX-512 / AVX2 `#[target_feature]` wrapper (the same source, wider vectors, bit-identical
//! results: element-wise IEEE arithmetic, no reassociation).

use super::kernels::{Isa, Packed, ROUND_MAGIC, ROUND_MAGIC_BITS, Scratch};
use super::weights::LstmWeights;

/// e^x for f32, branch-free so the gate loops vectorise (libm's `expf` is a call per value,
/// which was a third of the run-time step). Cody–Waite reduction x = n·ln2 + r, |r| ≤ ln2/2,
/// a degree-6 Taylor polynomial for e^r (relative error < 2e-7), and 2^n put into the
/// exponent bits. Inputs are clamped to ±87, where f32 saturates anyway. n is rounded by
/// adding 1.5·2^23 (ties to even), not `f32::round`: on x86-64's baseline SSE2 `round` is a
/// libm call per value, which kept the loops scalar (6 µs of a 25 µs step).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 87.0);
    let t = x * std::f32::consts::LOG2_E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let e = (t.to_bits() as i32).wrapping_sub(ROUND_MAGIC_BITS) + 127;
    f32::from_bits((e as u32) << 23) * p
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
///
/// `inline(always)` so that the run-time step's `#[target_feature]` wrappers compile it with
/// their vector width.
#[inline(always)]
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

/// How the run-time step stores W_hh (W_ih, the biases and the head stay f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32, as trained.
    #[default]
    F32,
    /// IEEE half precision, converted to f32 on the fly: half the memory traffic of a step
    /// that is bound by cache bandwidth. Products and sums stay in f32.
    F16,
    /// int16 with one f32 scale per row (symmetric, max |w| ↦ 32767), multiplied by h as
    /// 16-bit fixed point; the sums are exact in i32 and scaled back to f32. f16's memory
    /// traffic with several times its accuracy, and no conversion: AVX-512 VNNI does 32
    /// multiply-adds per instruction (see `super::kernels`).
    I16,
}

impl Precision {
    /// Every precision.
    pub const ALL: [Precision; 3] = [Precision::F32, Precision::F16, Precision::I16];

    /// The name used in configs and reports (`f32`, `f16`, `i16`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
            Precision::I16 => "i16",
        }
    }
}

/// a·b with 16 independent partial sums, so that the loop vectorises without fast-math (a
/// single running sum is a chain of dependent adds: ~1 µs for the head's 700 products).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += x * y;
    }
    let mut w = 8;
    while w > 0 {
        for l in 0..w {
            acc[l] += acc[l + w];
        }
        w /= 2;
    }
    acc[0]
}

/// What follows the matrix product: `cell` on z, then the head out = W·h + b.
struct Finish<'a> {
    z: &'a mut [f32],
    c: &'a mut [f32],
    h: &'a mut [f32],
    tanh_c: &'a mut [f32],
    head_w: &'a [f32],
    head_b: &'a [f32],
    out: &'a mut [f32],
}

impl Finish<'_> {
    #[inline(always)]
    fn run_portable(self) {
        cell(self.z, self.c, self.h, self.tanh_c);
        let n = self.h.len();
        for (o, out) in self.out.iter_mut().enumerate() {
            *out = self.head_b[o] + dot(self.h, &self.head_w[o * n..(o + 1) * n]);
        }
    }

    /// # Safety
    /// The CPU has AVX-512 F/BW/DQ/VL, AVX2, FMA and F16C.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma,f16c")]
    unsafe fn run_avx512(self) {
        self.run_portable()
    }

    /// # Safety
    /// The CPU has AVX2, FMA and F16C.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn run_avx2(self) {
        self.run_portable()
    }

    /// Runs with the vector width of `isa` (the same code and results on each).
    fn run(self, isa: Isa) {
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `LstmStep` picks `isa` only among those `Isa::runs` confirmed.
            Isa::Avx512 => unsafe { self.run_avx512() },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx2 => unsafe { self.run_avx2() },
            _ => self.run_portable(),
        }
    }
}

/// The run-time predictor state: the packed weights (`super::kernels`), the head, the state
/// and every scratch buffer, allocated once. `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct LstmStep {
    input: usize,
    hidden: usize,
    output: usize,
    w: Packed,
    /// The matrix kernel.
    isa: Isa,
    /// The vector width of `cell` and the head (AVX-512 also where int16 lacks VNNI).
    cell_isa: Isa,
    scratch: Scratch,
    head_w: Vec<f32>,
    head_b: Vec<f32>,
    h: Vec<f32>,
    c: Vec<f32>,
    z: Vec<f32>,
    tanh_c: Vec<f32>,
    out: Vec<f32>,
}

impl LstmStep {
    /// Prepares the run-time form of `w` (packed, f32) with a zero state.
    pub fn new(w: &LstmWeights) -> Self {
        Self::with_precision(w, Precision::F32)
    }

    /// As `new`, storing W_hh in `precision`, with the fastest kernel this CPU runs.
    pub fn with_precision(w: &LstmWeights, precision: Precision) -> Self {
        Self::build(
            w,
            precision,
            Isa::best(precision),
            Isa::best(Precision::F32),
        )
    }

    /// As `with_precision` with the kernels of `isa` (matrix and cell), or `None` when this CPU
    /// cannot run them — for tests and benchmarks that compare kernels.
    pub fn with_kernel(w: &LstmWeights, precision: Precision, isa: Isa) -> Option<Self> {
        isa.runs(precision)
            .then(|| Self::build(w, precision, isa, isa))
    }

    fn build(w: &LstmWeights, precision: Precision, isa: Isa, cell_isa: Isa) -> Self {
        let packed = Packed::new(w, precision);
        let (i, h, o) = (w.input, w.hidden, w.output);
        LstmStep {
            input: i,
            hidden: h,
            output: o,
            scratch: packed.scratch(),
            z: vec![0.0; packed.z_len()],
            w: packed,
            isa,
            cell_isa,
            head_w: w.head_weight.clone(),
            head_b: w.head_bias.clone(),
            h: vec![0.0; h],
            c: vec![0.0; h],
            tanh_c: vec![0.0; h],
            out: vec![0.0; o],
        }
    }

    /// The weight precision.
    pub fn precision(&self) -> Precision {
        self.w.precision()
    }

    /// The matrix kernel in use.
    pub fn kernel(&self) -> Isa {
        self.isa
    }

    /// The parameter bytes one step reads: the packed matrix (`Packed::bytes`) and the head.
    /// Every step streams all of them, so this over the cache's read bandwidth is the step's
    /// physical floor.
    pub fn weight_bytes(&self) -> usize {
        self.w.bytes() + (self.head_w.len() + self.head_b.len()) * size_of::<f32>()
    }

    /// Zero state: the start of a trajectory.
    pub fn reset(&mut self) {
        self.h.iter_mut().for_each(|x| *x = 0.0);
        self.c.iter_mut().for_each(|x| *x = 0.0);
    }

    /// The hidden state h.
    pub fn h(&self) -> &[f32] {
        &self.h
    }

    /// The cell state c.
    pub fn c(&self) -> &[f32] {
        &self.c
    }

    /// Sets the state (h, c), e.g. a state handed over by another process.
    pub fn set_state(&mut self, h: &[f32], c: &[f32]) {
        let n = self.hidden;
        self.h.copy_from_slice(&h[..n]);
        self.c.copy_from_slice(&c[..n]);
    }

    /// One step: consumes input `x` (len I), updates the state, returns the head's outputs.
    pub fn step(&mut self, x: &[f32]) -> &[f32] {
        self.w.matvec(
            self.isa,
            &x[..self.input],
            &self.h,
            &mut self.scratch,
            &mut self.z,
        );
        Finish {
            z: &mut self.z[..4 * self.hidden],
            c: &mut self.c,
            h: &mut self.h,
            tanh_c: &mut self.tanh_c,
            head_w: &self.head_w,
            head_b: &self.head_b,
            out: &mut self.out,
        }
        .run(self.cell_isa);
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
        assert!(
            worst.0 < 5e-7 && worst.1 < 3e-7 && worst.2 < 5e-7,
            "{worst:?}"
        );
        assert!(exp(-200.0) >= 0.0 && exp(200.0).is_finite());
        assert_eq!(sigmoid(0.0), 0.5);
    }

    /// Random weights in PyTorch's initial range, plus a few large ones (trained matrices have
    /// outliers, which set the int16 row scales).
    fn weights(hidden: usize, seed: u64) -> LstmWeights {
        let mut w = LstmWeights::init(3, hidden, 2, seed);
        for (k, v) in w.weight_hh.iter_mut().enumerate() {
            if k % 97 == 5 {
                *v *= 6.0;
            }
        }
        w
    }

    fn lcg(s: &mut u64) -> f32 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn cell_and_head_are_bit_identical_on_every_isa() {
        let (h, o) = (37usize, 2usize);
        let mut s = 3u64;
        let z0: Vec<f32> = (0..4 * h).map(|_| 6.0 * lcg(&mut s)).collect();
        let c0: Vec<f32> = (0..h).map(|_| 2.0 * lcg(&mut s)).collect();
        let hw: Vec<f32> = (0..o * h).map(|_| lcg(&mut s)).collect();
        let hb = [0.25f32, -0.5];
        let run = |isa: Isa| {
            let (mut z, mut c, mut hh, mut t, mut out) = (
                z0.clone(),
                c0.clone(),
                vec![0f32; h],
                vec![0f32; h],
                vec![0f32; o],
            );
            Finish {
                z: &mut z,
                c: &mut c,
                h: &mut hh,
                tanh_c: &mut t,
                head_w: &hw,
                head_b: &hb,
                out: &mut out,
            }
            .run(isa);
            (z, c, hh, t, out)
        };
        let reference = run(Isa::Portable);
        for isa in Isa::available(Precision::F32) {
            assert!(
                run(isa) == reference,
                "{isa:?} differs from the portable cell"
            );
        }
    }

    /// z of every kernel of every precision against the portable kernel of that precision
    /// (1e-5 of Σ|w·h|: only the order of the f32 sums differs; int16's pair sums are exact)
    /// and each kernel against f64 with the unrounded weights: f32 1e-5, f16 2^-11 of Σ|w·h|
    /// (f16's relative rounding error), int16 the exact bound Σ_j s_r/2·|h_j| +
    /// |w_rj|/(2·32767) of rounding w to a multiple of its row scale s_r and h to one of
    /// 1/32767 (+ 1e-5 of Σ|w·h| for the f32 arithmetic), each + 1e-5 of Σ|w·h| for the
    /// kernel's order of sums. Every kernel this CPU runs is forced in turn.
    #[test]
    fn every_kernel_matches_the_portable_one_and_the_f32_reference() {
        for hidden in [5usize, 37, 350] {
            let w = weights(hidden, hidden as u64);
            let mut s = 11u64;
            let x = [3.7f32, -1.2, 0.4];
            let h: Vec<f32> = (0..hidden).map(|_| 0.999 * lcg(&mut s)).collect();
            let rows = 4 * hidden;
            let (mut exact, mut mag) = (vec![0f64; rows], vec![0f64; rows]);
            for r in 0..rows {
                let row = &w.weight_hh[r * hidden..(r + 1) * hidden];
                exact[r] = (w.bias_ih[r] + w.bias_hh[r]) as f64
                    + (0..3)
                        .map(|k| w.weight_ih[r * 3 + k] as f64 * x[k] as f64)
                        .sum::<f64>()
                    + row
                        .iter()
                        .zip(&h)
                        .map(|(a, b)| *a as f64 * *b as f64)
                        .sum::<f64>();
                mag[r] = 1.0
                    + (0..3)
                        .map(|k| (w.weight_ih[r * 3 + k] * x[k]).abs() as f64)
                        .sum::<f64>()
                    + row
                        .iter()
                        .zip(&h)
                        .map(|(a, b)| (a * b).abs() as f64)
                        .sum::<f64>();
            }
            for precision in Precision::ALL {
                let p = Packed::new(&w, precision);
                let mut scratch = p.scratch();
                let mut reference = vec![0f32; p.z_len()];
                p.matvec(Isa::Portable, &x, &h, &mut scratch, &mut reference);
                let mut bounds = vec![0f64; rows];
                for r in 0..rows {
                    let row = &w.weight_hh[r * hidden..(r + 1) * hidden];
                    bounds[r] = match precision {
                        Precision::F32 => 1e-5 * mag[r],
                        Precision::F16 => (0.5f64.powi(11) + 1e-5) * mag[r],
                        Precision::I16 => {
                            let s_r = row.iter().fold(0f32, |m, v| m.max(v.abs())) as f64 / 32767.0;
                            1e-5 * mag[r]
                                + row
                                    .iter()
                                    .zip(&h)
                                    .map(|(a, b)| {
                                        s_r / 2.0 * b.abs() as f64
                                            + a.abs() as f64 / (2.0 * 32767.0)
                                    })
                                    .sum::<f64>()
                        }
                    };
                }
                // Every kernel this CPU runs (AVX-512, AVX2, portable on this Xeon), each
                // against the f64 reference with the bound of its precision (+ 1e-5 of
                // Σ|w·h| for its own order of f32 sums) and against the portable kernel.
                for isa in Isa::available(precision) {
                    let mut z = vec![f32::NAN; p.z_len()];
                    p.matvec(isa, &x, &h, &mut scratch, &mut z);
                    for r in 0..rows {
                        let (err, bound) = ((z[r] as f64 - exact[r]).abs(), bounds[r]);
                        assert!(
                            err <= bound + 1e-5 * mag[r],
                            "{precision:?} {isa:?} H={hidden} row {r}: {} vs exact {}, bound {bound}",
                            z[r],
                            exact[r]
                        );
                        assert!(
                            ((z[r] - reference[r]).abs() as f64) <= 1e-5 * mag[r],
                            "{precision:?} {isa:?} H={hidden} row {r}: {} vs portable {}",
                            z[r],
                            reference[r]
                        );
                    }
                }
            }
        }
    }

    /// Whole steps along a trajectory: each kernel against the portable one of its precision
    /// (1e-4) and each reduced precision against f32 (f16 2e-3, int16 5e-4 on outputs of
    /// magnitude ≈ 0.1–1).
    #[test]
    fn steps_agree_across_kernels_and_stay_close_to_f32() {
        let w = weights(37, 5);
        let mut reference =
            LstmStep::with_kernel(&w, Precision::F32, Isa::Portable).expect("portable runs");
        let mut steps: Vec<(LstmStep, LstmStep)> = Vec::new();
        for precision in Precision::ALL {
            for isa in Isa::available(precision) {
                let portable =
                    LstmStep::with_kernel(&w, precision, Isa::Portable).expect("portable runs");
                steps.push((
                    LstmStep::with_kernel(&w, precision, isa).expect("available"),
                    portable,
                ));
            }
        }
        let mut worst = [0f32; 3];
        for k in 0..60 {
            let x = [k as f32 / 6.0, 8.0 - k as f32 / 10.0, 1.0];
            let want = reference.step(&x).to_vec();
            for (fast, portable) in steps.iter_mut() {
                let (a, b) = (fast.step(&x).to_vec(), portable.step(&x).to_vec());
                let p = fast.precision();
                for ((a, b), r) in a.iter().zip(&b).zip(&want) {
                    assert!(
                        (a - b).abs() < 1e-4,
                        "{p:?} {:?} kernel {a} vs portable {b}",
                        fast.kernel()
                    );
                    let i = Precision::ALL.iter().position(|q| *q == p).expect("listed");
                    worst[i] = worst[i].max((a - r).abs());
                }
            }
        }
        assert!(
            worst[0] < 1e-5 && worst[1] < 2e-3 && worst[2] < 5e-4,
            "worst |Δ| vs f32 (f32, f16, i16): {worst:?}"
        );
    }

    /// Counts the allocations of the current thread (tests run on threads of their own).
    struct Counting;

    thread_local! {
        static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }

    // SAFETY: every method forwards to the system allocator with the caller's arguments, so
    // it upholds `GlobalAlloc`'s contract exactly as `System` does; the counter is a
    // const-initialised thread-local without destructor, which never allocates.
    unsafe impl std::alloc::GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
            // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
            unsafe { std::alloc::System.alloc(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
            // SAFETY: forwarded unchanged; `ptr` came from `System` through `alloc`/`realloc`.
            unsafe { std::alloc::System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(
            &self,
            ptr: *mut u8,
            layout: std::alloc::Layout,
            new_size: usize,
        ) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
            // SAFETY: forwarded unchanged; the caller upholds `realloc`'s contract.
            unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
        }
    }

    #[global_allocator]
    static ALLOCATOR: Counting = Counting;

    #[test]
    fn the_step_allocates_nothing_with_any_kernel() {
        let w = weights(37, 4);
        for precision in Precision::ALL {
            for isa in Isa::available(precision) {
                let mut step = LstmStep::with_kernel(&w, precision, isa).expect("available");
                let before = ALLOCATIONS.with(|n| n.get());
                for k in 0..20 {
                    std::hint::black_box(step.step(&[k as f32 * 0.1, 0.5, 0.2]));
                }
                assert_eq!(
                    ALLOCATIONS.with(|n| n.get()),
                    before,
                    "{precision:?} {isa:?} allocated"
                );
            }
        }
    }

    #[test]
    fn set_state_reset_and_defaults() {
        let w = weights(37, 2);
        let mut a = LstmStep::with_precision(&w, Precision::I16);
        let h: Vec<f32> = (0..37).map(|k| (k as f32 * 0.3).sin() * 0.9).collect();
        let c: Vec<f32> = (0..37).map(|k| (k as f32 * 0.2).cos()).collect();
        a.set_state(&h, &c);
        assert_eq!((a.h(), a.c()), (&h[..], &c[..]));
        let first = a.step(&[0.1, 0.2, 0.3]).to_vec();
        a.set_state(&h, &c);
        assert_eq!(
            a.step(&[0.1, 0.2, 0.3]),
            &first[..],
            "deterministic from a given state"
        );
        a.reset();
        assert!(a.h().iter().chain(a.c()).all(|v| *v == 0.0));
        assert_eq!((a.outputs(), a.precision()), (2, Precision::I16));
        assert_eq!(
            Isa::best(Precision::F32),
            *Isa::available(Precision::F32)
                .first()
                .expect("portable at least")
        );
    }
}
