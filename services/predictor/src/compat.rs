//! Whether a learned model fits the track it would answer: the same sampling (a 33 Hz model
//! answering 2-px-sampled tracks is wrong on every sample), and sane normalisation. A model of
//! another geometry (direction, column, table, scale) is not refused: it answers through the
//! frame map (`frame_map`). Checked by `evcatch config` and `run` before any process starts, by
//! `evcatch swap` before it asks, and by the predictor on the samples it receives (a hot-swap
//! standby that does not fit exits before it takes over; the running predictor keeps serving).

use crate::model::ModelMeta;
use ipc_schema::Sampling;

/// Refuses a model whose metadata does not fit tracks sampled by `sampling`; the message
/// says which and how.
pub fn check_model(meta: &ModelMeta, sampling: Sampling) -> Result<(), String> {
    if meta.sampling != sampling.as_str() {
        return Err(format!(
            "the model was trained for `{}` samples but the tracker samples `{}`",
            meta.sampling,
            sampling.as_str()
        ));
    }
    let n = &meta.normalisation;
    let scales = [
        n.x_scale,
        n.y_scale,
        n.dt_scale_us,
        n.out_y_scale,
        n.out_t_scale_us,
    ];
    if !scales.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err("the model's normalisation scales must be positive and finite".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Normalisation;
    use evcatch_geometry::SetupConfig;

    fn meta(sampling: &str) -> ModelMeta {
        ModelMeta {
            sampling: sampling.into(),
            geometry: SetupConfig::default(),
            normalisation: Normalisation::default(),
            prior: None,
            manifest: serde_json::Value::Null,
        }
    }

    #[test]
    fn a_model_for_another_sampling_is_refused() {
        assert!(check_model(&meta("events"), Sampling::Events).is_ok());
        let e = check_model(&meta("events33hz"), Sampling::Events).expect_err("refused");
        assert!(e.contains("events33hz") && e.contains("`events`"), "{e}");
    }
}
