//! The run-time step's gate pre-activations z = W_hh·h + W_ih·x + b_ih + b_hh: the weights
//! packed once for streaming, a portable kernel for every precision and x86-64 kernels
//! (AVX2, AVX-512) chosen at run time.
//!
//! Layout. The 4H rows are cut into blocks of [`ROWS`] = 16 (one 512-bit register of f32 or
//! i32 lanes; the last block is padded with zero rows) and [`BLOCKS`] = 4 blocks make a group.
//! Within a group W_hh is stored column by column — column j of block 0, of block 1, … — so a
//! kernel reads the matrix front to back exactly once, multiplies each column by a broadcast
//! h[j] and keeps one row per lane: no horizontal sums, no gather. int16 stores two columns per
//! lane (16 rows × 2 columns = one 64-byte line, the operand of `vpdpwssd`). Every line is
//! 64-byte aligned. The input columns W_ih, the summed biases and the int16 row scales stay
//! f32, per block, and enter at the start or the end of the group's pass: the input
//! projection and the biases are fused into the one pass over the matrix.
//!
//! int16. W_hh is stored as q = round(W/s) with a per-row scale s = max|W_row|/Q (Q = 32767,
//! less for a row whose Σ|q| would let a partial sum below leave i32), and h enters as 16-bit
//! fixed point scaled per step, h_q = round(h · 32767/max|h|), split into a signed high byte
//! and an unsigned low byte: h_q = 256·hi + lo. The two partial sums Σ q·hi and Σ q·lo are
//! exact in i32 (every kernel gets the same integers; AVX-512 VNNI `vpdpwssd` does 32
//! multiply-adds per instruction), and z = base + s·max|h|/32767 · (256·Σ q·hi + Σ q·lo) in
//! f32. The split keeps h at full 16-bit resolution although Σ q·h_q would not fit in i32.
//! AVX2 has no VNNI, and there the split doubled the multiply-adds (the slowest quantised
//! kernel on an AVX2-only AMD EPYC, issue 18): its kernel multiplies the whole h_q pairs with
//! `vpmaddwd` (each pair sum q·h_q + q'·h_q' is exact in i32) and accumulates in f32.
//! On the shipped models h's rounding is the larger part of the error; the per-step scale
//! (h rarely reaches ±1) cuts the worst output error 2–5× against a fixed 1/32767.

use super::cell::Precision;
use super::weights::LstmWeights;

/// Rows per block: one 512-bit register of f32 or i32.
pub const ROWS: usize = 16;
/// Blocks per group: the rows a kernel carries through one pass over its columns.
pub const BLOCKS: usize = 4;
/// Rows per group.
const GROUP: usize = ROWS * BLOCKS;
/// 1.5 · 2^23: adding it to an f32 of magnitude < 2^22 rounds it to an integer (ties to
/// even), which then sits in the low mantissa bits — a rounding that vectorises on every
/// target (SSE2 has no `roundps`; `f32::round` would be a libm call per value there).
pub const ROUND_MAGIC: f32 = 12_582_912.0;
/// The bits of `ROUND_MAGIC`: subtracting them from the bits of `v + ROUND_MAGIC` leaves the
/// rounded integer.
pub const ROUND_MAGIC_BITS: i32 = 0x4B40_0000;

/// The instruction set a kernel is written for. Every one computes the same function; the
/// portable one runs everywhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Plain Rust that the compiler vectorises for the build target (SSE2, NEON, …).
    Portable,
    /// x86-64 AVX2 + FMA + F16C.
    Avx2,
    /// x86-64 AVX-512 (F, BW, DQ, VL; VNNI for int16).
    Avx512,
}

impl Isa {
    /// The kernels this CPU can run for `precision`, fastest first (the last is `Portable`).
    pub fn available(precision: Precision) -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Portable]
            .into_iter()
            .filter(|isa| isa.runs(precision))
            .collect()
    }

    /// The fastest kernel this CPU can run for `precision`.
    pub fn best(precision: Precision) -> Isa {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .find(|isa| isa.runs(precision))
            .unwrap_or(Isa::Portable)
    }

    /// Whether this CPU has what the `precision` kernel of this family needs (runtime
    /// detection: one binary runs anywhere).
    pub fn runs(self, precision: Precision) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::is_x86_feature_detected!("avx2")
                    && std::is_x86_feature_detected!("fma")
                    && std::is_x86_feature_detected!("f16c")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                Isa::Avx2.runs(precision)
                    && std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512dq")
                    && std::is_x86_feature_detected!("avx512vl")
                    && (precision != Precision::I16 || std::is_x86_feature_detected!("avx512vnni"))
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => {
                let _ = precision;
                false
            }
        }
    }

    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// One 64-byte aligned cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([u8; 64]);

/// Element types for which every bit pattern is a valid value and whose alignment divides 64.
trait Plain: Copy {}
impl Plain for f32 {}
impl Plain for u16 {}
impl Plain for i16 {}

/// Zero-initialised bytes in whole aligned lines, viewed as a slice of a `Plain` type.
#[derive(Clone)]
struct Lines(Vec<Line>);

impl std::fmt::Debug for Lines {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Lines({} × 64 bytes)", self.0.len())
    }
}

impl Lines {
    fn zeroed(bytes: usize) -> Self {
        Lines(vec![Line([0; 64]); bytes.div_ceil(64)])
    }

    fn view<T: Plain>(&self) -> &[T] {
        let n = self.0.len() * 64 / size_of::<T>();
        // SAFETY: the lines are initialised memory of exactly n·size_of::<T>() bytes, aligned
        // to 64 ≥ align_of::<T>(); every bit pattern is a valid `T` (`Plain`); the slice
        // borrows `self`, so the memory outlives it and is not mutated meanwhile.
        unsafe { std::slice::from_raw_parts(self.0.as_ptr().cast::<T>(), n) }
    }

    fn view_mut<T: Plain>(&mut self) -> &mut [T] {
        let n = self.0.len() * 64 / size_of::<T>();
        // SAFETY: as in `view`; the mutable borrow of `self` makes the slice the only access.
        unsafe { std::slice::from_raw_parts_mut(self.0.as_mut_ptr().cast::<T>(), n) }
    }
}

/// Per-step scratch of the int16 kernels: the high and low parts of h_q, two columns per
/// u32 (the broadcast operands of `vpdpwssd` / `vpmaddwd`).
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    pairs: Vec<u32>,
}

/// W_hh, W_ih and the biases packed for the run-time step (see the module documentation).
#[derive(Debug, Clone)]
pub struct Packed {
    precision: Precision,
    input: usize,
    hidden: usize,
    /// Columns of W_hh as stored: H, rounded up to a multiple of 2 for int16.
    cols: usize,
    groups: usize,
    w: Lines,
    /// Per block of 16 rows: the summed biases, then W_ih[:, k] for every input k, then the
    /// int16 row scale s (1 for the float precisions): `input + 2` runs of 16 f32.
    head: Vec<f32>,
}

/// h_q = round(h/max|h| · H_SCALE).
const H_SCALE: f32 = 32767.0;

impl Packed {
    /// Packs `w` in `precision`.
    pub fn new(w: &LstmWeights, precision: Precision) -> Self {
        let (input, hidden) = (w.input, w.hidden);
        let rows = 4 * hidden;
        let groups = rows.div_ceil(GROUP);
        let cols = if precision == Precision::I16 {
            hidden.div_ceil(2) * 2
        } else {
            hidden
        };
        let fields = input + 2;
        let mut head = vec![0f32; groups * BLOCKS * fields * ROWS];
        for r in 0..rows {
            let at = |f: usize| ((r / ROWS) * fields + f) * ROWS + r % ROWS;
            head[at(0)] = w.bias_ih[r] + w.bias_hh[r];
            for k in 0..input {
                head[at(1 + k)] = w.weight_ih[r * input + k];
            }
            head[at(fields - 1)] = 1.0;
        }
        let elem = if precision == Precision::F32 { 4 } else { 2 };
        let mut lines = Lines::zeroed(groups * GROUP * cols * elem);
        let float_at = |r: usize, j: usize| {
            (((r / GROUP) * cols + j) * BLOCKS + (r % GROUP) / ROWS) * ROWS + r % ROWS
        };
        match precision {
            Precision::F32 => {
                let v = lines.view_mut::<f32>();
                for r in 0..rows {
                    for j in 0..hidden {
                        v[float_at(r, j)] = w.weight_hh[r * hidden + j];
                    }
                }
            }
            Precision::F16 => {
                let v = lines.view_mut::<u16>();
                for r in 0..rows {
                    for j in 0..hidden {
                        v[float_at(r, j)] =
                            half::f16::from_f32(w.weight_hh[r * hidden + j]).to_bits();
                    }
                }
            }
            Precision::I16 => {
                let v = lines.view_mut::<i16>();
                let pairs = cols / 2;
                for r in 0..rows {
                    let row = &w.weight_hh[r * hidden..(r + 1) * hidden];
                    let (s, q) = quantise_row(row);
                    for (j, q) in q.enumerate() {
                        let line = ((r / GROUP) * pairs + j / 2) * BLOCKS + (r % GROUP) / ROWS;
                        v[(line * ROWS + r % ROWS) * 2 + j % 2] = q;
                    }
                    head[((r / ROWS) * fields + fields - 1) * ROWS + r % ROWS] = s;
                }
            }
        }
        Packed {
            precision,
            input,
            hidden,
            cols,
            groups,
            w: lines,
            head,
        }
    }

    /// The weight precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The bytes a kernel reads per call: the packed W_hh (padding included) and the f32
    /// head runs (biases, W_ih, scales).
    pub fn bytes(&self) -> usize {
        self.w.0.len() * 64 + self.head.len() * size_of::<f32>()
    }

    /// The length `z` must have: 4H rounded up to whole groups (the tail rows are padding).
    pub fn z_len(&self) -> usize {
        self.groups * GROUP
    }

    /// Scratch sized for this matrix (empty for the float precisions).
    pub fn scratch(&self) -> Scratch {
        if self.precision == Precision::I16 {
            Scratch {
                pairs: vec![0; self.cols],
            }
        } else {
            Scratch::default()
        }
    }

    /// z = W_hh·h + W_ih·x + b for input `x` (len I) and state `h` (len H), with the `isa`
    /// kernel, into `z` (len `z_len()`). Allocates nothing.
    ///
    /// # Panics
    /// If a slice is too short, `scratch` is not this matrix's, or this CPU cannot run `isa`
    /// (checked once per call: a cached detection, a few loads).
    pub fn matvec(&self, isa: Isa, x: &[f32], h: &[f32], scratch: &mut Scratch, z: &mut [f32]) {
        assert!(
            x.len() >= self.input && h.len() >= self.hidden && z.len() >= self.z_len(),
            "matvec: slice too short"
        );
        if self.precision == Precision::I16 {
            assert!(scratch.pairs.len() >= self.cols, "matvec: foreign scratch");
        }
        assert!(
            isa.runs(self.precision),
            "matvec: this CPU cannot run the {} kernel",
            isa.name()
        );
        let h = &h[..self.hidden];
        match (isa, self.precision) {
            (Isa::Portable, Precision::F32) => {
                self.float_portable(self.w.view::<f32>(), |v| v, x, h, z)
            }
            (Isa::Portable, Precision::F16) => {
                self.float_portable(self.w.view::<u16>(), f16_to_f32, x, h, z)
            }
            (Isa::Portable, Precision::I16) => self.i16_portable(x, h, &mut scratch.pairs, z),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `isa.runs` confirmed AVX2, FMA and F16C; the lengths were checked above.
            (Isa::Avx2, Precision::F32) => unsafe { x86::float_avx2::<false>(self, x, h, z) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Isa::Avx2, Precision::F16) => unsafe { x86::float_avx2::<true>(self, x, h, z) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Isa::Avx2, Precision::I16) => unsafe {
                x86::i16_avx2(self, x, h, &mut scratch.pairs, z)
            },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `isa.runs` confirmed AVX-512 F/BW/DQ/VL (and AVX2, FMA, F16C); lengths checked.
            (Isa::Avx512, Precision::F32) => unsafe { x86::float_avx512::<false>(self, x, h, z) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Isa::Avx512, Precision::F16) => unsafe { x86::float_avx512::<true>(self, x, h, z) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above, and `isa.runs` confirmed AVX-512 VNNI for int16.
            (Isa::Avx512, Precision::I16) => unsafe {
                x86::i16_avx512(self, x, h, &mut scratch.pairs, z)
            },
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("only the portable kernel runs on this architecture"),
        }
    }

    /// The f32 start of block `blk`: bias + W_ih·x.
    #[inline(always)]
    fn base(&self, blk: usize, x: &[f32], out: &mut [f32; ROWS]) {
        let f = self.input + 2;
        let hd = &self.head[blk * f * ROWS..(blk + 1) * f * ROWS];
        out.copy_from_slice(&hd[..ROWS]);
        for (k, xk) in x[..self.input].iter().enumerate() {
            let col = &hd[(1 + k) * ROWS..(2 + k) * ROWS];
            for l in 0..ROWS {
                out[l] += col[l] * xk;
            }
        }
    }

    /// The int16 scale run of block `blk`.
    #[inline(always)]
    fn scale(&self, blk: usize) -> &[f32] {
        let f = self.input + 2;
        &self.head[(blk * f + f - 1) * ROWS..(blk * f + f) * ROWS]
    }

    /// Two blocks at a time: 32 accumulators fit the 16 SSE2 or 32 NEON registers.
    fn float_portable<T: Plain>(
        &self,
        w: &[T],
        to_f32: impl Fn(T) -> f32,
        x: &[f32],
        h: &[f32],
        z: &mut [f32],
    ) {
        let per_group = self.cols * BLOCKS;
        let (lanes, _) = w.as_chunks::<ROWS>();
        for g in 0..self.groups {
            let (cols, _) = lanes[g * per_group..(g + 1) * per_group].as_chunks::<BLOCKS>();
            for pair in 0..BLOCKS / 2 {
                let mut acc = [[0f32; ROWS]; 2];
                for (b, a) in acc.iter_mut().enumerate() {
                    self.base(g * BLOCKS + 2 * pair + b, x, a);
                }
                for (col, hj) in cols.iter().zip(h) {
                    for (a, c) in acc.iter_mut().zip(&col[2 * pair..2 * pair + 2]) {
                        for l in 0..ROWS {
                            a[l] += to_f32(c[l]) * hj;
                        }
                    }
                }
                for (b, a) in acc.iter().enumerate() {
                    let blk = g * BLOCKS + 2 * pair + b;
                    z[blk * ROWS..(blk + 1) * ROWS].copy_from_slice(a);
                }
            }
        }
    }

    /// One block at a time (32 i32 accumulators).
    fn i16_portable(&self, x: &[f32], h: &[f32], pairs: &mut [u32], z: &mut [f32]) {
        let unit = quantise_pairs(h, self.cols, pairs);
        let n = self.cols / 2;
        let (hi, lo) = pairs.split_at(n);
        let (lines, _) = self.w.view::<i16>().as_chunks::<{ 2 * ROWS }>();
        for blk in 0..self.groups * BLOCKS {
            let (g, b) = (blk / BLOCKS, blk % BLOCKS);
            let (mut ah, mut al) = ([0i32; ROWS], [0i32; ROWS]);
            for p in 0..n {
                let (h0, h1) = ((hi[p] as i16) as i32, ((hi[p] >> 16) as i16) as i32);
                let (l0, l1) = ((lo[p] as i16) as i32, ((lo[p] >> 16) as i16) as i32);
                let line = &lines[(g * n + p) * BLOCKS + b];
                for l in 0..ROWS {
                    let (q0, q1) = (line[2 * l] as i32, line[2 * l + 1] as i32);
                    ah[l] += q0 * h0 + q1 * h1;
                    al[l] += q0 * l0 + q1 * l1;
                }
            }
            let mut base = [0f32; ROWS];
            self.base(blk, x, &mut base);
            let s = self.scale(blk);
            let out = &mut z[blk * ROWS..(blk + 1) * ROWS];
            for l in 0..ROWS {
                out[l] = base[l] + s[l] * unit * (256.0 * ah[l] as f32 + al[l] as f32);
            }
        }
    }
}

/// IEEE half → f32 without a table or branches (vectorises; exact for every finite value).
#[inline(always)]
fn f16_to_f32(v: u16) -> f32 {
    let v = v as u32;
    let (sign, em) = ((v & 0x8000) << 16, v & 0x7FFF);
    // Normal and subnormal halves: the exponent field moved into f32's place and rebiased by
    // a multiplication with 2^112 (exact: a power of two, into the normal range).
    let finite = f32::from_bits(em << 13) * f32::from_bits(0x7780_0000);
    let bits = if em >= 0x7C00 {
        (em << 13) | 0x7F80_0000
    } else {
        finite.to_bits()
    };
    f32::from_bits(bits | sign)
}

/// The per-row int16 scale and values: s = max|w|/Q and q = round(w/s), with Q = 32767 unless
/// the row's Σ|q| times 255 (the largest low part of h) would leave i32; then Q halves until
/// it does not. A zero row gets s = 1.
fn quantise_row(row: &[f32]) -> (f32, impl Iterator<Item = i16> + '_) {
    let max = row.iter().fold(0f32, |m, x| m.max(x.abs()));
    let mut qmax = 32767.0f32;
    let s = loop {
        let s = if max > 0.0 { max / qmax } else { 1.0 };
        let l1: i64 = row
            .iter()
            .map(|x| (x / s).round().clamp(-qmax, qmax).abs() as i64)
            .sum();
        if l1 * 255 <= i32::MAX as i64 || qmax < 2.0 {
            break s;
        }
        qmax = (qmax / 2.0).floor();
    };
    (
        s,
        row.iter()
            .map(move |x| (x / s).round().clamp(-qmax, qmax) as i16),
    )
}

/// The per-step scale of h: (32767/m, m/32767) with m = max_j |h_j| (h rarely reaches ±1,
/// and h's rounding is the larger part of int16's error); (0, 0) for a zero or non-finite h.
#[inline(always)]
fn h_scale(h: &[f32]) -> (f32, f32) {
    let m = h.iter().fold(0f32, |m, v| m.max(v.abs()));
    if m > 0.0 && m.is_finite() {
        (H_SCALE / m, m / H_SCALE)
    } else {
        (0.0, 0.0)
    }
}

/// round(v · scale) clamped to ±32767, by the magic-number rounding (vectorises).
#[inline(always)]
fn h_q(v: f32, scale: f32) -> i32 {
    ((v * scale).clamp(-H_SCALE, H_SCALE) + ROUND_MAGIC).to_bits() as i32 - ROUND_MAGIC_BITS
}

/// h_q = round(h · 32767/m) = 256·hi + lo (see `h_scale`), hi = h_q >> 8 ∈ [−128, 127],
/// lo = h_q & 255; two columns per u32 (column 2p in the low half): `pairs[..P]` the high
/// parts, `pairs[P..2P]` the low ones (P = cols/2; a padding column is 0). Returns m/32767,
/// the value of one unit of h_q.
#[inline(always)]
fn quantise_pairs(h: &[f32], cols: usize, pairs: &mut [u32]) -> f32 {
    let (scale, unit) = h_scale(h);
    // (high parts, low parts) of columns a (low half) and b (high half).
    let pack = |a: i32, b: i32| {
        (
            (((a >> 8) as u32) & 0xFFFF) | (((b >> 8) as u32) << 16),
            ((a & 0xFF) as u32) | (((b & 0xFF) as u32) << 16),
        )
    };
    let n = cols / 2;
    let (hi, lo) = pairs[..2 * n].split_at_mut(n);
    let (two, one) = h.as_chunks::<2>();
    for ((hi, lo), [a, b]) in hi.iter_mut().zip(lo.iter_mut()).zip(two) {
        (*hi, *lo) = pack(h_q(*a, scale), h_q(*b, scale));
    }
    if let ([a], Some(hi), Some(lo)) = (one, hi.get_mut(two.len()), lo.get_mut(two.len())) {
        (*hi, *lo) = pack(h_q(*a, scale), 0);
    }
    unit
}

/// The same h_q as `quantise_pairs`, whole: two columns per u32 (column 2p in the low half),
/// `pairs[..P]`. For kernels without VNNI, which turn every `vpmaddwd` pair sum into f32
/// (|q·h_q + q'·h_q'| ≤ 2·32767² < 2^31: exact in i32, one rounding in f32) instead of
/// accumulating the high and low parts in i32 — half the multiplies. Returns m/32767.
#[inline(always)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
fn quantise_whole_pairs(h: &[f32], cols: usize, pairs: &mut [u32]) -> f32 {
    let (scale, unit) = h_scale(h);
    let pack = |a: i32, b: i32| ((a as u32) & 0xFFFF) | ((b as u32) << 16);
    let n = cols / 2;
    let (two, one) = h.as_chunks::<2>();
    for (w, [a, b]) in pairs[..n].iter_mut().zip(two) {
        *w = pack(h_q(*a, scale), h_q(*b, scale));
    }
    if let ([a], Some(w)) = (one, pairs.get_mut(two.len())) {
        *w = pack(h_q(*a, scale), 0);
    }
    unit
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The x86-64 kernels. Each is an `unsafe fn` with `#[target_feature]`: the caller must
    //! have checked the CPU (`Isa::runs`) and the slice lengths (`Packed::matvec`).

    use super::{BLOCKS, GROUP, Packed, ROWS, quantise_pairs, quantise_whole_pairs};
    use std::arch::x86_64::*;

    /// How far ahead `i16_avx512` prefetches its weight stream, in i16: 2 KiB, 8 column pairs
    /// (~0.3 µs faster per step than the hardware prefetchers alone).
    const PREFETCH: usize = 1024;

    /// AVX-512 f32 or f16 (`HALF`) kernel: per group 4 blocks × 2 column phases = 8
    /// independent FMA chains of 16 rows.
    ///
    /// # Safety
    /// AVX-512 F/BW/DQ/VL, AVX2, FMA and F16C present; `x`, `h`, `z` as `matvec` checks.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma,f16c")]
    pub(super) unsafe fn float_avx512<const HALF: bool>(
        p: &Packed,
        x: &[f32],
        h: &[f32],
        z: &mut [f32],
    ) {
        let (cols, fields, esz) = (p.cols, p.input + 2, if HALF { 2 } else { 4 });
        let wp: *const u8 = if HALF {
            p.w.view::<u16>().as_ptr().cast()
        } else {
            p.w.view::<f32>().as_ptr().cast()
        };
        let hp = h.as_ptr();
        // SAFETY (whole block): the weights hold groups·cols·64 elements, laid out as the
        // offsets below assume (column j of group g at (g·cols + j)·64 elements, block b at
        // 16·b within it); `head` holds groups·4·fields runs of 16 f32; `matvec` checked
        // h.len() ≥ H = cols, x.len() ≥ input and z.len() ≥ groups·64. The weight lines are
        // 64-byte aligned, so the aligned loads are (16 f32 = 64 bytes; 16 f16 = 32 bytes at
        // a multiple of 32). The features are enabled here and detected by the caller.
        unsafe {
            let load = |at: *const u8| -> __m512 {
                if HALF {
                    _mm512_cvtph_ps(_mm256_load_si256(at.cast()))
                } else {
                    _mm512_load_ps(at.cast())
                }
            };
            for g in 0..p.groups {
                let mut a0 = [_mm512_setzero_ps(); BLOCKS];
                let mut a1 = [_mm512_setzero_ps(); BLOCKS];
                for (b, a) in a0.iter_mut().enumerate() {
                    let hd = p.head.as_ptr().add((g * BLOCKS + b) * fields * ROWS);
                    let mut v = _mm512_loadu_ps(hd);
                    for k in 0..p.input {
                        v = _mm512_fmadd_ps(
                            _mm512_loadu_ps(hd.add((1 + k) * ROWS)),
                            _mm512_set1_ps(*x.get_unchecked(k)),
                            v,
                        );
                    }
                    *a = v;
                }
                let gp = wp.add(g * cols * GROUP * esz);
                let mut j = 0;
                while j + 2 <= cols {
                    let (h0, h1) = (_mm512_set1_ps(*hp.add(j)), _mm512_set1_ps(*hp.add(j + 1)));
                    let c0 = gp.add(j * GROUP * esz);
                    let c1 = c0.add(GROUP * esz);
                    for (b, a) in a0.iter_mut().enumerate() {
                        *a = _mm512_fmadd_ps(load(c0.add(b * ROWS * esz)), h0, *a);
                    }
                    for (b, a) in a1.iter_mut().enumerate() {
                        *a = _mm512_fmadd_ps(load(c1.add(b * ROWS * esz)), h1, *a);
                    }
                    j += 2;
                }
                if j < cols {
                    let h0 = _mm512_set1_ps(*hp.add(j));
                    let c0 = gp.add(j * GROUP * esz);
                    for (b, a) in a0.iter_mut().enumerate() {
                        *a = _mm512_fmadd_ps(load(c0.add(b * ROWS * esz)), h0, *a);
                    }
                }
                for b in 0..BLOCKS {
                    _mm512_storeu_ps(
                        z.as_mut_ptr().add((g * BLOCKS + b) * ROWS),
                        _mm512_add_ps(a0[b], a1[b]),
                    );
                }
            }
        }
    }

    /// AVX-512 VNNI int16 kernel: per group 4 blocks × (high, low part of h) = 8 chains of
    /// `vpdpwssd`, 32 multiply-adds each; one 64-byte weight line feeds two of them.
    ///
    /// # Safety
    /// AVX-512 F/BW/DQ/VL/VNNI, AVX2, FMA and F16C present; slices as `matvec` checks.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx2,fma,f16c")]
    pub(super) unsafe fn i16_avx512(
        p: &Packed,
        x: &[f32],
        h: &[f32],
        pairs: &mut [u32],
        z: &mut [f32],
    ) {
        let unit = quantise_pairs(h, p.cols, pairs);
        let (n, fields) = (p.cols / 2, p.input + 2);
        let wp: *const i16 = p.w.view::<i16>().as_ptr();
        let (hi, lo) = (pairs.as_ptr(), pairs.as_ptr().wrapping_add(n));
        // SAFETY (whole block): the weights hold groups·n·4 lines of 32 i16, line
        // (g·n + q)·4 + b for column pair q of block b; `pairs` holds 2n words (checked by
        // `matvec`); `head` holds groups·4·fields runs of 16 f32; z.len() ≥ groups·64 and
        // x.len() ≥ input were checked. Weight lines are 64-byte aligned. The features are
        // enabled here and detected by the caller.
        unsafe {
            for g in 0..p.groups {
                let mut ah = [_mm512_setzero_si512(); BLOCKS];
                let mut al = [_mm512_setzero_si512(); BLOCKS];
                let gp = wp.add(g * n * BLOCKS * 32);
                for q in 0..n {
                    // A prefetch never faults; its address may pass the end (`wrapping_add`).
                    let ahead = gp.wrapping_add(q * BLOCKS * 32 + PREFETCH);
                    for b in 0..BLOCKS {
                        _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(b * 32).cast());
                    }
                    let bh = _mm512_set1_epi32(*hi.add(q) as i32);
                    let bl = _mm512_set1_epi32(*lo.add(q) as i32);
                    let line = gp.add(q * BLOCKS * 32);
                    for b in 0..BLOCKS {
                        let wv = _mm512_load_si512(line.add(b * 32).cast());
                        ah[b] = _mm512_dpwssd_epi32(ah[b], wv, bh);
                        al[b] = _mm512_dpwssd_epi32(al[b], wv, bl);
                    }
                }
                for b in 0..BLOCKS {
                    let blk = g * BLOCKS + b;
                    let acc = _mm512_fmadd_ps(
                        _mm512_set1_ps(256.0),
                        _mm512_cvtepi32_ps(ah[b]),
                        _mm512_cvtepi32_ps(al[b]),
                    );
                    let hd = p.head.as_ptr().add(blk * fields * ROWS);
                    let mut v = _mm512_loadu_ps(hd);
                    for k in 0..p.input {
                        v = _mm512_fmadd_ps(
                            _mm512_loadu_ps(hd.add((1 + k) * ROWS)),
                            _mm512_set1_ps(*x.get_unchecked(k)),
                            v,
                        );
                    }
                    let s = _mm512_mul_ps(
                        _mm512_loadu_ps(hd.add((fields - 1) * ROWS)),
                        _mm512_set1_ps(unit),
                    );
                    _mm512_storeu_ps(z.as_mut_ptr().add(blk * ROWS), _mm512_fmadd_ps(acc, s, v));
                }
            }
        }
    }

    /// AVX2 f32 or f16 (`HALF`) kernel: per group 4 blocks × 2 halves of 8 rows = 8 FMA chains.
    ///
    /// # Safety
    /// AVX2, FMA and F16C present; slices as `matvec` checks.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn float_avx2<const HALF: bool>(
        p: &Packed,
        x: &[f32],
        h: &[f32],
        z: &mut [f32],
    ) {
        let (cols, fields, esz) = (p.cols, p.input + 2, if HALF { 2 } else { 4 });
        let wp: *const u8 = if HALF {
            p.w.view::<u16>().as_ptr().cast()
        } else {
            p.w.view::<f32>().as_ptr().cast()
        };
        // SAFETY (whole block): as in `float_avx512`; each load reads 8 elements (32 or 16
        // bytes) at a multiple of that size inside the 64-byte aligned lines.
        unsafe {
            let load = |at: *const u8| -> __m256 {
                if HALF {
                    _mm256_cvtph_ps(_mm_load_si128(at.cast()))
                } else {
                    _mm256_load_ps(at.cast())
                }
            };
            for g in 0..p.groups {
                let mut a = [_mm256_setzero_ps(); 2 * BLOCKS];
                for (i, v) in a.iter_mut().enumerate() {
                    let hd = p
                        .head
                        .as_ptr()
                        .add((g * BLOCKS + i / 2) * fields * ROWS + (i % 2) * 8);
                    let mut s = _mm256_loadu_ps(hd);
                    for k in 0..p.input {
                        s = _mm256_fmadd_ps(
                            _mm256_loadu_ps(hd.add((1 + k) * ROWS)),
                            _mm256_set1_ps(*x.get_unchecked(k)),
                            s,
                        );
                    }
                    *v = s;
                }
                let gp = wp.add(g * cols * GROUP * esz);
                for j in 0..cols {
                    let hj = _mm256_set1_ps(*h.get_unchecked(j));
                    let c = gp.add(j * GROUP * esz);
                    for (i, v) in a.iter_mut().enumerate() {
                        *v = _mm256_fmadd_ps(load(c.add(i * 8 * esz)), hj, *v);
                    }
                }
                for (i, v) in a.iter().enumerate() {
                    _mm256_storeu_ps(z.as_mut_ptr().add(g * GROUP + i * 8), *v);
                }
            }
        }
    }

    /// AVX2 int16 kernel: one pass over each group's lines in storage order, `vpmaddwd` of
    /// 8 rows × 2 columns by the broadcast whole h_q pair, each exact i32 pair sum turned into
    /// f32 and added to one of 8 accumulators (4 blocks × 2 halves). Without VNNI the high /
    /// low split of the other kernels costs two multiply-adds and two adds per weight pair;
    /// this costs one multiply-add, one conversion and one add, which spread over more ports
    /// (AMD Zen 2 runs one `vpmaddwd` per cycle). The result differs from the exact integer
    /// sum only by the f32 rounding of the running sums, as the float kernels do.
    ///
    /// # Safety
    /// AVX2, FMA and F16C present; slices as `matvec` checks.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn i16_avx2(
        p: &Packed,
        x: &[f32],
        h: &[f32],
        pairs: &mut [u32],
        z: &mut [f32],
    ) {
        let unit = quantise_whole_pairs(h, p.cols, pairs);
        let (n, fields) = (p.cols / 2, p.input + 2);
        let wp: *const i16 = p.w.view::<i16>().as_ptr();
        let hq = pairs.as_ptr();
        // SAFETY (whole block): as in `i16_avx512` (`pairs` holds ≥ n words); each weight load
        // reads 16 i16 (32 bytes) at a multiple of 32 bytes inside the aligned lines: ymm i of
        // column pair q is rows 8·(i % 2)… of block i / 2.
        unsafe {
            for g in 0..p.groups {
                let mut a = [_mm256_setzero_ps(); 2 * BLOCKS];
                let gp = wp.add(g * n * BLOCKS * 32);
                for q in 0..n {
                    let hv = _mm256_set1_epi32(*hq.add(q) as i32);
                    let line = gp.add(q * BLOCKS * 32);
                    for (i, v) in a.iter_mut().enumerate() {
                        let wv = _mm256_load_si256(line.add(16 * i).cast());
                        *v = _mm256_add_ps(*v, _mm256_cvtepi32_ps(_mm256_madd_epi16(wv, hv)));
                    }
                }
                for (i, acc) in a.iter().enumerate() {
                    let (blk, half) = (g * BLOCKS + i / 2, i % 2);
                    let hd = p.head.as_ptr().add(blk * fields * ROWS + half * 8);
                    let mut v = _mm256_loadu_ps(hd);
                    for k in 0..p.input {
                        v = _mm256_fmadd_ps(
                            _mm256_loadu_ps(hd.add((1 + k) * ROWS)),
                            _mm256_set1_ps(*x.get_unchecked(k)),
                            v,
                        );
                    }
                    let s = _mm256_mul_ps(
                        _mm256_loadu_ps(hd.add((fields - 1) * ROWS)),
                        _mm256_set1_ps(unit),
                    );
                    _mm256_storeu_ps(
                        z.as_mut_ptr().add(blk * ROWS + half * 8),
                        _mm256_fmadd_ps(*acc, s, v),
                    );
                }
            }
        }
    }
}
