//! Whether a model fits the track it would answer: the same sampling, the same interception
//! column, and a column inside the sensor. Checked by `evcatch config` and `run` before any
//! process starts, by `evcatch swap` before it asks, and by a hot-swap standby before it takes
//! over (a refused standby exits; the running predictor keeps serving).

use crate::model::ModelMeta;

/// What the running deployment feeds a predictor.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackSpec {
    /// The tracker's sampling name (`events`, `events33hz`, `events10hz`).
    pub sampling: String,
    /// The tracker's interception column, px.
    pub interception_x_px: f64,
    /// Sensor columns, when known.
    pub sensor_width: Option<u16>,
}

impl TrackSpec {
    /// The track a deployment config describes: `[tracker]` sampling and column, and the
    /// sensor width of `[camera]` (the simulator's; a recording's is known once it is open, so
    /// only a `[camera.replay] sensor` override counts here).
    pub fn of_config(
        file: &evcatch_runtime::ConfigFile,
    ) -> Result<Self, evcatch_runtime::ConfigError> {
        let trk: evcatch_tracker::TrackerConfig = file.section("tracker")?;
        let cam: evcatch_camera::CameraConfig = file.section("camera")?;
        let sensor_width = match cam.source {
            evcatch_camera::config::Source::Sim => Some(cam.sim.lens.width),
            evcatch_camera::config::Source::Replay => cam.replay.sensor.map(|[w, _]| w),
        };
        Ok(TrackSpec {
            sampling: trk.sampling.0.as_str().to_string(),
            interception_x_px: trk.com.interception_x_px,
            sensor_width,
        })
    }
}

/// Columns closer than this are the same column, px.
const SAME_COLUMN_PX: f64 = 1e-6;

/// Refuses a model whose metadata does not match `track`; the message says which and how.
pub fn check_model(meta: &ModelMeta, track: &TrackSpec) -> Result<(), String> {
    evcatch_runtime::limits::check_interception_x(meta.interception_x_px, track.sensor_width)
        .map_err(|m| format!("the model's interception column {m}"))?;
    if meta.sampling != track.sampling {
        return Err(format!(
            "the model was trained for `{}` samples but the tracker samples `{}`",
            meta.sampling, track.sampling
        ));
    }
    if (meta.interception_x_px - track.interception_x_px).abs() > SAME_COLUMN_PX {
        return Err(format!(
            "the model predicts for column {} px but the tracker's column is {} px",
            meta.interception_x_px, track.interception_x_px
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

    fn meta(sampling: &str, x: f64) -> ModelMeta {
        ModelMeta {
            sampling: sampling.into(),
            interception_x_px: x,
            normalisation: Normalisation::default(),
            manifest: serde_json::Value::Null,
        }
    }

    #[test]
    fn a_model_for_another_sampling_or_column_is_refused() {
        let track = TrackSpec {
            sampling: "events".into(),
            interception_x_px: 290.0,
            sensor_width: Some(304),
        };
        assert!(check_model(&meta("events", 290.0), &track).is_ok());
        let e = check_model(&meta("events33hz", 290.0), &track).expect_err("refused");
        assert!(e.contains("events33hz"), "{e}");
        assert!(check_model(&meta("events", 200.0), &track).is_err());
        assert!(check_model(&meta("events", 9999.0), &track).is_err());
        let wide = TrackSpec {
            interception_x_px: 9999.0,
            ..track.clone()
        };
        assert!(check_model(&meta("events", 9999.0), &wide).is_err());
    }
}
