//! One core's read bandwidth from its own caches: the physical floor of the LSTM step, which
//! streams its whole weight matrix once per step (`evcatch bench lstm` prints weight bytes ÷
//! this bandwidth beside each step's p50).
//!
//! A buffer of the given size is read once to bring it into cache, then read again and again,
//! each pass timed on its own; the fastest pass counts (like the step's p50, the floor is of
//! the undisturbed case). The sum is an XOR (no carries, any order): AVX-512 or AVX2 loads
//! written out for x86-64, and a plain loop over 32 u64 lanes elsewhere (the build target's
//! own vectors, SSE2 or NEON).

use evcatch_predictor::lstm::kernels::Isa;
use evcatch_runtime::monotonic_ns;

/// One cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([u64; 8]);

/// XOR of every word into 32 lanes, four lines per round (independent chains, so that the
/// loads, not the XORs, limit it).
fn xor_lines(lines: &[Line]) -> u64 {
    let mut acc = [0u64; 32];
    let (quads, rest) = lines.as_chunks::<4>();
    for q in quads {
        for (a, line) in acc.chunks_exact_mut(8).zip(q) {
            a.iter_mut().zip(&line.0).for_each(|(a, w)| *a ^= w);
        }
    }
    for line in rest {
        acc.iter_mut().zip(&line.0).for_each(|(a, w)| *a ^= w);
    }
    acc.iter().fold(0, |a, b| a ^ b)
}

/// The x86-64 passes, written with intrinsics: left to the compiler, the 32 lanes of
/// `xor_lines` stayed in memory (a load, XOR and store per line) and measured half the
/// bandwidth that the LSTM step itself reaches.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Line;
    use std::arch::x86_64::*;

    /// Four lines per round into four 512-bit accumulators.
    ///
    /// # Safety
    /// The CPU has AVX-512 F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn xor_avx512(lines: &[Line]) -> u64 {
        let mut acc = [_mm512_setzero_si512(); 4];
        let (quads, rest) = lines.as_chunks::<4>();
        // SAFETY: every pointer is to a whole, 64-byte aligned `Line` of the slice.
        unsafe {
            for q in quads {
                for (a, line) in acc.iter_mut().zip(q) {
                    *a = _mm512_xor_si512(*a, _mm512_load_si512(line.0.as_ptr().cast()));
                }
            }
            for line in rest {
                acc[0] = _mm512_xor_si512(acc[0], _mm512_load_si512(line.0.as_ptr().cast()));
            }
            let all = _mm512_xor_si512(
                _mm512_xor_si512(acc[0], acc[1]),
                _mm512_xor_si512(acc[2], acc[3]),
            );
            let mut out = [0u64; 8];
            _mm512_storeu_si512(out.as_mut_ptr().cast(), all);
            out.iter().fold(0, |a, b| a ^ b)
        }
    }

    /// Four lines per round into eight 256-bit accumulators.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn xor_avx2(lines: &[Line]) -> u64 {
        let mut acc = [_mm256_setzero_si256(); 8];
        let (quads, rest) = lines.as_chunks::<4>();
        // SAFETY: every pointer is to a whole, 64-byte aligned `Line` (two aligned halves).
        unsafe {
            for q in quads {
                for (k, line) in q.iter().enumerate() {
                    let p: *const __m256i = line.0.as_ptr().cast();
                    acc[2 * k] = _mm256_xor_si256(acc[2 * k], _mm256_load_si256(p));
                    acc[2 * k + 1] = _mm256_xor_si256(acc[2 * k + 1], _mm256_load_si256(p.add(1)));
                }
            }
            for line in rest {
                let p: *const __m256i = line.0.as_ptr().cast();
                acc[0] = _mm256_xor_si256(acc[0], _mm256_load_si256(p));
                acc[1] = _mm256_xor_si256(acc[1], _mm256_load_si256(p.add(1)));
            }
            let mut all = acc[0];
            for a in &acc[1..] {
                all = _mm256_xor_si256(all, *a);
            }
            let mut out = [0u64; 4];
            _mm256_storeu_si256(out.as_mut_ptr().cast(), all);
            out.iter().fold(0, |a, b| a ^ b)
        }
    }
}

/// One pass with the loads of `isa` (the build target's for `Portable` or an ISA this CPU
/// lacks).
fn pass(lines: &[Line], isa: Isa) -> u64 {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512 F was detected just now.
        Isa::Avx512 if std::is_x86_feature_detected!("avx512f") => unsafe {
            x86::xor_avx512(lines)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 was detected just now.
        Isa::Avx2 if std::is_x86_feature_detected!("avx2") => unsafe { x86::xor_avx2(lines) },
        _ => xor_lines(lines),
    }
}

/// Read bandwidth in bytes per second over a buffer of `bytes` (rounded up to whole lines,
/// at least one), with `isa`'s loads: the fastest of the passes that fit in about `budget_ns`
/// (at least 5).
pub fn read_bandwidth(bytes: usize, isa: Isa, budget_ns: u64) -> f64 {
    let n = bytes.div_ceil(64).max(1);
    // Distinct words, so that nothing about the buffer is constant.
    let lines: Vec<Line> = (0..n as u64)
        .map(|i| {
            Line(std::array::from_fn(|l| {
                i.wrapping_mul(0x9E37_79B9) ^ l as u64
            }))
        })
        .collect();
    let mut sink = pass(&lines, isa);
    let (start, mut best, mut passes) = (monotonic_ns(), u64::MAX, 0u32);
    while passes < 5 || monotonic_ns() - start < budget_ns {
        let t0 = monotonic_ns();
        sink ^= pass(std::hint::black_box(&lines), isa);
        best = best.min((monotonic_ns() - t0).max(1));
        passes += 1;
    }
    std::hint::black_box(sink);
    (n * 64) as f64 / (best as f64 * 1e-9)
}

/// The size of this CPU's level-2 cache (of CPU 0) in bytes, from sysfs; `None` where it is
/// not reported.
pub fn l2_bytes() -> Option<usize> {
    let base = std::path::Path::new("/sys/devices/system/cpu/cpu0/cache");
    for entry in std::fs::read_dir(base).ok()?.flatten() {
        let read = |f: &str| std::fs::read_to_string(entry.path().join(f)).ok();
        if read("level").is_some_and(|l| l.trim() == "2")
            && read("type").is_some_and(|t| t.trim() != "Instruction")
        {
            return parse_size(read("size")?.trim());
        }
    }
    None
}

/// `2048K`, `4M`, `512` → bytes.
fn parse_size(s: &str) -> Option<usize> {
    let (num, mul) = match s.as_bytes().last()? {
        b'K' | b'k' => (&s[..s.len() - 1], 1 << 10),
        b'M' | b'm' => (&s[..s.len() - 1], 1 << 20),
        b'G' | b'g' => (&s[..s.len() - 1], 1 << 30),
        _ => (s, 1),
    };
    num.trim().parse::<usize>().ok().map(|v| v * mul)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_sizes_parse() {
        assert_eq!(parse_size("2048K"), Some(2 << 20));
        assert_eq!(parse_size("4M"), Some(4 << 20));
        assert_eq!(parse_size("512"), Some(512));
        assert_eq!(parse_size("lots"), None);
        assert_eq!(parse_size(""), None);
    }

    /// The XOR of the wide wrappers equals a plain word-by-word XOR (the vectorised sum reads
    /// every word exactly once), for lengths that leave every kind of remainder.
    #[test]
    fn every_isa_reads_every_word_once() {
        for n in [1usize, 3, 4, 5, 17] {
            let lines: Vec<Line> = (0..n as u64)
                .map(|i| Line(std::array::from_fn(|l| (i + 1) << (l * 7))))
                .collect();
            let want = lines.iter().flat_map(|l| l.0).fold(0, |a, b| a ^ b);
            for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
                assert_eq!(pass(&lines, isa), want, "{isa:?}, {n} lines");
            }
        }
        assert!(read_bandwidth(4096, Isa::Portable, 0) > 0.0);
    }
}
