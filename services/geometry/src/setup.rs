//! A lab's geometry as data: the `[setup]` section. Which way the ball travels in the image,
//! the interception column, the table row and the image scale — every service that needs the
//! geometry reads it from here, so no code assumes one lab.

use serde::Deserialize;

/// Standard gravity, m/s².
pub const GRAVITY_MPS2: f64 = 9.81;

/// Which way the ball travels across the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// Columns grow along the flight (the ball enters on the left).
    #[default]
    LeftToRight,
    /// Columns shrink along the flight (the camera on the other side of the table).
    RightToLeft,
}

impl Direction {
    /// +1 when columns grow along the flight, −1 when they shrink.
    pub fn sign(self) -> f64 {
        match self {
            Direction::LeftToRight => 1.0,
            Direction::RightToLeft => -1.0,
        }
    }

    /// Image column `u` (continuous, 0 at the left edge of a `width`-px sensor) of a camera
    /// that sees the world from the front (left-to-right) mapped to this direction's image:
    /// the camera on the other side of the table sees the throw plane mirrored. An involution.
    pub fn mirror_u(self, u: f64, width: u16) -> f64 {
        match self {
            Direction::LeftToRight => u,
            Direction::RightToLeft => width as f64 - u,
        }
    }

    /// The name used in configs and metadata.
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::LeftToRight => "left-to-right",
            Direction::RightToLeft => "right-to-left",
        }
    }

    /// Parses [`as_str`](Self::as_str)'s names.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "left-to-right" => Some(Direction::LeftToRight),
            "right-to-left" => Some(Direction::RightToLeft),
            _ => None,
        }
    }
}

/// The interception line as the image sees it: a column, and the side the ball comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InterceptionLine {
    /// The column whose crossing is predicted, px.
    pub column_px: f64,
    /// The ball's direction of travel.
    pub direction: Direction,
}

impl InterceptionLine {
    /// Pixels a ball at column `x` still has to travel to the line (negative once past it).
    #[inline]
    pub fn ahead(&self, x: f64) -> f64 {
        self.direction.sign() * (self.column_px - x)
    }

    /// Whether a ball at column `x` has reached or passed the line.
    #[inline]
    pub fn crossed(&self, x: f64) -> bool {
        self.ahead(x) <= 0.0
    }

    /// Column `x` mirrored, if need be, about the line so that the flight runs towards
    /// growing columns (the identity for left-to-right): the frame in which a core written for
    /// one direction serves both.
    #[inline]
    pub fn forward_x(&self, x: f64) -> f64 {
        self.column_px - self.ahead(x)
    }

    /// Where the track `(x0, y0) → (x1, y1)` (in flight order) crosses the line, as the
    /// fraction of the step, if it does within it.
    pub fn crossing_fraction(&self, x0: f64, x1: f64) -> Option<f64> {
        let (a0, a1) = (self.ahead(x0), self.ahead(x1));
        (a0 > 0.0 && a1 <= 0.0).then(|| a0 / (a0 - a1))
    }
}

/// `[setup]`: the lab's geometry, in image pixels (x to the right, y down).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SetupConfig {
    /// The robot's interception column, px.
    pub interception_x_px: f64,
    /// Which way the ball travels across the image.
    pub direction: Direction,
    /// Row of the table surface at the interception line, px.
    pub table_row_px: f64,
    /// Image scale on the throw plane, px per metre.
    pub px_per_m: f64,
    /// Ball radius, m (the bounce row is the table row less one radius).
    pub ball_radius_m: f64,
}

impl Default for SetupConfig {
    fn default() -> Self {
        // The simulator's default lab: a 304 × 240 sensor, 200 px/m, the table on row 222,
        // the robot at column 290, throws from the left.
        SetupConfig {
            interception_x_px: 290.0,
            direction: Direction::LeftToRight,
            table_row_px: 222.0,
            px_per_m: 200.0,
            ball_radius_m: 0.025,
        }
    }
}

impl SetupConfig {
    /// The interception line.
    pub fn line(&self) -> InterceptionLine {
        InterceptionLine {
            column_px: self.interception_x_px,
            direction: self.direction,
        }
    }

    /// Row of the ball centre when it touches the table, px.
    pub fn bounce_row_px(&self) -> f64 {
        self.table_row_px - self.ball_radius_m * self.px_per_m
    }

    /// Gravity in the image, px/s² (+y is down).
    pub fn gravity_px_s2(&self) -> f64 {
        GRAVITY_MPS2 * self.px_per_m
    }

    /// Returns `(key, problem)` for the first invalid value; `sensor`, when known, bounds the
    /// column.
    pub fn check(&self, sensor: Option<(u16, u16)>) -> Result<(), (&'static str, String)> {
        evcatch_runtime::limits::check_interception_x(
            self.interception_x_px,
            sensor.map(|(w, _)| w),
        )
        .map_err(|m| ("interception_x_px", m))?;
        for (k, v, lo, hi) in [
            // Image rows grow downwards and the ball flies above the table: a table at or above
            // the image's top row would put every visible ball under it.
            ("table_row_px", self.table_row_px, 1.0, 8192.0),
            ("px_per_m", self.px_per_m, 1.0, 1e5),
            ("ball_radius_m", self.ball_radius_m, 1e-3, 1.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        // The table may lie below the image's bottom edge (a camera looking up at the
        // throws), but not more than an image height below it: at row 8192 of a 240-row
        // sensor every throw was simulated out of view and reported as thrown.
        if let Some((_, h)) = sensor
            && self.table_row_px > 2.0 * f64::from(h)
        {
            return Err((
                "table_row_px",
                format!(
                    "{} is more than an image height below a {h}-row sensor",
                    self.table_row_px
                ),
            ));
        }
        Ok(())
    }
}

impl evcatch_runtime::Validate for SetupConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        self.check(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ahead_and_forward_x_follow_the_direction_of_travel() {
        let ltr = InterceptionLine {
            column_px: 290.0,
            direction: Direction::LeftToRight,
        };
        let rtl = InterceptionLine {
            column_px: 14.0,
            direction: Direction::RightToLeft,
        };
        assert_eq!(ltr.ahead(200.0), 90.0);
        assert!(ltr.crossed(290.0) && !ltr.crossed(289.9));
        assert_eq!(rtl.ahead(200.0), 186.0);
        assert!(rtl.crossed(14.0) && rtl.crossed(3.0) && !rtl.crossed(15.0));
        assert_eq!(ltr.forward_x(100.0), 100.0);
        // Mirrored about column 14: 200 → −172, and the line stays at 14.
        assert_eq!(rtl.forward_x(200.0), -172.0);
        assert_eq!(rtl.forward_x(14.0), 14.0);
        assert_eq!(rtl.crossing_fraction(16.0, 13.0), Some(2.0 / 3.0));
        assert_eq!(
            rtl.crossing_fraction(13.0, 16.0),
            None,
            "moving away never crosses"
        );
    }

    #[test]
    fn the_default_lab_bounces_on_row_217_under_1962_px_s2() {
        let s = SetupConfig::default();
        assert!((s.bounce_row_px() - 217.0).abs() < 1e-9);
        assert!((s.gravity_px_s2() - 1962.0).abs() < 1e-9);
        assert!(s.check(Some((304, 240))).is_ok());
        let far = SetupConfig {
            interception_x_px: 5000.0,
            ..s
        };
        assert!(far.check(Some((304, 240))).is_err());
        let low = SetupConfig {
            table_row_px: 481.0,
            ..s
        };
        assert!(low.check(Some((304, 240))).is_err());
        assert!(low.check(Some((640, 480))).is_ok());
        for row in [-1.0, 0.0, f64::NAN] {
            let above = SetupConfig {
                table_row_px: row,
                ..s
            };
            assert_eq!(above.check(None).map_err(|(k, _)| k), Err("table_row_px"));
        }
    }
}
