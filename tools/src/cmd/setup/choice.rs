//! How `evcatch setup` chooses among its candidate predictors, sampling by sampling: catches
//! in the closed loop when they differ significantly on the same held-out throws, else the
//! end-point score, a learned model needing a clear margin over the physics baseline.

use super::{CliError, other};
use evcatch_pipeline::labelled_loop::Catches;
use evcatch_predictor::accuracy::{Accuracy, Errors};
use evcatch_predictor::physics::PhysicsConfig;
use evcatch_predictor::spec::PredictorSpec;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// How much lower a learned candidate's held-out score must be than the best physics
/// candidate's for setup to choose it.
const LEARNED_MARGIN: f64 = 0.10;

/// One candidate predictor and its held-out accuracy per sampling.
#[derive(serde::Serialize)]
pub(super) struct Candidate {
    /// What it is, for the log and setup.json ("physics (fitted priors)", …).
    pub(super) name: String,
    /// The sampling a learned model serves (`None`: physics, any).
    pub(super) sampling: Option<&'static str>,
    /// The model file in the set-up folder, relative to it (`None`: physics, or a shipped
    /// model not chosen and so not copied).
    pub(super) file: Option<String>,
    /// Every fold's held-out errors per sampling, gathered.
    #[serde(skip)]
    pub(super) errors: BTreeMap<&'static str, Errors>,
    /// The accuracy of `errors`.
    pub(super) held_out: BTreeMap<&'static str, Accuracy>,
    /// The held-out throws' closed-loop catches per sampling (with calibration pairs).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub(super) held_out_catches: BTreeMap<&'static str, Catches>,
    /// A physics candidate's settings: what `[predictor.physics]` holds if it is chosen.
    #[serde(skip)]
    pub(super) physics: Option<PhysicsConfig>,
    /// A shipped model's file, copied to `file` in the folder if it is chosen.
    #[serde(skip)]
    pub(super) copy_from: Option<PathBuf>,
    /// A fine-tuned candidate's base model, fine-tuned on every throw into `file` at the end.
    #[serde(skip)]
    pub(super) tune_from: Option<PathBuf>,
    /// The predictor it was in each fold (fitted without that fold's throws).
    #[serde(skip)]
    pub(super) fold_specs: Vec<PredictorSpec>,
}

impl Candidate {
    /// A candidate not measured yet.
    pub(super) fn new(name: String, sampling: Option<&'static str>, file: Option<String>) -> Self {
        Candidate {
            name,
            sampling,
            file,
            errors: BTreeMap::new(),
            held_out: BTreeMap::new(),
            held_out_catches: BTreeMap::new(),
            physics: None,
            copy_from: None,
            tune_from: None,
            fold_specs: vec![],
        }
    }
}

/// Mean of the median errors at 50/75/90 % (what decides: the late estimates drive the robot).
fn score(a: &Accuracy) -> f64 {
    (a.y_median_px[1] + a.y_median_px[2] + a.y_median_px[3]) / 3.0
}

/// How a candidate did on the held-out throws of one sampling.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Standing<'a> {
    /// Closed-loop catches per held-out throw (`None` without calibration pairs: no loop to
    /// run); every candidate of a sampling is judged on the same throws in the same order.
    hits: Option<&'a [bool]>,
    /// The end-point score (`score`), px.
    score: f64,
    /// Its index among the candidates.
    index: usize,
}

impl Standing<'_> {
    fn caught(&self) -> Option<usize> {
        self.hits.map(|h| h.iter().filter(|c| **c).count())
    }

    /// Whether this one catches significantly more of the same throws than `o`: McNemar's
    /// test (with continuity correction, 5 %) on the throws only one of the two catches. A
    /// throw or two either way is what another draw of throws would change.
    fn catches_more_than(&self, o: &Standing) -> bool {
        match (self.hits, o.hits) {
            (Some(a), Some(b)) => catches_significantly_more(a, b),
            _ => false,
        }
    }
}

/// Whether the hits `a` are significantly more than `b` on the same throws: McNemar's test
/// (with continuity correction, 5 %) on the throws only one of the two catches.
pub(super) fn catches_significantly_more(a: &[bool], b: &[bool]) -> bool {
    let (mut only_a, mut only_b) = (0usize, 0usize);
    for (x, y) in a.iter().zip(b) {
        match (x, y) {
            (true, false) => only_a += 1,
            (false, true) => only_b += 1,
            _ => {}
        }
    }
    only_a > only_b
        && ((only_a - only_b) as f64 - 1.0).powi(2) / (only_a + only_b) as f64 > CHI2_5_PERCENT
}

/// The χ² (1 degree of freedom) a paired difference must exceed to count, at 5 %.
const CHI2_5_PERCENT: f64 = 3.841;

/// The best of one kind: the lowest score among those that do not catch significantly fewer
/// throws than the kind's best catcher.
fn best_of_kind<'a>(pool: &[Standing<'a>]) -> Option<Standing<'a>> {
    let top = pool.iter().max_by(|a, b| {
        a.caught()
            .cmp(&b.caught())
            .then(b.score.total_cmp(&a.score))
    })?;
    pool.iter()
        .filter(|s| !top.catches_more_than(s))
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .copied()
}

/// The choice between the best physics and the best learned candidate: the one that catches
/// significantly more of the held-out throws in the closed loop; otherwise (or with no loop)
/// the learned one only with the clearly lower end-point score — the held-out throws cannot
/// tell a small difference from noise, and the physics baseline has a handful of fitted
/// numbers against a network's hundreds of thousands. Returns the winner and a note for the
/// reason.
fn choose<'a>(
    physics: Option<Standing<'a>>,
    learned: Option<Standing<'a>>,
) -> Result<(Standing<'a>, String), CliError> {
    Ok(match (physics, learned) {
        (Some(p), Some(l)) if l.catches_more_than(&p) => (l, String::new()),
        (Some(p), Some(l)) if p.catches_more_than(&l) => (
            p,
            format!(
                "; the best learned candidate catches significantly fewer ({})",
                l.caught().unwrap_or_default()
            ),
        ),
        (Some(p), Some(l)) if l.score < p.score * (1.0 - LEARNED_MARGIN) => (l, String::new()),
        (Some(p), Some(l)) => (
            p,
            format!(
                "; the best learned candidate ({:.2} px) is not {:.0} % better",
                l.score,
                LEARNED_MARGIN * 100.0
            ),
        ),
        (Some(p), None) => (p, String::new()),
        (None, Some(l)) => (l, String::new()),
        (None, None) => {
            return Err(other(
                "no candidate could be measured on the held-out throws",
            ));
        }
    })
}

/// The candidate chosen for one sampling.
pub(super) struct Choice {
    /// The sampling (`events`, `events33hz`, `events10hz`).
    pub(super) sampling: &'static str,
    /// Its index among the candidates.
    pub(super) index: usize,
    /// Why, for the log and setup.json.
    pub(super) why: String,
}

/// Which physics candidates a choice may take: any, or only the one already written (one
/// `[predictor.physics]` serves every sampling).
#[derive(Debug, Clone, Copy)]
pub(super) enum PhysicsChoice {
    Any,
    Only(usize),
}

impl PhysicsChoice {
    fn allows(self, index: usize) -> bool {
        match self {
            PhysicsChoice::Any => true,
            PhysicsChoice::Only(i) => i == index,
        }
    }
}

/// The best candidate on the held-out throws of `sampling`: physics (no sampling of its own)
/// against the learned models with a file, shipped (through the frame map) and fine-tuned
/// here. `None` when no candidate has a finite score there.
pub(super) fn choose_for(
    candidates: &[Candidate],
    sampling: &'static str,
    physics: PhysicsChoice,
) -> Result<Option<Choice>, CliError> {
    let scored: Vec<Standing> = candidates
        .iter()
        .enumerate()
        .filter_map(|(index, c)| {
            c.held_out.get(sampling).map(|acc| Standing {
                hits: c.held_out_catches.get(sampling).map(|k| &k.hits[..]),
                score: score(acc),
                index,
            })
        })
        .filter(|s| s.score.is_finite())
        .collect();
    if scored.is_empty() {
        return Ok(None);
    }
    let of_kind = |learned: bool| -> Vec<Standing> {
        scored
            .iter()
            .filter(|s| {
                let c = &candidates[s.index];
                if learned {
                    c.file.is_some()
                } else {
                    c.physics.is_some() && physics.allows(s.index)
                }
            })
            .copied()
            .collect()
    };
    let (best, margin_note) = choose(best_of_kind(&of_kind(false)), best_of_kind(&of_kind(true)))?;
    let judged = candidates[best.index]
        .held_out_catches
        .get(sampling)
        .map(|k| k.judged);
    let why = match (best.caught(), judged) {
        (Some(c), Some(n)) => format!(
            "{c} of {n} held-out `{sampling}` throws caught in the closed loop, mean of the median end-point errors at 50/75/90 % {:.2} px{margin_note}",
            best.score
        ),
        _ => format!(
            "lowest mean of the median end-point errors at 50/75/90 % of the held-out `{sampling}` throws: {:.2} px{margin_note}",
            best.score
        ),
    };
    Ok(Some(Choice {
        sampling,
        index: best.index,
        why,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing(hits: Option<&[bool]>, score: f64, index: usize) -> Option<Standing<'_>> {
        Some(Standing { hits, score, index })
    }

    #[test]
    fn a_learned_candidate_is_chosen_only_when_it_wins_by_the_margin() {
        let pick = |p, l| choose(p, l).expect("a choice");
        // No closed loop: 17 % better, learned.
        let (w, note) = pick(standing(None, 0.83, 1), standing(None, 0.69, 7));
        assert_eq!((w.score, w.index), (0.69, 7));
        assert!(note.is_empty());
        // 7 % better: physics, and the reason says why.
        let (w, note) = pick(standing(None, 2.26, 0), standing(None, 2.10, 9));
        assert_eq!((w.score, w.index), (2.26, 0));
        assert!(note.contains("not 10 % better"), "{note}");
        // Worse: physics; only one kind measured: that one; none: an error.
        assert_eq!(
            pick(standing(None, 1.0, 0), standing(None, 1.5, 3)).0.index,
            0
        );
        assert_eq!(pick(None, standing(None, 1.5, 3)).0.index, 3);
        assert_eq!(pick(standing(None, 1.0, 2), None).0.index, 2);
        assert!(choose(None, None).is_err());
    }

    /// `n` throws of which those in `caught` were caught.
    fn hits(n: usize, caught: impl Fn(usize) -> bool) -> Vec<bool> {
        (0..n).map(caught).collect()
    }

    #[test]
    fn significantly_more_catches_decide_before_the_end_point_score() {
        let pick = |p, l| choose(p, l).expect("a choice");
        // 40 throws. Physics misses the first 8, the learned model the last 1: 8 against 1
        // discordant throws, χ² = (7 − 1)² / 9 = 4 > 3.84 — the learned one, whatever the score.
        let (p, l) = (hits(40, |i| i >= 8), hits(40, |i| i < 39));
        assert_eq!(
            pick(standing(Some(&p), 1.0, 0), standing(Some(&l), 1.5, 4))
                .0
                .index,
            4
        );
        let (w, note) = pick(standing(Some(&l), 1.5, 0), standing(Some(&p), 0.5, 4));
        assert_eq!(w.index, 0);
        assert!(note.contains("significantly fewer (32)"), "{note}");
        // 7 against 1 (χ² = 25 / 8 = 3.1) is not enough: the score with its margin decides.
        let p7 = hits(40, |i| i >= 7);
        assert_eq!(
            pick(standing(Some(&p7), 1.0, 0), standing(Some(&l), 0.95, 4))
                .0
                .index,
            0
        );
        assert_eq!(
            pick(standing(Some(&p7), 1.0, 0), standing(Some(&l), 0.8, 4))
                .0
                .index,
            4
        );
        // Nor do the totals alone: 20 each, on different throws, is a tie.
        let (a, b) = (hits(40, |i| i % 2 == 0), hits(40, |i| i % 2 == 1));
        let sa = Standing {
            hits: Some(&a),
            score: 1.0,
            index: 0,
        };
        let sb = Standing {
            hits: Some(&b),
            score: 1.0,
            index: 1,
        };
        assert!(!sa.catches_more_than(&sb) && !sb.catches_more_than(&sa));
        // Within a kind: the lowest score among those not significantly behind the best
        // catcher — here the one with a catch fewer and the better score.
        let (top, close, far) = (
            hits(40, |_| true),
            hits(40, |i| i != 0),
            hits(40, |i| i >= 10),
        );
        let pool = [
            Standing {
                hits: Some(&top),
                score: 3.0,
                index: 0,
            },
            Standing {
                hits: Some(&close),
                score: 2.0,
                index: 1,
            },
            Standing {
                hits: Some(&far),
                score: 1.0,
                index: 2,
            },
        ];
        assert_eq!(best_of_kind(&pool).map(|s| s.index), Some(1));
        assert_eq!(best_of_kind(&[]), None);
    }

    fn candidate(
        name: &str,
        sampling: Option<&'static str>,
        file: bool,
        scores: &[(&'static str, f64)],
    ) -> Candidate {
        let acc = |m: f64| Accuracy {
            trajectories: 15,
            y_error_px: [m; 4],
            t_error_ms: [1.0; 4],
            y_median_px: [m; 4],
        };
        Candidate {
            held_out: scores.iter().map(|&(s, m)| (s, acc(m))).collect(),
            physics: sampling.is_none().then(PhysicsConfig::default),
            ..Candidate::new(
                name.into(),
                sampling,
                file.then(|| format!("models/{name}.safetensors")),
            )
        }
    }

    #[test]
    fn each_sampling_gets_its_own_choice() {
        let cands = [
            candidate(
                "physics (fitted)",
                None,
                false,
                &[("events", 1.0), ("events10hz", 9.0)],
            ),
            candidate(
                "physics (geometry)",
                None,
                false,
                &[("events", 1.2), ("events10hz", 1.6)],
            ),
            candidate("events-pi", Some("events"), true, &[("events", 0.95)]),
            candidate(
                "events10hz-pi (shipped)",
                Some("events10hz"),
                true,
                &[("events10hz", 1.5)],
            ),
            candidate(
                "events10hz-pi",
                Some("events10hz"),
                true,
                &[("events10hz", 2.0)],
            ),
            candidate(
                "events10hz (measured only)",
                Some("events10hz"),
                false,
                &[("events10hz", 0.5)],
            ),
        ];
        // events: the learned model is only 5 % better, physics stays.
        let e = choose_for(&cands, "events", PhysicsChoice::Any)
            .expect("ok")
            .expect("a choice");
        assert_eq!(e.index, 0, "{}", e.why);
        // 10 Hz, weighed against the physics written for events: the best learned model
        // with a file wins (here the shipped one, better than fine-tuned); a candidate
        // without a file is never chosen.
        let t = choose_for(&cands, "events10hz", PhysicsChoice::Only(0))
            .expect("ok")
            .expect("a choice");
        assert_eq!(t.index, 3, "{}", t.why);
        assert!(t.why.contains("events10hz"));
        // Were any physics allowed, the geometry-only one (1.6) would be within the margin.
        let any = choose_for(&cands, "events10hz", PhysicsChoice::Any)
            .expect("ok")
            .expect("a choice");
        assert_eq!(any.index, 1, "{}", any.why);
        // A sampling nothing was measured at has no choice.
        assert!(
            choose_for(&cands, "events33hz", PhysicsChoice::Any)
                .expect("ok")
                .is_none()
        );
    }
}
