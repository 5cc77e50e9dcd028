//! PNG charts for the loss curves and the evaluation's figures: lines, ±std bands, scatter
//! points, bars, axes with tick labels and axis names, a title and a legend.
//!
//! Drawn with `plotters` (its bitmap backend only: `default-features = false` with `bitmap_backend`
//! and `line_series`), which lays out the axes, the rotated y-axis name and the framed legend. Its
//! default features would pull font-kit/freetype and the `image` crate; without them the cost is
//! small. Measured on the 2-core "Intel(R) Xeon(R) Processor" (AVX-512, KVM): in a clean
//! `cargo build -p evcatch --release --timings`, plotters, plotters-backend and plotters-bitmap
//! take 1.3 + 0.3 + 0.3 s and build alongside iceoryx2, and the `evcatch` binary itself 40.6 s
//! instead of 38.9 s (load ≈ 2.5); alone, from scratch and under a load of 11, the three take 11 s
//! (num-traits is in the tree already). Text needs no system font: [`Font8x8`] wraps the bitmap
//! backend and draws every label with the public-domain 8×8 bitmap font of `font8x8`, through the
//! backend's text hook (`draw_text`/`estimate_text_size`). The PNG is encoded with the `png` crate
//! the CLI already has, rather than plotters' `bitmap_encoder` (which would add the `image` crate).
//!
//! [`Chart`] collects what is drawn and renders it all in [`Chart::save`], so callers state
//! what they want in any order.

use font8x8::UnicodeFonts;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;
use plotters_backend::text_anchor::{HPos, Pos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};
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

/// The font's cell: every glyph is 8×8 pixels (times the text's scale).
const GLYPH: i32 = 8;
/// Text size (pixels) of every label; one font pixel per image pixel.
const TEXT: u32 = 8;
const GRID: RGBColor = RGBColor(215, 215, 215);
const TICK_TEXT: RGBColor = RGBColor(60, 60, 60);
/// Opacity of a ±std band.
const BAND_ALPHA: f64 = 0.18;

enum Mark {
    Line(Vec<(f64, f64)>, Rgb),
    Band(Vec<(f64, f64, f64)>, Rgb),
    Points(Vec<(f64, f64)>, Rgb),
    Bar {
        x0: f64,
        x1: f64,
        y: f64,
        colour: Rgb,
        label: String,
    },
}

/// A chart being described; [`Chart::save`] draws and writes it.
pub struct Chart {
    w: u32,
    h: u32,
    x: (f64, f64),
    /// The y range in data units (positive when `log_y`).
    y: (f64, f64),
    log_y: bool,
    title: String,
    x_name: String,
    y_name: String,
    axes: bool,
    categories: Option<Vec<String>>,
    marks: Vec<Mark>,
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
            (10f64.powf(a), 10f64.powf(b))
        } else {
            widen(y)
        };
        Chart {
            w: w.clamp(160, 8192) as u32,
            h: h.clamp(120, 8192) as u32,
            x: widen(x),
            y,
            log_y,
            title: String::new(),
            x_name: String::new(),
            y_name: String::new(),
            axes: false,
            categories: None,
            marks: vec![],
            legend: vec![],
        }
    }

    /// Title above the plot, axis names below it and left of it (rotated).
    pub fn labels(&mut self, title: &str, x_name: &str, y_name: &str) {
        self.title = title.to_owned();
        self.x_name = x_name.to_owned();
        self.y_name = y_name.to_owned();
    }

    /// Axes, grid lines and tick labels (about five per axis, at round numbers; decades on a
    /// log axis).
    pub fn axes(&mut self) {
        self.axes = true;
    }

    /// Axes whose x is a category axis: name k is written under [k, k + 1].
    pub fn category_axes(&mut self, names: &[&str]) {
        self.axes = true;
        self.categories = Some(names.iter().map(|n| n.to_string()).collect());
    }

    /// A polyline through data points (non-finite points break it; it is clipped to the plot).
    pub fn line(&mut self, pts: &[(f64, f64)], c: Rgb) {
        self.marks.push(Mark::Line(pts.to_vec(), c));
    }

    /// A translucent band between `lo` and `hi` over x: `(x, lo, hi)` in x order.
    pub fn band(&mut self, pts: &[(f64, f64, f64)], c: Rgb) {
        self.marks.push(Mark::Band(pts.to_vec(), c));
    }

    /// Scatter points (3×3 squares).
    pub fn points(&mut self, pts: &[(f64, f64)], c: Rgb) {
        self.marks.push(Mark::Points(pts.to_vec(), c));
    }

    /// A bar over data x in [x0, x1] from the axis (or the bottom of a log axis) to `y`, with
    /// its value written above it.
    pub fn bar(&mut self, x0: f64, x1: f64, y: f64, c: Rgb, label: &str) {
        self.marks.push(Mark::Bar {
            x0,
            x1,
            y,
            colour: c,
            label: label.to_owned(),
        });
    }

    /// Adds a legend entry (drawn top right).
    pub fn legend(&mut self, name: &str, c: Rgb) {
        self.legend.push((name.to_string(), c));
    }

    /// Draws the chart and writes the PNG (through a `.partial` file and a rename).
    pub fn save(self, path: &Path) -> Result<(), String> {
        let png = self.render_png()?;
        crate::cmd::write_atomic(path, &png).map_err(|e| e.to_string())
    }

    /// The chart as PNG bytes.
    fn render_png(&self) -> Result<Vec<u8>, String> {
        let mut rgb = self.render()?;
        let mut buf = vec![];
        {
            let mut enc = png::Encoder::new(&mut buf, self.w, self.h);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(|e| e.to_string())?;
            wr.write_image_data(&rgb).map_err(|e| e.to_string())?;
        }
        rgb.clear();
        Ok(buf)
    }

    /// The chart as RGB pixels, row by row.
    fn render(&self) -> Result<Vec<u8>, String> {
        let mut rgb = vec![255u8; self.w as usize * self.h as usize * 3];
        {
            let backend = Font8x8(BitMapBackend::with_buffer(&mut rgb, (self.w, self.h)));
            let root = backend.into_drawing_area();
            self.draw(&root)
                .map_err(|e| format!("cannot draw the chart: {e}"))?;
            root.present()
                .map_err(|e| format!("cannot draw the chart: {e}"))?;
        }
        Ok(rgb)
    }

    /// The x axis: round ticks, or one label in the middle of each category.
    fn x_axis(&self) -> Axis {
        let keys = match &self.categories {
            Some(names) => (0..names.len()).map(|k| k as f64 + 0.5).collect(),
            None => ticks(self.x.0, self.x.1),
        };
        Axis {
            lo: self.x.0,
            hi: self.x.1,
            log: false,
            keys,
        }
    }

    /// The y axis: round ticks, or the decades of a log axis.
    fn y_axis(&self) -> Axis {
        let keys = if self.log_y {
            decades(self.y.0, self.y.1)
        } else {
            ticks(self.y.0, self.y.1)
        };
        Axis {
            lo: self.y.0,
            hi: self.y.1,
            log: self.log_y,
            keys,
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (x, y) = (self.x_axis(), self.y_axis());
        root.fill(&WHITE)?;
        let font = || ("sans-serif", TEXT).into_font();
        // Room for the longest tick label left of the axis, and the rotated name beside it.
        let widest = y
            .keys
            .iter()
            .map(|v| tick_label(*v).chars().count())
            .max()
            .unwrap_or(1) as u32;
        let y_area = widest * GLYPH as u32 + 14 + if self.y_name.is_empty() { 0 } else { 14 };
        let x_area = if self.x_name.is_empty() { 22 } else { 34 };
        let mut builder = ChartBuilder::on(root);
        builder
            .margin(10)
            .margin_right(22)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area);
        if !self.title.is_empty() {
            builder.caption(&self.title, font());
        }
        let mut chart = builder.build_cartesian_2d(x, y)?;
        if self.axes {
            let categories = self.categories.clone();
            let x_label = move |v: &f64| match &categories {
                Some(names) => names
                    .get(v.floor().max(0.0) as usize)
                    .cloned()
                    .unwrap_or_default(),
                None => tick_label(*v),
            };
            let mut mesh = chart.configure_mesh();
            mesh.bold_line_style(GRID)
                .light_line_style(TRANSPARENT)
                .axis_style(BLACK)
                .label_style(font().color(&TICK_TEXT))
                .axis_desc_style(font())
                .x_label_formatter(&x_label)
                .y_label_formatter(&|v| tick_label(*v))
                .x_desc(&self.x_name)
                .y_desc(&self.y_name);
            if self.categories.is_some() {
                mesh.disable_x_mesh();
            }
            mesh.draw()?;
        }
        let clip = Clip {
            x: self.x,
            y: self.y,
            log_y: self.log_y,
        };
        for mark in &self.marks {
            match mark {
                Mark::Band(pts, c) => {
                    let colour = rgb(*c).mix(BAND_ALPHA).filled();
                    for piece in clip.band(pts) {
                        chart.draw_series(std::iter::once(Polygon::new(piece, colour)))?;
                    }
                }
                Mark::Line(pts, c) => {
                    let style = Color::stroke_width(&rgb(*c), 2);
                    for piece in clip.line(pts) {
                        chart.draw_series(LineSeries::new(piece, style))?;
                    }
                }
                Mark::Points(pts, c) => {
                    let colour = rgb(*c).mix(0.85).filled();
                    chart.draw_series(pts.iter().filter(|p| clip.inside(**p)).map(|&p| {
                        EmptyElement::at(p) + Rectangle::new([(-1, -1), (1, 1)], colour)
                    }))?;
                }
                Mark::Bar {
                    x0,
                    x1,
                    y,
                    colour,
                    label,
                } => {
                    if !(x0.is_finite() && x1.is_finite() && y.is_finite()) {
                        continue;
                    }
                    let base = if self.log_y {
                        self.y.0
                    } else {
                        self.y.0.max(0.0)
                    };
                    let top = y.clamp(self.y.0, self.y.1);
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(*x0, base), (*x1, top)],
                        rgb(*colour).filled(),
                    )))?;
                    let above = font()
                        .color(&RGBColor(40, 40, 40))
                        .pos(Pos::new(HPos::Center, VPos::Bottom));
                    chart.draw_series(std::iter::once(
                        EmptyElement::at(((x0 + x1) / 2.0, top))
                            + Text::new(label.clone(), (0, -3), above),
                    ))?;
                }
            }
        }
        if !self.legend.is_empty() {
            // Laid out here rather than by plotters' series labels, which measure text with
            // their own font estimate instead of the backend's (and so cut the names short).
            let area = chart.plotting_area().strip_coord_spec();
            let (aw, _) = area.dim_in_pixel();
            let widest = self
                .legend
                .iter()
                .map(|(n, _)| n.chars().count())
                .max()
                .unwrap_or(0) as i32;
            let (pad, line) = (5, GLYPH + 4);
            let w = 12 + 6 + widest * GLYPH + 2 * pad;
            let h = self.legend.len() as i32 * line - 4 + 2 * pad;
            let (x0, y0) = (aw as i32 - w - 6, 6);
            area.draw(&Rectangle::new(
                [(x0, y0), (x0 + w, y0 + h)],
                WHITE.mix(0.85).filled(),
            ))?;
            area.draw(&Rectangle::new(
                [(x0, y0), (x0 + w, y0 + h)],
                RGBColor(160, 160, 160),
            ))?;
            for (k, (name, c)) in self.legend.iter().enumerate() {
                let y = y0 + pad + k as i32 * line;
                area.draw(&Rectangle::new(
                    [(x0 + pad, y), (x0 + pad + 12, y + GLYPH - 1)],
                    rgb(*c).filled(),
                ))?;
                area.draw(&Text::new(name.clone(), (x0 + pad + 18, y), font()))?;
            }
        }
        Ok(())
    }
}

/// A linear or log10 axis whose ticks (and grid lines) are exactly `keys`: plotters' own
/// coordinates choose their ticks themselves, and the figures want round numbers and decades.
#[derive(Debug, Clone)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    keys: Vec<f64>,
}

impl Axis {
    fn scaled(&self, v: f64) -> f64 {
        if self.log { v.max(1e-300).log10() } else { v }
    }
}

impl Ranged for Axis {
    // The labels are always formatted by `tick_label`; this only satisfies the mesh's bound.
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let (a, b) = (self.scaled(self.lo), self.scaled(self.hi));
        let f = (self.scaled(*value) - a) / (b - a);
        let px = limit.0 as f64 + f * (limit.1 - limit.0) as f64;
        // Far outside (or NaN): pinned well off the image rather than wrapped around.
        px.clamp(-1e6, 1e6).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // Only bold points: light (minor) grid lines would crowd a 640-pixel chart.
        if hint.weight().allow_light_points() {
            vec![]
        } else {
            self.keys.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// The visible data rectangle, for clipping what plotters would draw over the margins.
struct Clip {
    x: (f64, f64),
    y: (f64, f64),
    log_y: bool,
}

impl Clip {
    fn finite(&self, (x, y): (f64, f64)) -> bool {
        x.is_finite() && y.is_finite() && (!self.log_y || y > 0.0)
    }

    fn inside(&self, p: (f64, f64)) -> bool {
        self.finite(p)
            && (self.x.0..=self.x.1).contains(&p.0)
            && (self.y.0..=self.y.1).contains(&p.1)
    }

    /// y in the axis's own scale (log10 on a log axis), where straight lines stay straight.
    fn axis_y(&self, y: f64) -> f64 {
        if self.log_y { y.log10() } else { y }
    }

    fn data_y(&self, v: f64) -> f64 {
        if self.log_y { 10f64.powf(v) } else { v }
    }

    /// The visible pieces of a polyline: broken at non-finite points, each segment clipped to
    /// the rectangle (Liang–Barsky in axis coordinates).
    fn line(&self, pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let (ylo, yhi) = (self.axis_y(self.y.0), self.axis_y(self.y.1));
        let mut pieces: Vec<Vec<(f64, f64)>> = vec![];
        let mut open = false;
        for w in pts.windows(2) {
            let (a, b) = (w[0], w[1]);
            if !(self.finite(a) && self.finite(b)) {
                open = false;
                continue;
            }
            let (ay, by) = (self.axis_y(a.1), self.axis_y(b.1));
            let Some((t0, t1)) = clip_segment((a.0, ay), (b.0, by), self.x, (ylo, yhi)) else {
                open = false;
                continue;
            };
            let at = |t: f64| (a.0 + t * (b.0 - a.0), self.data_y(ay + t * (by - ay)));
            if !(open && t0 == 0.0) {
                pieces.push(vec![at(t0)]);
            }
            if let Some(piece) = pieces.last_mut() {
                piece.push(at(t1));
            }
            open = t1 == 1.0;
        }
        pieces
    }

    /// The visible pieces of a band, as closed outlines: its edges clamped to the y range
    /// (which clips a region between two curves exactly), broken at non-finite values.
    fn band(&self, pts: &[(f64, f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let clamp = |v: f64| v.clamp(self.y.0, self.y.1);
        let mut pieces = vec![];
        let mut run: Vec<(f64, f64, f64)> = vec![];
        for &(x, lo, hi) in pts.iter().chain(std::iter::once(&(f64::NAN, 0.0, 0.0))) {
            let ok = x.is_finite()
                && self.finite((x, lo))
                && self.finite((x, hi))
                && (self.x.0..=self.x.1).contains(&x);
            if ok {
                run.push((x, clamp(lo), clamp(hi)));
            } else if !run.is_empty() {
                let mut outline: Vec<(f64, f64)> = run.iter().map(|&(x, _, hi)| (x, hi)).collect();
                outline.extend(run.iter().rev().map(|&(x, lo, _)| (x, lo)));
                pieces.push(outline);
                run.clear();
            }
        }
        pieces
    }
}

/// The parameters `[t0, t1]` of the part of segment a→b inside the rectangle, if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Option<(f64, f64)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

fn rgb([r, g, b]: Rgb) -> RGBColor {
    RGBColor(r, g, b)
}

/// A bitmap backend whose text is the 8×8 bitmap font of `font8x8` (characters it lacks are
/// drawn as '?'), so charts need no system font and no font rasteriser.
pub struct Font8x8<B>(pub B);

impl<B> Font8x8<B> {
    /// Font pixels per image pixel for a text of `size` pixels.
    fn scale(style: &impl BackendTextStyle) -> i32 {
        ((style.size() / GLYPH as f64).round() as i32).max(1)
    }
}

/// The glyph of `ch`: 8 rows, bit k of a row is column k.
fn glyph(ch: char) -> [u8; 8] {
    font8x8::BASIC_FONTS
        .get(ch)
        .or_else(|| font8x8::GREEK_FONTS.get(ch))
        .or_else(|| font8x8::BASIC_FONTS.get('?'))
        .unwrap_or([0; 8])
}

impl<B: DrawingBackend> DrawingBackend for Font8x8<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.fill_polygon(vert, style)
    }

    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let scale = Self::scale(style);
        let (w, h) = (text.chars().count() as i32 * GLYPH * scale, GLYPH * scale);
        // The anchor is a point of the unrotated box; the rotation turns the box about it.
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Center => -w / 2,
            HPos::Right => -w,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -h / 2,
            VPos::Bottom => -h,
        };
        let turn = style.transform();
        let (iw, ih) = self.get_size();
        for (k, ch) in text.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..GLYPH {
                    if bits >> col & 1 == 0 {
                        continue;
                    }
                    for (sx, sy) in (0..scale).flat_map(|a| (0..scale).map(move |b| (a, b))) {
                        let (x, y) = (
                            dx + (k as i32 * GLYPH + col) * scale + sx,
                            dy + row as i32 * scale + sy,
                        );
                        let (x, y) = turn.transform(x, y);
                        let (x, y) = (pos.0 + x, pos.1 + y);
                        if x >= 0 && y >= 0 && x < iw as i32 && y < ih as i32 {
                            self.0.draw_pixel((x, y), color)?;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn estimate_text_size<TStyle: BackendTextStyle>(
        &self,
        text: &str,
        style: &TStyle,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        let scale = Self::scale(style);
        Ok((
            (text.chars().count() as i32 * GLYPH * scale) as u32,
            (GLYPH * scale) as u32,
        ))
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

/// The powers of ten within [a, b] (a > 0), for a log axis; the ends when none lies inside.
fn decades(a: f64, b: f64) -> Vec<f64> {
    let (lo, hi) = (a.log10(), b.log10());
    let inside: Vec<f64> = ((lo - 1e-9).ceil() as i32..=(hi + 1e-9).floor() as i32)
        .map(|d| 10f64.powi(d))
        .collect();
    if inside.is_empty() {
        vec![a, b]
    } else {
        inside
    }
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
        assert_eq!(decades(2e-4, 0.5), vec![1e-3, 1e-2, 1e-1]);
        assert_eq!(decades(2.0, 5.0), vec![2.0, 5.0]);
    }

    #[test]
    fn a_log_axis_puts_each_decade_equally_far() {
        let a = Axis {
            lo: 1e-3,
            hi: 1e1,
            log: true,
            keys: vec![],
        };
        // 4 decades over 400 pixels, drawn bottom (400) to top (0).
        assert_eq!(a.map(&1e-3, (400, 0)), 400);
        assert_eq!(a.map(&1e-1, (400, 0)), 200);
        assert_eq!(a.map(&1e1, (400, 0)), 0);
        // 1e300 is 303 decades up: 75.75 plot heights above the bottom.
        assert_eq!(a.map(&1e300, (400, 0)), 400 - 30_300);
        // Far outside a linear axis: pinned well off the image, not wrapped around.
        let lin = Axis {
            lo: 0.0,
            hi: 1.0,
            log: false,
            keys: vec![],
        };
        assert_eq!(lin.map(&1e300, (400, 0)), -1_000_000);
    }

    #[test]
    fn segments_are_clipped_to_the_rectangle() {
        let r = ((0.0, 10.0), (0.0, 10.0));
        // Enters at x = 0 halfway along.
        assert_eq!(
            clip_segment((-5.0, 5.0), (5.0, 5.0), r.0, r.1),
            Some((0.5, 1.0))
        );
        // Leaves through the top at y = 10: a quarter of the way from (0, 9) to (0, 13).
        assert_eq!(
            clip_segment((2.0, 9.0), (2.0, 13.0), r.0, r.1),
            Some((0.0, 0.25))
        );
        assert_eq!(clip_segment((-5.0, 11.0), (15.0, 11.0), r.0, r.1), None);
        // A line that rises through the top and comes back is two pieces, broken at the edge.
        let clip = Clip {
            x: r.0,
            y: r.1,
            log_y: false,
        };
        let pieces = clip.line(&[
            (0.0, 8.0),
            (2.0, 12.0),
            (4.0, 8.0),
            (6.0, f64::NAN),
            (8.0, 1.0),
            (9.0, 2.0),
        ]);
        assert_eq!(pieces.len(), 3, "{pieces:?}");
        assert_eq!(pieces[0], vec![(0.0, 8.0), (1.0, 10.0)]);
        assert_eq!(pieces[1], vec![(3.0, 10.0), (4.0, 8.0)]);
        assert_eq!(pieces[2], vec![(8.0, 1.0), (9.0, 2.0)]);
        // A band's edges are clamped into the range, and a non-finite value breaks it.
        let bands = clip.band(&[
            (0.0, -1.0, 3.0),
            (1.0, 2.0, 12.0),
            (2.0, f64::NAN, 1.0),
            (3.0, 1.0, 2.0),
        ]);
        assert_eq!(bands.len(), 2, "{bands:?}");
        assert_eq!(
            bands[0],
            vec![(0.0, 3.0), (1.0, 10.0), (1.0, 2.0), (0.0, 0.0)]
        );
    }

    /// The pixels a string lights on a white `w`×`h` image, drawn through the text hook.
    fn text_pixels(s: &str, at: (i32, i32), w: u32, h: u32, style: TextStyle) -> Vec<(i32, i32)> {
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let mut b = Font8x8(BitMapBackend::with_buffer(&mut buf, (w, h)));
            b.draw_text(s, &style, at).expect("drawn");
            b.present().expect("presented");
        }
        (0..h as i32)
            .flat_map(|y| (0..w as i32).map(move |x| (x, y)))
            .filter(|&(x, y)| buf[((y * w as i32 + x) * 3) as usize] < 128)
            .collect()
    }

    #[test]
    fn text_is_drawn_with_the_bitmap_font_at_its_anchor() {
        let font = || ("sans-serif", TEXT).into_font().color(&BLACK);
        // Left/top anchor: the glyph's own bits, offset by the position.
        let got = text_pixels("A", (3, 5), 16, 16, font());
        let want: Vec<(i32, i32)> = (0..8)
            .flat_map(|row| (0..8).map(move |col| (col, row)))
            .filter(|&(col, row)| {
                font8x8::BASIC_FONTS.get('A').expect("A")[row as usize] >> col & 1 == 1
            })
            .map(|(col, row)| (col + 3, row + 5))
            .collect();
        let mut got_sorted = got.clone();
        got_sorted.sort();
        let mut want_sorted = want;
        want_sorted.sort();
        assert_eq!(got_sorted, want_sorted);
        // Centre/bottom anchor: "AA" (16 px wide) sits left and above the point.
        let got = text_pixels(
            "AA",
            (20, 20),
            40,
            40,
            font().pos(Pos::new(HPos::Center, VPos::Bottom)),
        );
        assert!(
            got.iter()
                .all(|&(x, y)| (12..28).contains(&x) && (12..20).contains(&y)),
            "{got:?}"
        );
        // Size 16 doubles every font pixel.
        let big = text_pixels(
            "A",
            (0, 0),
            32,
            32,
            ("sans-serif", 16).into_font().color(&BLACK),
        );
        assert_eq!(
            big.len(),
            4 * text_pixels("A", (0, 0), 32, 32, font()).len()
        );
        // A y-axis name is turned upright: 8 wide, 16 tall for two characters.
        let turned = text_pixels(
            "AA",
            (20, 30),
            40,
            40,
            font().transform(FontTransform::Rotate270),
        );
        let xs = turned.iter().map(|p| p.0);
        let ys = turned.iter().map(|p| p.1);
        let (w, h) = (
            xs.clone().max().expect("ink") - xs.min().expect("ink"),
            ys.clone().max().expect("ink") - ys.min().expect("ink"),
        );
        assert!(w < 8 && (9..16).contains(&h), "{w}×{h}");
        // The estimate the layout uses matches what is drawn.
        let mut one = [0u8; 3];
        let b = Font8x8(BitMapBackend::with_buffer(&mut one, (1, 1)));
        assert_eq!(b.estimate_text_size("abc", &font()).ok(), Some((24, 8)));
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
        let px = |x: usize, y: usize| {
            [
                buf[(y * 320 + x) * 3],
                buf[(y * 320 + x) * 3 + 1],
                buf[(y * 320 + x) * 3 + 2],
            ]
        };
        // The y axis is the column with the longest run of black; its ends bound the plot.
        let run = |x: usize| {
            let rows: Vec<usize> = (0..200).filter(|&y| px(x, y) == [0, 0, 0]).collect();
            (
                rows.len(),
                rows.first().copied().unwrap_or(0),
                rows.last().copied().unwrap_or(0),
            )
        };
        let axis_x = (0..320).max_by_key(|&x| run(x).0).expect("columns");
        let (len, top, bottom) = run(axis_x);
        assert!(len > 100, "a y axis of {len} px");
        // The line at y = 2 of [0, 10] is 80 % of the way down, red, in the middle of the plot.
        let mid = (axis_x + 320) / 2;
        let want = top as f64 + 0.8 * (bottom - top) as f64;
        let red: Vec<usize> = (0..200).filter(|&y| px(mid, y) == PALETTE[1]).collect();
        assert!(
            !red.is_empty() && red.iter().all(|&y| (y as f64 - want).abs() <= 2.0),
            "{red:?} vs {want}"
        );
        // The band at y = 1.5 is the band colour at 18 % over white.
        let band = px(
            mid,
            (top as f64 + 0.85 * (bottom - top) as f64).round() as usize,
        );
        for (got, c) in band.iter().zip(PALETTE[0]) {
            let blend = 255.0 * (1.0 - BAND_ALPHA) + c as f64 * BAND_ALPHA;
            assert!((*got as f64 - blend).abs() <= 2.0, "{band:?}");
        }
        // Nothing drawn outside the plot: the line does not run into the right margin.
        assert!((0..200).all(|y| px(319, y) != PALETTE[1]));
        std::fs::remove_dir_all(&dir).ok();
    }
}
