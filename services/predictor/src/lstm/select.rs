//! Which kernel the run-time step uses: the fastest this CPU runs (`auto`), unless the config
//! or the environment names one — to run, measure and test another kernel on this machine
//! (e.g. the AVX2 kernels on an AVX-512 CPU, or the portable one anywhere).

use super::cell::Precision;
use super::kernels::Isa;

/// The environment variable that overrides the configured kernel: `auto`, `avx512`, `avx2`
/// or `portable`. Read by the predictor service and `evcatch bench lstm`.
pub const ISA_ENV: &str = "EVCATCH_LSTM_ISA";

/// The kernel asked for by a config, a flag or [`ISA_ENV`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(try_from = "String")]
pub enum KernelChoice {
    /// The fastest kernel this CPU runs for the precision (`Isa::best`).
    #[default]
    Auto,
    /// This kernel; an error where the CPU lacks its instructions.
    Force(Isa),
}

impl KernelChoice {
    /// The names accepted, for error messages.
    pub const NAMES: &'static str = "auto, avx512, avx2, portable";

    /// Parses `auto`, `avx512`, `avx2` or `portable` (case-insensitive, surrounding space
    /// ignored).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(KernelChoice::Auto),
            "avx512" => Ok(KernelChoice::Force(Isa::Avx512)),
            "avx2" => Ok(KernelChoice::Force(Isa::Avx2)),
            "portable" => Ok(KernelChoice::Force(Isa::Portable)),
            other => Err(format!(
                "unknown LSTM kernel `{other}` (one of {})",
                Self::NAMES
            )),
        }
    }

    /// [`ISA_ENV`]'s choice: `None` when unset or empty, an error for a value `parse` rejects.
    pub fn from_env() -> Result<Option<Self>, String> {
        match std::env::var(ISA_ENV) {
            Ok(v) if !v.trim().is_empty() => Self::parse(&v)
                .map(Some)
                .map_err(|e| format!("{ISA_ENV}: {e}")),
            _ => Ok(None),
        }
    }

    /// The kernel for `precision` on this CPU, or why the forced one cannot run here.
    pub fn resolve(self, precision: Precision) -> Result<Isa, String> {
        match self {
            KernelChoice::Auto => Ok(Isa::best(precision)),
            KernelChoice::Force(isa) if isa.runs(precision) => Ok(isa),
            KernelChoice::Force(isa) => Err(format!(
                "this CPU cannot run the {} kernel for {} weights (it runs: {})",
                isa.name(),
                precision.name(),
                Isa::available(precision)
                    .iter()
                    .map(|i| i.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        }
    }

    /// `auto` or the kernel's name.
    pub fn name(self) -> &'static str {
        match self {
            KernelChoice::Auto => "auto",
            KernelChoice::Force(isa) => isa.name(),
        }
    }
}

/// The weight precisions whose worst difference from f32 on the test split is within a few
/// hundredths of a pixel (README: i16 0.0095 px / 46 µs, f16 0.037 px / 224 µs; the
/// shipped-model test bounds both by 0.5 px / 0.5 ms): what `precision = "auto"` picks from.
pub const AUTO_CANDIDATES: [Precision; 2] = [Precision::I16, Precision::F16];

/// One candidate's measured step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed {
    /// The weight precision.
    pub precision: Precision,
    /// The kernel `choice` gave it.
    pub isa: Isa,
    /// Median step time, ns.
    pub median_ns: f64,
}

/// Times `steps` steps (at least 1) of `w` in each of `candidates` with the kernel `choice`
/// gives it, in 4 rounds that alternate between the candidates (drifting load hits each
/// alike), and returns them fastest first. For choosing a precision once at load: a few ms.
pub fn time_precisions(
    w: &super::LstmWeights,
    choice: KernelChoice,
    candidates: &[Precision],
    steps: usize,
) -> Result<Vec<Timed>, String> {
    let mut runs = Vec::with_capacity(candidates.len());
    for &precision in candidates {
        let isa = choice.resolve(precision)?;
        let step = super::cell::LstmStep::with_kernel(w, precision, isa)
            .ok_or_else(|| format!("the {} kernel does not run here", isa.name()))?;
        runs.push((step, Vec::with_capacity(steps.max(1))));
    }
    let rounds = 4;
    let per_round = steps.max(1).div_ceil(rounds);
    let mut x = vec![0f32; w.input];
    for _ in 0..rounds {
        for (step, ns) in runs.iter_mut() {
            step.reset();
            for k in 0..per_round + 20 {
                x.iter_mut()
                    .enumerate()
                    .for_each(|(i, v)| *v = ((k + i) % 50) as f32 / 50.0);
                let t0 = std::time::Instant::now();
                std::hint::black_box(step.step(&x));
                // The first 20 of a round warm the caches up and are not counted.
                if k >= 20 {
                    ns.push(t0.elapsed().as_nanos() as f64);
                }
            }
        }
    }
    let mut out: Vec<Timed> = runs
        .into_iter()
        .map(|(step, mut ns)| {
            ns.sort_by(f64::total_cmp);
            Timed {
                precision: step.precision(),
                isa: step.kernel(),
                median_ns: ns[ns.len() / 2],
            }
        })
        .collect();
    out.sort_by(|a, b| a.median_ns.total_cmp(&b.median_ns));
    Ok(out)
}

impl TryFrom<String> for KernelChoice {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        Self::parse(&s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every candidate comes back once, with the kernel asked for and a positive time, sorted
    /// (which one is fastest is the machine's business, not the test's).
    #[test]
    fn timing_returns_every_candidate_sorted() {
        let w = super::super::LstmWeights::init(3, 37, 2, 9);
        let t = time_precisions(&w, KernelChoice::Force(Isa::Portable), &AUTO_CANDIDATES, 8)
            .expect("portable runs everywhere");
        assert_eq!(t.len(), 2);
        for p in AUTO_CANDIDATES {
            assert_eq!(t.iter().filter(|c| c.precision == p).count(), 1, "{p:?}");
        }
        assert!(
            t.iter()
                .all(|c| c.isa == Isa::Portable && c.median_ns > 0.0)
        );
        assert!(t[0].median_ns <= t[1].median_ns);
        if !Isa::Avx512.runs(Precision::I16) {
            assert!(
                time_precisions(&w, KernelChoice::Force(Isa::Avx512), &AUTO_CANDIDATES, 8).is_err()
            );
        }
    }

    #[test]
    fn names_parse_and_resolve_on_this_cpu() {
        for (text, want) in [
            ("auto", KernelChoice::Auto),
            (" AVX512 ", KernelChoice::Force(Isa::Avx512)),
            ("avx2", KernelChoice::Force(Isa::Avx2)),
            ("Portable", KernelChoice::Force(Isa::Portable)),
        ] {
            assert_eq!(KernelChoice::parse(text), Ok(want));
            assert_eq!(
                KernelChoice::parse(want.name()),
                Ok(want),
                "name round-trips"
            );
        }
        // As a config value (`kernel = "avx2"`): the same names, the same refusal.
        assert_eq!(
            serde_json::from_str::<KernelChoice>("\"avx2\"").expect("parses"),
            KernelChoice::Force(Isa::Avx2)
        );
        assert!(serde_json::from_str::<KernelChoice>("\"sse9\"").is_err());
        let err = KernelChoice::parse("sse9").expect_err("unknown name");
        assert!(
            err.contains("sse9") && err.contains(KernelChoice::NAMES),
            "{err}"
        );
        for precision in Precision::ALL {
            assert_eq!(
                KernelChoice::Auto.resolve(precision),
                Ok(Isa::best(precision))
            );
            assert_eq!(
                KernelChoice::Force(Isa::Portable).resolve(precision),
                Ok(Isa::Portable)
            );
            for isa in [Isa::Avx512, Isa::Avx2] {
                let got = KernelChoice::Force(isa).resolve(precision);
                if isa.runs(precision) {
                    assert_eq!(got, Ok(isa));
                } else {
                    let e = got.expect_err("a kernel this CPU lacks is refused");
                    assert!(e.contains(isa.name()) && e.contains("portable"), "{e}");
                }
            }
        }
    }
}
