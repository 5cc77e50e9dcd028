//! The evaluation's numbers: success rates, the Fig. 4 counts, the accuracy curves, and
//! their JSON / CSV forms.

use super::passes::{BuildPredictor, PassResult, Variant};
use super::{EVENT_SAMPLINGS, FRAME_SAMPLINGS, PREDICTORS, STRATEGIES};
use evcatch_pipeline::replay::ThrowResult;
use evcatch_predictor::accuracy::{Curve, curve};
use evcatch_predictor::labelled::Labelled;
use evcatch_predictor::spec::PHYSICS;
use ipc_schema::Strategy;
use serde_json::{Map, Value, json};
use std::collections::BTreeMap;

/// Fractions of the trajectory on the accuracy curves: every 2.5 %, so that 25, 50, 75 and
/// 90 % are points of the curve.
pub fn fractions() -> Vec<f64> {
    (1..=40).map(|k| k as f64 / 40.0).collect()
}

/// Everything measured on one dataset (the simulated split, or the field sessions).
#[derive(Default)]
pub struct Dataset {
    /// Throws per variant, all passes together.
    pub throws: BTreeMap<Variant, Vec<ThrowResult>>,
    /// Labelled trajectories per event sampling.
    pub labelled: BTreeMap<&'static str, Vec<Labelled>>,
}

impl Dataset {
    /// Adds one pass.
    pub fn add(&mut self, r: PassResult) {
        for (v, o) in r.outcomes {
            self.throws.entry(v).or_default().extend(o.throws);
        }
        for (s, items) in r.labelled {
            self.labelled.entry(s.as_str()).or_default().extend(items);
        }
    }

    /// Judged throws of a variant (those the referee saw).
    fn judged(&self, v: &Variant) -> impl Iterator<Item = &ThrowResult> {
        self.throws
            .get(v)
            .into_iter()
            .flatten()
            .filter(|t| t.hit.is_some())
    }

    /// Hit rate of a variant (None when it has no judged throw).
    pub fn success(&self, v: &Variant) -> Option<f64> {
        let (n, hits) = self.judged(v).fold((0usize, 0usize), |(n, h), t| {
            (n + 1, h + usize::from(t.hit == Some(true)))
        });
        (n > 0).then(|| hits as f64 / n as f64)
    }

    /// Throws of the test set (the largest judged count of any variant).
    pub fn test_throws(&self) -> usize {
        self.throws
            .keys()
            .map(|v| self.judged(v).count())
            .max()
            .unwrap_or(0)
    }

    /// (t̂_dec, t_conv) per throw, ms after the first prediction, how many throws did not
    /// converge in time (never converged, no t̂_dec, or converged after it), and of how many.
    pub fn convergence(
        &self,
        predictor: &'static str,
        sampling: &'static str,
        def: LatestStart,
    ) -> (Vec<(f64, f64)>, usize, usize) {
        let v = Variant {
            predictor,
            sampling,
            strategy: Strategy::Dec,
        };
        let (mut pts, mut late, mut n) = (vec![], 0, 0);
        for t in self.judged(&v) {
            n += 1;
            let t_dec = match def {
                LatestStart::Seed { home_m, v_mps } => match (t.t_cross_us, t.ball_z_m) {
                    (Some(tc), Some(z)) => {
                        Some(tc - ((home_m - z).abs() / v_mps * 1e6).round() as i64)
                    }
                    _ => None,
                },
                LatestStart::Robot => t.plan.as_ref().and_then(|p| p.t_dec_us),
            };
            match t.plan.as_ref().map(|p| (p.t_first_us, p.t_conv_us, t_dec)) {
                Some((t0, Some(c), Some(d))) => {
                    pts.push(((d - t0) as f64 * 1e-3, (c - t0) as f64 * 1e-3));
                    late += usize::from(c > d);
                }
                _ => late += 1,
            }
        }
        (pts, late, n)
    }
}

/// Which latest start t̂_dec a throw's convergence is judged against.
#[derive(Debug, Clone, Copy)]
pub enum LatestStart {
    /// The seed's: t_F − |y_start − y_F| / v_robot, with the real crossing (time and height),
    /// the gripper starting at home and v_robot the seed's quintic's mean speed (60 cm in 1.1 s).
    Seed {
        /// Home height, m.
        home_m: f64,
        /// Mean speed of the seed's quintic, m/s.
        v_mps: f64,
    },
    /// This robot's: the planner's estimate t̂_F − T_min − margin on which `dec` committed,
    /// T_min the time-optimal joint-limited move.
    Robot,
}

/// Accuracy curves per (predictor, event sampling).
pub type Curves = BTreeMap<(&'static str, &'static str), Curve>;

/// Measures every predictor on the labelled trajectories of every event sampling.
pub fn curves(d: &Dataset, build: &BuildPredictor<'_>) -> Result<Curves, String> {
    let mut out = Curves::new();
    for p in PREDICTORS {
        for s in EVENT_SAMPLINGS {
            let items = d.labelled.get(s).map(Vec::as_slice).unwrap_or(&[]);
            let mut pred = build(p, s)?;
            out.insert((p, s), curve(pred.as_mut(), items, &fractions()));
        }
    }
    Ok(out)
}

fn round(v: f64, digits: i32) -> Value {
    if v.is_finite() {
        let m = 10f64.powi(digits);
        json!((v * m).round() / m)
    } else {
        Value::Null
    }
}

/// The value of `c` at fraction `f` (a point of `fractions()`).
fn at(c: &Curve, f: f64) -> Option<&evcatch_predictor::accuracy::CurvePoint> {
    c.points.iter().find(|p| (p.fraction - f).abs() < 1e-9)
}

/// The keys of a predictor's block, each a table by sampling.
const BLOCK_KEYS: [&str; 5] = [
    "not_converged_in_time",
    "not_converged_in_time_robot",
    "success",
    "y_error_px_at",
    "t_error_ms_at",
];

/// The summary keys of one predictor on one dataset.
fn predictor_block(
    d: &Dataset,
    curves: &Curves,
    p: &'static str,
    samplings: &[&'static str],
    seed: LatestStart,
) -> Value {
    let mut success = Map::new();
    for &s in samplings {
        let mut row = Map::new();
        for st in STRATEGIES {
            row.insert(
                st.as_str().into(),
                d.success(&Variant {
                    predictor: p,
                    sampling: s,
                    strategy: st,
                })
                .map_or(Value::Null, |r| round(r, 4)),
            );
        }
        success.insert(s.into(), Value::Object(row));
    }
    let (mut late, mut late_robot, mut y_at, mut t_at, mut vs_physics) =
        (Map::new(), Map::new(), Map::new(), Map::new(), Map::new());
    for s in EVENT_SAMPLINGS {
        late.insert(s.into(), json!(d.convergence(p, s, seed).1));
        late_robot.insert(s.into(), json!(d.convergence(p, s, LatestStart::Robot).1));
        if let Some(c) = curves.get(&(p, s)) {
            let (mut y, mut t) = (Map::new(), Map::new());
            for f in ["25", "50", "75", "90"] {
                let pt = at(c, f.parse::<f64>().unwrap_or(0.0) / 100.0);
                y.insert(f.into(), pt.map_or(Value::Null, |q| round(q.y_mean_px, 2)));
                t.insert(f.into(), pt.map_or(Value::Null, |q| round(q.t_mean_ms, 2)));
            }
            y_at.insert(s.into(), Value::Object(y));
            t_at.insert(s.into(), Value::Object(t));
            if let Some(d) = versus_physics(curves, p, s, c) {
                vs_physics.insert(s.into(), d);
            }
        }
    }
    let mut block = json!({ BLOCK_KEYS[0]: late, BLOCK_KEYS[1]: late_robot, BLOCK_KEYS[2]: success, BLOCK_KEYS[3]: y_at, BLOCK_KEYS[4]: t_at });
    if !vs_physics.is_empty() {
        block[VERSUS_PHYSICS] = Value::Object(vs_physics);
    }
    block
}

/// A learned predictor's key: its median |ŷ_F − y_F| less the physics baseline's on the same
/// throws at 25/50/75/90 %, with the paired bootstrap 95 % interval (`evcatch accuracy`'s).
pub const VERSUS_PHYSICS: &str = "y_median_vs_physics_px_at";

/// `p`'s comparison with physics at sampling `s`, by fraction (None for physics itself, or
/// without per-throw errors).
fn versus_physics(curves: &Curves, p: &str, s: &'static str, c: &Curve) -> Option<Value> {
    if p == PHYSICS {
        return None;
    }
    let physics = curves.get(&(PHYSICS, s))?;
    let diffs = evcatch_predictor::paired::compare_y(&physics.errors, &c.errors, 1)?;
    let mut by = Map::new();
    for (f, d) in ["25", "50", "75", "90"].iter().zip(diffs) {
        by.insert(
            (*f).into(),
            json!({ "px": round(d.px, 2), "interval_px": [round(d.interval_px[0], 2), round(d.interval_px[1], 2)],
                "learned_ahead": d.b_ahead, "learned_behind": d.b_behind, "significant": d.significant() }),
        );
    }
    Some(Value::Object(by))
}

/// The predictor kind the deployment runs at each sampling (`[predictor] per_sampling`, else
/// `model`).
pub type Deployed = BTreeMap<&'static str, &'static str>;

/// One dataset's block: the deployed predictors' keys at the top (each sampling's from the
/// predictor deployed there), every predictor under `by_predictor`.
fn dataset_block(
    deployed: &Deployed,
    d: &Dataset,
    curves: &Curves,
    samplings: &[&'static str],
    seed: LatestStart,
) -> Value {
    let mut by = Map::new();
    for p in PREDICTORS {
        by.insert(p.into(), predictor_block(d, curves, p, samplings, seed));
    }
    let mut top = Map::new();
    for key in BLOCK_KEYS {
        let mut per = Map::new();
        for &s in samplings {
            let kind = deployed.get(s).copied().unwrap_or(PHYSICS);
            per.insert(s.into(), by[kind][key][s].clone());
        }
        top.insert(key.into(), Value::Object(per));
    }
    top.insert("test_throws".into(), json!(d.test_throws()));
    top.insert("predictor".into(), json!(deployed));
    top.insert("by_predictor".into(), Value::Object(by));
    Value::Object(top)
}

/// The targets, checked on the deployed predictor.
fn targets(sim: &Value, field: Option<&Value>) -> Value {
    let late = |k: &str| sim["not_converged_in_time"][k].as_u64().unwrap_or(u64::MAX);
    let rate = |v: &Value, s: &str, st: &str| v["success"][s][st].as_f64().unwrap_or(0.0);
    let closed_ge_dec = EVENT_SAMPLINGS
        .iter()
        .chain(&FRAME_SAMPLINGS)
        .all(|s| rate(sim, s, "closed-loop") >= rate(sim, s, "dec"));
    let mut t = json!({
        "events_not_converged_le_10": late("events") <= 10,
        "events33hz_not_converged_le_19": late("events33hz") <= 19,
        "events10hz_not_converged_le_46": late("events10hz") <= 46,
        "events_fewest_not_converged": late("events") <= late("events33hz") && late("events") <= late("events10hz"),
        "sim_events_dec_ge_90": rate(sim, "events", "dec") >= 0.9,
        "sim_closed_loop_ge_dec": closed_ge_dec,
    });
    if let Some(f) = field {
        t["field_events_dec_ge_90"] = json!(rate(f, "events", "dec") >= 0.9);
        t["field_closed_loop_ge_dec"] =
            json!(
                EVENT_SAMPLINGS
                    .iter()
                    .all(|s| rate(f, s, "closed-loop") >= rate(f, s, "dec"))
            );
    }
    t
}

/// summary.json: the simulated split's keys at the top level, then `field`, `targets` and the
/// settings that produced them.
pub fn summary(
    deployed: &Deployed,
    sim: &Dataset,
    sim_curves: &Curves,
    field: Option<(&Dataset, &Curves)>,
    seed: LatestStart,
    context: Value,
    seconds: f64,
) -> Value {
    let all: Vec<&'static str> = EVENT_SAMPLINGS
        .iter()
        .chain(&FRAME_SAMPLINGS)
        .copied()
        .collect();
    let mut top = dataset_block(deployed, sim, sim_curves, &all, seed);
    let field_block = field.map(|(d, c)| dataset_block(deployed, d, c, &EVENT_SAMPLINGS, seed));
    top["targets"] = targets(&top, field_block.as_ref());
    top["field"] = field_block.unwrap_or(Value::Null);
    top["settings"] = context;
    top["seconds"] = round(seconds, 1);
    top
}

/// Every judged throw of every variant, one CSV row each.
pub fn throws_csv(sim: &Dataset, field: &Dataset) -> String {
    let mut s = String::from(
        "dataset,predictor,sampling,strategy,throw,hit,error_z_m,t_first_us,t_conv_us,t_dec_us,t_decision_us,t_cross_us,y_f_px,reason\n",
    );
    let opt = |v: Option<i64>| v.map_or(String::new(), |x| x.to_string());
    for (name, d) in [("sim", sim), ("field", field)] {
        for (v, rows) in &d.throws {
            for t in rows.iter().filter(|t| t.hit.is_some()) {
                let p = t.plan.as_ref();
                s.push_str(&format!(
                    "{name},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
                    v.predictor,
                    v.sampling,
                    v.strategy.as_str(),
                    t.throw.map_or(String::new(), |x| x.to_string()),
                    u8::from(t.hit == Some(true)),
                    t.error_z_m.map_or(String::new(), |e| format!("{e:.4}")),
                    opt(p.map(|p| p.t_first_us)),
                    opt(p.and_then(|p| p.t_conv_us)),
                    opt(p.and_then(|p| p.t_dec_us)),
                    opt(p.and_then(|p| p.t_decision_us)),
                    opt(t.t_cross_us),
                    p.and_then(|p| p.y_f_px)
                        .map_or(String::new(), |y| format!("{y:.2}")),
                    p.map_or("not tracked", |p| p.reason.as_str())
                        .replace('"', "'"),
                ));
            }
        }
    }
    s
}

/// The accuracy curves as CSV.
pub fn curves_csv(sim: &Curves, field: Option<&Curves>) -> String {
    let mut s = String::from(
        "dataset,predictor,sampling,trajectories,fraction,y_mean_px,y_std_px,t_mean_ms,t_std_ms\n",
    );
    for (name, c) in [("sim", Some(sim)), ("field", field)] {
        for ((p, smp), cv) in c.into_iter().flatten() {
            for q in &cv.points {
                s.push_str(&format!(
                    "{name},{p},{smp},{},{:.2},{:.3},{:.3},{:.3},{:.3}\n",
                    cv.trajectories, q.fraction, q.y_mean_px, q.y_std_px, q.t_mean_ms, q.t_std_ms
                ));
            }
        }
    }
    s
}

/// Prints the headline tables.
pub fn print(summary: &Value) {
    let pct = |v: &Value| {
        v.as_f64()
            .map_or("-".to_string(), |r| format!("{:.0} %", r * 100.0))
    };
    for (name, block) in [
        ("simulated test split", &summary),
        ("field", &&summary["field"]),
    ] {
        if block.is_null() {
            continue;
        }
        println!("{name}: {} throws", block["test_throws"]);
        println!(
            "{:<13} {:<10} {:>7} {:>7} {:>12} {:>24}",
            "predictor", "sampling", "conv", "dec", "closed-loop", "late (seed's / robot's)"
        );
        for p in PREDICTORS {
            let b = &block["by_predictor"][p];
            if let Some(m) = b["success"].as_object() {
                for (s, row) in m {
                    let late = match (
                        b["not_converged_in_time"].get(s),
                        b["not_converged_in_time_robot"].get(s),
                    ) {
                        (Some(a), Some(r)) => format!("{a} / {r}"),
                        _ => String::new(),
                    };
                    println!(
                        "{:<13} {:<10} {:>7} {:>7} {:>12} {:>24}",
                        p,
                        s,
                        pct(&row["conv"]),
                        pct(&row["dec"]),
                        pct(&row["closed-loop"]),
                        late
                    );
                }
            }
        }
    }
    println!("targets: {}", summary["targets"]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_planner::plan::ThrowReport;

    fn throw(t_conv_us: Option<i64>, t_dec_us: Option<i64>, hit: bool) -> ThrowResult {
        ThrowResult {
            plan: Some(ThrowReport {
                trajectory: 1,
                t_first_us: 0,
                t_conv_us,
                t_decision_us: t_dec_us,
                t_dec_us,
                y_f_px: Some(100.0),
                t_f_us: Some(1_000_000),
                z_target_m: Some(0.1),
                t_arrive_us: Some(900_000),
                through: false,
                feasible: true,
                reason: String::new(),
                commands: 1,
            }),
            throw: Some(0),
            t_cross_us: Some(1_000_000),
            hit: Some(hit),
            error_z_m: Some(0.0),
            ball_z_m: Some(0.1),
        }
    }

    #[test]
    fn convergence_in_time_is_judged_against_either_latest_start() {
        let v = Variant {
            predictor: "physics",
            sampling: "events",
            strategy: Strategy::Dec,
        };
        let mut d = Dataset::default();
        // Seed's latest start: 1 s − |0.2 − 0.1| m / (0.6 m / 1.1 s) = 1 s − 183.3 ms = 816.7 ms.
        d.throws.insert(
            v.clone(),
            vec![
                throw(Some(800_000), Some(700_000), true),
                throw(Some(850_000), Some(900_000), false),
                throw(None, Some(1), false),
            ],
        );
        let seed = LatestStart::Seed {
            home_m: 0.2,
            v_mps: 0.6 / 1.1,
        };
        let (pts, late, n) = d.convergence("physics", "events", seed);
        assert_eq!((late, n), (2, 3), "one converged after 816.7 ms, one never");
        assert!((pts[0].0 - 816.667).abs() < 0.01, "{pts:?}");
        let (_, late_robot, _) = d.convergence("physics", "events", LatestStart::Robot);
        assert_eq!(
            late_robot, 2,
            "800 > 700 is late, 850 < 900 is in time, never is late"
        );
        assert_eq!(d.success(&v), Some(1.0 / 3.0));
        assert_eq!(d.test_throws(), 3);
    }

    #[test]
    fn the_reported_fractions_are_points_of_the_curves() {
        let f = fractions();
        for want in [0.25, 0.5, 0.75, 0.9, 1.0] {
            assert!(f.iter().any(|x| (x - want).abs() < 1e-9), "{want} missing");
        }
    }
}
