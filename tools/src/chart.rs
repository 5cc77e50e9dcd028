//! Small PNG charts for the loss curves and the evaluation's figures: lines, ±std bands,
//! scatter points, bars, axes with tick labels, a title and a legend.
//!
//! Hand-written because a plotting library (plotters and its font stack) would cost more build
//! time on two cores than every other dependency together, for a few lines on a grid; text
//! uses the public-domain 8×8 bitmap font of `font8x8`.

use font8x8::UnicodeFonts;
use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Colours that stay apart on white, in legend order.
pub const PALETTE: [Rgb; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [127, 127, 127],
];

const MARGIN_LEFT: usize = 64;
const MARGIN_RIGHT: usize = 16;
const MARGIN_TOP: usize = 28;
const MARGIN_BOTTOM: usize = 40;

/// A chart being drawn: a pixel buffer and the data→pixel mapping of its plot area.
pub struct Chart {
    w: usize,
    h: usize,
    img: Vec<u8>,
    x: (f64, f64),
    y: (f64, f64),
    log_y: bool,
    legend: Vec<(String, Rgb)>,
}

impl Chart {
    /// A `w`×`h` white chart for data in `x` × `y` (log10 scale on y when `log_y`; then the
    /// range must be positive). Empty or inverted ranges are widened so nothing divides by 0.
    pub fn new(w: usize, h: usize, x: (f64, f64), y: (f64, f64), log_y: bool) -> Self {
        let widen = |(a, b): (f64, f64)| {
            if (b - a).abs() < 1e-12 || !(a.is_finite() && b.is_finite()) {
                (a.min(b) - 0.5, a.min(b) + 0.5)
            } else {
                (a.min(b), a.max(b))
            }
        };
        let y = if log_y {
            let (a, b) = widen((y.0.max(1e-12).log10(), y.1.max(1e-12).log10()));
            (a, b)
        } else {
            widen(y)
        };
        let (w, h) = (
            w.max(MARGIN_LEFT + MARGIN_RIGHT + 16),
            h.max(MARGIN_TOP + MARGIN_BOTTOM + 16),
        );
        Chart {
            w,
            h,
            img: vec![255; w * h * 3],
            x: widen(x),
            y,
            log_y,
            legend: vec![],
        }
    }

    /// Pixel column of data x.
    fn px(&self, x: f64) -> f64 {
        MARGIN_LEFT as f64
            + (x - self.x.0) / (self.x.1 - self.x.0) * (self.w - MARGIN_LEFT - MARGIN_RIGHT) as f64
    }

    /// Pixel row of data y.
    fn py(&self, y: f64) -> f64 {
        let v = if self.log_y { y.max(1e-12).log10() } else { y };
        MARGIN_TOP as f64
            + (self.y.1 - v) / (self.y.1 - self.y.0) * (self.h - MARGIN_TOP - MARGIN_BOTTOM) as f64
    }

    fn inside(&self, x: f64, y: f64) -> bool {
        x >= MARGIN_LEFT as f64
            && x <= (self.w - MARGIN_RIGHT) as f64
            && y >= MARGIN_TOP as f64
            && y <= (self.h - MARGIN_BOTTOM) as f64
    }

    /// Blends colour `c` into pixel (x, y) with opacity `a` (0–1); outside the image: nothing.
    fn put(&mut self, x: i64, y: i64, c: Rgb, a: f64) {
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h {
            return;
        }
        let i = (y as usize * self.w + x as usize) * 3;
        for (dst, src) in self.img[i..i + 3].iter_mut().zip(c) {
            *dst = (*dst as f64 * (1.0 - a) + src as f64 * a).round() as u8;
        }
    }

    /// A straight segment between pixel positions, 2 px wide, clipped to the plot area.
    fn segment(&mut self, (ax, ay): (f64, f64), (bx, by): (f64, f64), c: Rgb) {
        let n = ((bx - ax).abs().max((by - ay).abs()) as usize).max(1);
        for k in 0..=n {
            let f = k as f64 / n as f64;
            let (x, y) = (ax + f * (bx - ax), ay + f * (by - ay));
            if self.inside(x, y) {
                for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
                    self.put(x as i64 + dx, y as i64 + dy, c, 1.0);
                }
            }
        }
    }

    /// Text with its top-left corner at pixel (x, y), `scale` pixels per font pixel; characters
    /// the font lacks are drawn as '?'.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb, scale: i64) {
        for (k, ch) in s.chars().enumerate() {
            let glyph = font8x8::BASIC_FONTS
                .get(ch)
                .or_else(|| font8x8::GREEK_FONTS.get(ch))
                .or_else(|| font8x8::BASIC_FONTS.get('?'))
                .unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        for (sx, sy) in (0..scale).flat_map(|a| (0..scale).map(move |b| (a, b))) {
                            self.put(
                                x + (k as i64 * 8 + col) * scale + sx,
                                y + row as i64 * scale + sy,
                                c,
                                1.0,
                            );
                        }
                    }
                }
            }
        }
    }

    /// Title above the plot, axis names below and left of it.
    pub fn labels(&mut self, title: &str, x_name: &str, y_name: &str) {
        self.text(MARGIN_LEFT as i64, 8, title, [0, 0, 0], 1);
        let xw = x_name.chars().count() as i64 * 8;
        self.text(
            ((self.w + MARGIN_LEFT - MARGIN_RIGHT) as i64 - xw) / 2,
            (self.h - 12) as i64,
            x_name,
            [0, 0, 0],
            1,
        );
        self.text(4, (MARGIN_TOP - 12) as i64, y_name, [0, 0, 0], 1);
    }

    /// Axes, grid lines and tick labels (about five per axis, at round numbers; decades on a
    /// log axis).
    pub fn axes(&mut self) {
        self.axes_with(None);
    }

    /// Axes whose x is a category axis: name k is written under [k, k + 1].
    pub fn category_axes(&mut self, names: &[&str]) {
        self.axes_with(Some(names));
    }

    fn axes_with(&mut self, categories: Option<&[&str]>) {
        let (l, r, t, b) = (
            MARGIN_LEFT as i64,
            (self.w - MARGIN_RIGHT) as i64,
            MARGIN_TOP as i64,
            (self.h - MARGIN_BOTTOM) as i64,
        );
        for (k, name) in categories.unwrap_or(&[]).iter().enumerate() {
            let p = self.px(k as f64 + 0.5).round() as i64;
            self.text(
                p - name.chars().count() as i64 * 4,
                b + 6,
                name,
                [60, 60, 60],
                1,
            );
        }
        let xs = if categories.is_some() {
            vec![]
        } else {
            ticks(self.x.0, self.x.1)
        };
        for x in xs {
            let p = self.px(x).round() as i64;
            for y in (t..b).step_by(3) {
                self.put(p, y, [215, 215, 215], 1.0);
            }
            let s = tick_label(x);
            self.text(p - s.len() as i64 * 4, b + 6, &s, [60, 60, 60], 1);
        }
        let ys: Vec<f64> = if self.log_y {
            ((self.y.0.floor() as i32)..=(self.y.1.ceil() as i32))
                .map(|d| 10f64.powi(d))
                .collect()
        } else {
            ticks(self.y.0, self.y.1)
        };
        for y in ys {
            let p = self.py(y).round() as i64;
            if p < t || p > b {
                continue;
            }
            for x in (l..r).step_by(3) {
                self.put(x, p, [215, 215, 215], 1.0);
            }
            let s = tick_label(y);
            self.text(l - 4 - s.len() as i64 * 8, p - 4, &s, [60, 60, 60], 1);
        }
        for x in l..=r {
            self.put(x, b, [0, 0, 0], 1.0);
        }
        for y in t..=b {
            self.put(l, y, [0, 0, 0], 1.0);
        }
    }

    /// A polyline through data points (non-finite points break it).
    pub fn line(&mut self, pts: &[(f64, f64)], c: Rgb) {
        for w in pts.windows(2) {
            let ok =
                |p: (f64, f64)| p.0.is_finite() && p.1.is_finite() && (!self.log_y || p.1 > 0.0);
            if ok(w[0]) && ok(w[1]) {
                let (a, b) = (
                    (self.px(w[0].0), self.py(w[0].1)),
                    (self.px(w[1].0), self.py(w[1].1)),
                );
                self.segment(a, b, c);
            }
        }
    }

    /// A translucent band between `lo` and `hi` over x: `(x, lo, hi)` in x order.
    pub fn band(&mut self, pts: &[(f64, f64, f64)], c: Rgb) {
        for w in pts.windows(2) {
            let (x0, x1) = (
                self.px(w[0].0).round() as i64,
                self.px(w[1].0).round() as i64,
            );
            for x in x0..x1.max(x0 + 1) {
                let f = if x1 > x0 {
                    (x - x0) as f64 / (x1 - x0) as f64
                } else {
                    0.0
                };
                let lo = w[0].1 + f * (w[1].1 - w[0].1);
                let hi = w[0].2 + f * (w[1].2 - w[0].2);
                if !(lo.is_finite() && hi.is_finite()) {
                    continue;
                }
                let (a, b) = (
                    self.py(hi).max(MARGIN_TOP as f64) as i64,
                    self.py(lo.max(if self.log_y { 1e-12 } else { f64::MIN }))
                        .min((self.h - MARGIN_BOTTOM) as f64) as i64,
                );
                for y in a..=b {
                    if self.inside(x as f64, y as f64) {
                        self.put(x, y, c, 0.18);
                    }
                }
            }
        }
    }

    /// Scatter points (3×3 squares).
    pub fn points(&mut self, pts: &[(f64, f64)], c: Rgb) {
        for &(x, y) in pts {
            let (px, py) = (self.px(x), self.py(y));
            if x.is_finite() && y.is_finite() && self.inside(px, py) {
                for (dx, dy) in (-1..=1).flat_map(|a| (-1..=1).map(move |b| (a, b))) {
                    self.put(px as i64 + dx, py as i64 + dy, c, 0.85);
                }
            }
        }
    }

    /// A bar over data x in [x0, x1] from the axis (or 1 on a log axis) to `y`, with its value
    /// written above it.
    pub fn bar(&mut self, x0: f64, x1: f64, y: f64, c: Rgb, label: &str) {
        let base = if self.log_y {
            10f64.powf(self.y.0)
        } else {
            self.y.0.max(0.0)
        };
        let (a, b) = (self.px(x0).round() as i64, self.px(x1).round() as i64);
        let (top, bottom) = (self.py(y).round() as i64, self.py(base).round() as i64);
        for x in a..b {
            for yy in top..bottom {
                if self.inside(x as f64, yy as f64) {
                    self.put(x, yy, c, 1.0);
                }
            }
        }
        let lw = label.chars().count() as i64 * 8;
        self.text((a + b) / 2 - lw / 2, top - 10, label, [40, 40, 40], 1);
    }

    /// Adds a legend entry (drawn by `save`, top right).
    pub fn legend(&mut self, name: &str, c: Rgb) {
        self.legend.push((name.to_string(), c));
    }

    /// Draws the legend and writes the PNG (through a `.partial` file and a rename).
    pub fn save(mut self, path: &Path) -> Result<(), String> {
        let width = self
            .legend
            .iter()
            .map(|(n, _)| n.chars().count())
            .max()
            .unwrap_or(0) as i64
            * 8
            + 22;
        let (x, mut y) = (
            (self.w - MARGIN_RIGHT) as i64 - width - 4,
            MARGIN_TOP as i64 + 4,
        );
        for (name, c) in std::mem::take(&mut self.legend) {
            for dx in 0..12 {
                for dy in 0..8 {
                    self.put(x + dx, y + dy, c, 1.0);
                }
            }
            self.text(x + 16, y, &name, [0, 0, 0], 1);
            y += 12;
        }
        let mut buf = vec![];
        {
            let mut enc = png::Encoder::new(&mut buf, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(|e| e.to_string())?;
            wr.write_image_data(&self.img).map_err(|e| e.to_string())?;
        }
        crate::cmd::write_atomic(path, &buf).map_err(|e| e.to_string())
    }
}

/// Round tick values covering [a, b]: steps of 1, 2 or 5 × 10ⁿ, about five of them.
pub fn ticks(a: f64, b: f64) -> Vec<f64> {
    let span = (b - a).abs();
    if !(span.is_finite() && span > 0.0) {
        return vec![];
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    // A hair of slack: 1.2 / 0.2 is 5.999… in floating point, and 1.2 is a tick of [0.3, 1.2].
    let first = (a / step - 1e-9).ceil() as i64;
    let last = (b / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A tick's text: integers without decimals, small values with as few as needed.
fn tick_label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1.0 && (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else if v.abs() >= 0.01 {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 100.0), vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        let t = ticks(0.3, 1.2);
        assert_eq!(t.len(), 5, "{t:?}");
        assert!(
            t.iter()
                .zip([0.4, 0.6, 0.8, 1.0, 1.2])
                .all(|(a, b)| (a - b).abs() < 1e-12),
            "{t:?}"
        );
        assert!(ticks(5.0, 5.0).is_empty());
        assert_eq!(tick_label(40.0), "40");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(0.001), "1e-3");
    }

    #[test]
    fn a_chart_is_written_as_a_png_of_its_size_with_ink_where_the_data_is() {
        let dir = std::env::temp_dir().join(format!("evcatch-chart-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("c.png");
        let mut c = Chart::new(320, 200, (0.0, 10.0), (0.0, 10.0), false);
        c.axes();
        c.labels("t", "x", "y");
        c.band(&[(0.0, 1.0, 3.0), (10.0, 1.0, 3.0)], PALETTE[0]);
        c.line(&[(0.0, 2.0), (10.0, 2.0)], PALETTE[1]);
        c.legend("a", PALETTE[1]);
        c.save(&path).expect("written");
        let dec = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&path).expect("exists"),
        ));
        let mut r = dec.read_info().expect("a PNG");
        let mut buf = vec![0; r.output_buffer_size().expect("size")];
        let info = r.next_frame(&mut buf).expect("pixels");
        assert_eq!((info.width, info.height), (320, 200));
        // The line at y = 2 is red somewhere in the middle of the plot.
        let row = (28.0 + (10.0 - 2.0) / 10.0 * (200.0 - 28.0 - 40.0)) as usize;
        let px = &buf[(row * 320 + 160) * 3..(row * 320 + 160) * 3 + 3];
        assert_eq!(px, &PALETTE[1][..]);
        std::fs::remove_dir_all(&dir).ok();
    }
}
