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

impl TryFrom<String> for KernelChoice {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        Self::parse(&s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
