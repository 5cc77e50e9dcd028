//! The lab's deployment config: the base config `evcatch setup` started from, with what setup
//! measured and chose written over it. Everything else the base sets (motion limits, the
//! instance name, the tracker, custom files) is carried over, its relative paths made absolute
//! so that the new folder names the same files.

use evcatch_geometry::SetupConfig;
use evcatch_predictor::physics::PhysicsConfig;
use evcatch_runtime::ConfigFile;
use toml::{Table, Value};

/// What setup decided for the lab.
pub struct LabDecisions<'a> {
    /// The measured geometry (`[setup]`, replaced whole).
    pub setup: &'a SetupConfig,
    /// `[predictor] model`: a file in the folder, or `physics`.
    pub model: &'a str,
    /// `[predictor.per_sampling]` entries setup chose.
    pub per_sampling: Vec<(String, String)>,
    /// The samplings setup measured: the base's entries for them are replaced (or removed:
    /// `model` serves them), the base's entries for others kept.
    pub measured: Vec<String>,
    /// The fitted physics priors (`[predictor.physics]`: these keys set, the base's others kept).
    pub physics: &'a PhysicsConfig,
    /// Whether the folder has a `calibration.toml` for the planner.
    pub calibration: bool,
    /// The gripper's waiting height, when setup moved it.
    pub home_height_m: Option<f64>,
    /// The recordings' sensor size, when they declare one.
    pub sensor: Option<(u16, u16)>,
}

/// Rounds to `decimals` places: the file shows what was measured, not float noise.
fn rounded(v: f64, decimals: i32) -> Value {
    let k = 10f64.powi(decimals);
    Value::Float((v * k).round() / k)
}

/// The table at `path` in `t`, made (or replaced by an empty one) if missing or not a table.
fn table_mut<'a>(t: &'a mut Table, path: &[&str]) -> &'a mut Table {
    let mut t = t;
    for part in path {
        let entry = t
            .entry(part.to_string())
            .or_insert_with(|| Value::Table(Table::new()));
        if !entry.is_table() {
            *entry = Value::Table(Table::new());
        }
        t = entry.as_table_mut().expect("a table was just put here");
    }
    t
}

/// The text of the lab's `evcatch.toml`: `base` with `d` written over it.
pub fn lab_config_text(base: &ConfigFile, d: &LabDecisions) -> Result<String, toml::ser::Error> {
    let mut t = base.table_with_absolute_paths();
    let s = d.setup;
    let mut setup = Table::new();
    setup.insert("interception_x_px".into(), rounded(s.interception_x_px, 3));
    setup.insert(
        "direction".into(),
        Value::String(s.direction.as_str().into()),
    );
    setup.insert("table_row_px".into(), rounded(s.table_row_px, 3));
    setup.insert("px_per_m".into(), rounded(s.px_per_m, 3));
    setup.insert("ball_radius_m".into(), rounded(s.ball_radius_m, 4));
    t.insert("setup".into(), Value::Table(setup));

    let predictor = table_mut(&mut t, &["predictor"]);
    predictor.insert("model".into(), Value::String(d.model.into()));
    let mut per = match predictor.remove("per_sampling") {
        Some(Value::Table(t)) => t,
        _ => Table::new(),
    };
    per.retain(|k, _| !d.measured.iter().any(|m| m == k));
    for (k, m) in &d.per_sampling {
        per.insert(k.clone(), Value::String(m.clone()));
    }
    if !per.is_empty() {
        predictor.insert("per_sampling".into(), Value::Table(per));
    }
    let physics = table_mut(predictor, &["physics"]);
    // Gravity and the bounce row unset: the lab's `[setup]` gives them.
    for (key, v) in [
        ("gravity_px_s2", d.physics.gravity_px_s2),
        ("bounce_row_px", d.physics.bounce_row_px),
    ] {
        match v {
            Some(v) => physics.insert(key.into(), rounded(v, 3)),
            None => physics.remove(key),
        };
    }
    for (key, v) in [
        ("restitution", d.physics.restitution),
        ("restitution_sigma", d.physics.restitution_sigma),
        ("tangential_loss", d.physics.tangential_loss),
        ("tangential_loss_sigma", d.physics.tangential_loss_sigma),
    ] {
        physics.insert(key.into(), rounded(v, 4));
    }
    if d.calibration {
        table_mut(&mut t, &["planner"]).insert(
            "calibration".into(),
            Value::String("calibration.toml".into()),
        );
    }
    if let Some(h) = d.home_height_m {
        table_mut(&mut t, &["franka", "motion"]).insert("home_height_m".into(), rounded(h, 3));
    }
    if let Some((w, h)) = d.sensor {
        table_mut(&mut t, &["camera", "replay"]).insert(
            "sensor".into(),
            Value::Array(vec![
                Value::Integer(i64::from(w)),
                Value::Integer(i64::from(h)),
            ]),
        );
    }
    let over = match base.path().to_str() {
        Some("<defaults>") => "the built-in defaults.".to_string(),
        _ => {
            let p = std::path::absolute(base.path()).unwrap_or_else(|_| base.path().to_owned());
            format!(
                "the base config {} (its other settings kept, relative paths made absolute).",
                p.display()
            )
        }
    };
    let header = format!(
        "# Written by `evcatch setup`: this lab's geometry, predictor and calibration, over\n\
         # {over}\n# Keys not listed have their defaults; check with `evcatch config`.\n\n"
    );
    Ok(header + &toml::to_string(&t)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_geometry::Direction;
    use std::path::Path;

    fn lab() -> SetupConfig {
        SetupConfig {
            interception_x_px: 14.0,
            direction: Direction::RightToLeft,
            table_row_px: 170.123_456,
            px_per_m: 190.0,
            ball_radius_m: 0.025,
        }
    }

    #[test]
    fn the_base_is_kept_and_setup_written_over_it() {
        let base = ConfigFile::parse(
            Path::new("/labs/base/evcatch.toml"),
            "[deployment]\ninstance = \"lab7\"\niceoryx2_config = \"iox.toml\"\n\
             [setup]\ninterception_x_px = 290.0\n\
             [predictor]\nmodel = \"../m/old.safetensors\"\nprecision = \"f16\"\n\
             [predictor.per_sampling]\nevents10hz = \"../m/old10.safetensors\"\n\
             frames60hz = \"../m/f60.safetensors\"\n\
             [predictor.physics]\ngravity_px_s2 = 1900.0\nfit_gravity = false\n\
             [franka.motion]\nmax_velocity_mps = 1.5\n",
        )
        .expect("parse");
        let physics = PhysicsConfig {
            gravity_px_s2: None,
            restitution: 0.812_345,
            ..PhysicsConfig::default()
        };
        let text = lab_config_text(
            &base,
            &LabDecisions {
                setup: &lab(),
                model: "physics",
                per_sampling: vec![("events10hz".into(), "events10hz-pi.safetensors".into())],
                measured: ["events", "events33hz", "events10hz"]
                    .map(String::from)
                    .to_vec(),
                physics: &physics,
                calibration: true,
                home_height_m: None,
                sensor: Some((304, 240)),
            },
        )
        .expect("serialise");
        let f = ConfigFile::parse(Path::new("/labs/new/evcatch.toml"), &text).expect("parses");
        let at = |p: &str| f.value_at(p).cloned();
        let s = |v: &str| Some(Value::String(v.into()));
        // Carried over, the relative path now absolute.
        assert_eq!(at("deployment.instance"), s("lab7"));
        assert_eq!(at("deployment.iceoryx2_config"), s("/labs/base/iox.toml"));
        assert_eq!(at("predictor.precision"), s("f16"));
        assert_eq!(
            at("predictor.physics.fit_gravity"),
            Some(Value::Boolean(false))
        );
        assert_eq!(
            at("franka.motion.max_velocity_mps"),
            Some(Value::Float(1.5))
        );
        // Written over: the measured sampling's old entry and gravity are gone, not merged.
        assert_eq!(at("setup.direction"), s("right-to-left"));
        assert_eq!(at("setup.table_row_px"), Some(Value::Float(170.123)));
        assert_eq!(at("predictor.model"), s("physics"));
        assert_eq!(
            at("predictor.per_sampling.events10hz"),
            s("events10hz-pi.safetensors")
        );
        // A sampling setup did not measure keeps the base's entry.
        assert_eq!(
            at("predictor.per_sampling.frames60hz"),
            s("/labs/base/../m/f60.safetensors")
        );
        assert_eq!(at("predictor.physics.gravity_px_s2"), None);
        assert_eq!(
            at("predictor.physics.restitution"),
            Some(Value::Float(0.8123))
        );
        assert_eq!(at("planner.calibration"), s("calibration.toml"));
        assert_eq!(at("franka.motion.home_height_m"), None);
        assert!(text.starts_with("# Written by `evcatch setup`"), "{text}");
    }

    #[test]
    fn no_base_file_gives_only_what_setup_decided() {
        let text = lab_config_text(
            &ConfigFile::defaults(),
            &LabDecisions {
                setup: &lab(),
                model: "events-pi.safetensors",
                per_sampling: vec![],
                measured: vec!["events".into()],
                physics: &PhysicsConfig::default(),
                calibration: false,
                home_height_m: Some(0.33),
                sensor: None,
            },
        )
        .expect("serialise");
        let f = ConfigFile::parse(Path::new("/x/evcatch.toml"), &text).expect("parses");
        assert_eq!(
            f.value_at("franka.motion.home_height_m"),
            Some(&Value::Float(0.33))
        );
        assert_eq!(f.value_at("predictor.per_sampling"), None);
        assert_eq!(f.value_at("planner"), None);
        assert_eq!(f.value_at("camera"), None);
    }
}
