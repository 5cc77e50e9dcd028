//! One bound per quantity, shared by every config section and every CLI option that names
//! it, so the same value cannot pass in one place and fail in another.

/// Largest sensor the recordings and the simulator support, px (width, height).
pub const MAX_SENSOR: (u16, u16) = (1280, 720);

/// Range of γ's window, predictions (`[predictor] gamma_n`, `--gamma-n`).
pub const GAMMA_N: std::ops::RangeInclusive<usize> = 1..=1000;

/// A sensor size: 1×1 up to [`MAX_SENSOR`].
pub fn check_sensor(width: u16, height: u16) -> Result<(), String> {
    if (1..=MAX_SENSOR.0).contains(&width) && (1..=MAX_SENSOR.1).contains(&height) {
        Ok(())
    } else {
        Err(format!(
            "{width}x{height} is outside 1x1..={}x{}",
            MAX_SENSOR.0, MAX_SENSOR.1
        ))
    }
}

/// `v` as an error line quotes it: as `Display` writes it, unless that runs past 24
/// characters (f64's `Display` spells 1e300 with 301 digits), then in exponent form.
pub fn show(v: impl std::fmt::Display) -> String {
    let s = v.to_string();
    match s.parse::<f64>() {
        Ok(x) if s.len() > 24 => format!("{x:e}"),
        _ => s,
    }
}

/// The interception column, px: strictly inside a sensor `width` wide (the largest supported
/// sensor when the width is not known yet).
pub fn check_interception_x(x: f64, width: Option<u16>) -> Result<(), String> {
    let w = f64::from(width.unwrap_or(MAX_SENSOR.0));
    if x.is_finite() && x > 0.0 && x < w {
        Ok(())
    } else {
        Err(format!(
            "{} is outside the sensor's columns (0, {w})",
            show(x)
        ))
    }
}

/// A pixel coordinate of a track point: finite, and no further outside the largest sensor
/// than one sensor's size. A ball centre is legitimately outside the image while the ball
/// enters or leaves it (a reference track of the field starts at x = −4.8 px; a throw may
/// start above the top of the image), but not 10^30 px away.
pub fn check_track_point(x: f64, y: f64) -> Result<(), String> {
    let (w, h) = (f64::from(MAX_SENSOR.0), f64::from(MAX_SENSOR.1));
    if x.is_finite() && y.is_finite() && (-w..=2.0 * w).contains(&x) && (-h..=2.0 * h).contains(&y)
    {
        Ok(())
    } else {
        Err(format!(
            "({}, {}) px is further outside the image than any sensor ({w}x{h}) is wide",
            show(x),
            show(y)
        ))
    }
}

/// Largest |time| of a track sample, µs (about 3000 years): cameras stamp from their start or
/// from the Unix epoch (1.7·10¹⁵ µs today); sums and differences of such times never overflow.
pub const MAX_TRACK_TIME_US: i64 = 100_000_000_000_000_000;

/// A track sample's time: within ±[`MAX_TRACK_TIME_US`].
pub fn check_track_time(t_us: i64) -> Result<(), String> {
    if (-MAX_TRACK_TIME_US..=MAX_TRACK_TIME_US).contains(&t_us) {
        Ok(())
    } else {
        Err(format!(
            "time {t_us} µs is beyond ±{MAX_TRACK_TIME_US} µs (3000 years)"
        ))
    }
}

/// `[predictor] gamma_n` and `--gamma-n`.
pub fn check_gamma_n(n: usize) -> Result<(), String> {
    if GAMMA_N.contains(&n) {
        Ok(())
    } else {
        Err(format!(
            "{n} is outside {}..={}",
            GAMMA_N.start(),
            GAMMA_N.end()
        ))
    }
}

/// Range of a playback speed factor other than 0 (`[camera.replay] speed`, `probe play
/// --rate`): 1 is the recorded timing, 0 means as fast as possible.
pub const PLAYBACK_SPEED: std::ops::RangeInclusive<f64> = 1e-3..=1000.0;

/// Range of a sample rate, Hz (`probe pub --rate`).
pub const SAMPLE_RATE_HZ: std::ops::RangeInclusive<f64> = 1e-3..=1e6;

/// A playback speed factor: 0 (as fast as possible) or within [`PLAYBACK_SPEED`].
pub fn check_playback_speed(v: f64) -> Result<(), String> {
    if v == 0.0 || PLAYBACK_SPEED.contains(&v) {
        Ok(())
    } else {
        Err(format!(
            "{v} is neither 0 (as fast as possible) nor in {}..={}",
            PLAYBACK_SPEED.start(),
            PLAYBACK_SPEED.end()
        ))
    }
}

/// A sample rate, Hz, within [`SAMPLE_RATE_HZ`].
pub fn check_sample_rate_hz(v: f64) -> Result<(), String> {
    if SAMPLE_RATE_HZ.contains(&v) {
        Ok(())
    } else {
        Err(format!(
            "{v} Hz is outside {}..={}",
            SAMPLE_RATE_HZ.start(),
            SAMPLE_RATE_HZ.end()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_speeds_refuse_nan_negative_and_absurd_values() {
        for ok in [0.0, 1e-3, 1.0, 1000.0] {
            assert!(check_playback_speed(ok).is_ok(), "{ok}");
        }
        for bad in [f64::NAN, -1.0, 1e-4, 1001.0, f64::INFINITY] {
            assert!(check_playback_speed(bad).is_err(), "{bad}");
        }
        for ok in [1e-3, 1000.0, 1e6] {
            assert!(check_sample_rate_hz(ok).is_ok(), "{ok}");
        }
        for bad in [0.0, f64::NAN, -5.0, 2e6, f64::INFINITY] {
            assert!(check_sample_rate_hz(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn long_numbers_are_quoted_in_exponent_form_and_others_as_written() {
        assert_eq!(show(1e300), "1e300");
        assert_eq!(show(1e-300), "1e-300");
        assert_eq!(show(0.25), "0.25");
        assert_eq!(show(u64::MAX), "18446744073709551615");
        assert_eq!(show(f64::NAN), "NaN");
        assert!(
            check_interception_x(1e300, None)
                .expect_err("1e300 is no column")
                .starts_with("1e300 is outside")
        );
    }

    #[test]
    fn bounds_reject_what_the_hostile_sweep_found() {
        assert!(check_interception_x(290.0, Some(304)).is_ok());
        assert!(check_interception_x(5000.0, Some(304)).is_err());
        assert!(check_interception_x(304.0, Some(304)).is_err());
        assert!(check_interception_x(f64::NAN, None).is_err());
        assert!(check_interception_x(1000.0, None).is_ok());
        assert!(check_track_point(1e30, 10.0).is_err());
        assert!(check_track_point(303.9, 239.9).is_ok());
        assert!(
            check_track_point(-4.8, 104.1).is_ok(),
            "a ball entering the image"
        );
        assert!(
            check_track_point(150.0, -60.0).is_ok(),
            "a ball above the top"
        );
        assert!(check_gamma_n(0).is_err() && check_gamma_n(4_294_967_296).is_err());
        assert!(check_gamma_n(15).is_ok());
        assert!(check_sensor(10, 10).is_ok() && check_sensor(0, 10).is_err());
        assert!(check_sensor(1281, 720).is_err());
    }
}
