//! A minimal line chart written to PNG, for loss curves.
//!
//! Hand-written because a plotting library (plotters and its font stack) would cost more build
//! time on two cores than every other dependency together, for two polylines on a grid.

use std::path::Path;

/// One line of a chart: its label, its colour and its points.
pub type Series<'a> = (&'a str, [u8; 3], Vec<(f64, f64)>);

/// Draws `series` (name, colour, points) on a log-y chart of `w`×`h` pixels and writes a PNG.
pub fn line_chart(path: &Path, series: &[Series<'_>], w: usize, h: usize) -> Result<(), String> {
    let mut img = vec![255u8; w * h * 3];
    let (ml, mr, mt, mb) = (40usize, 10usize, 10usize, 30usize);
    let pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.2.iter().copied()).filter(|p| p.1 > 0.0 && p.1.is_finite()).collect();
    if pts.is_empty() {
        return Err("nothing to plot".into());
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.1.log10()), a.1.max(p.1.log10())));
    let (y0, y1) = if y1 - y0 < 1e-9 { (y0 - 0.5, y1 + 0.5) } else { (y0, y1) };
    let x1 = if x1 - x0 < 1e-9 { x0 + 1.0 } else { x1 };
    let px = |x: f64| ml as f64 + (x - x0) / (x1 - x0) * (w - ml - mr) as f64;
    let py = |y: f64| mt as f64 + (y1 - y.log10()) / (y1 - y0) * (h - mt - mb) as f64;
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            let i = (y as usize * w + x as usize) * 3;
            img[i..i + 3].copy_from_slice(&c);
        }
    };
    // Axes and decade grid lines.
    for x in ml..w - mr {
        put(x as i64, (h - mb) as i64, [0, 0, 0]);
    }
    for y in mt..h - mb {
        put(ml as i64, y as i64, [0, 0, 0]);
    }
    for d in (y0.floor() as i64)..=(y1.ceil() as i64) {
        let y = py(10f64.powi(d as i32));
        if (mt as f64..(h - mb) as f64).contains(&y) {
            for x in (ml..w - mr).step_by(3) {
                put(x as i64, y as i64, [200, 200, 200]);
            }
        }
    }
    for (_, colour, s) in series {
        let s: Vec<(f64, f64)> = s.iter().copied().filter(|p| p.1 > 0.0 && p.1.is_finite()).collect();
        for seg in s.windows(2) {
            let (ax, ay, bx, by) = (px(seg[0].0), py(seg[0].1), px(seg[1].0), py(seg[1].1));
            let n = ((bx - ax).abs().max((by - ay).abs()) as usize).max(1);
            for k in 0..=n {
                let f = k as f64 / n as f64;
                let (x, y) = (ax + f * (bx - ax), ay + f * (by - ay));
                for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
                    put(x as i64 + dx, y as i64 + dy, *colour);
                }
            }
        }
    }
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| e.to_string())?;
    wr.write_image_data(&img).map_err(|e| e.to_string())
}
