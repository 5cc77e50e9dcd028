//! Synthetic calibration pairs for the tests: a pinhole camera cast by rays (an independent
//! reference for the homography) and deterministic Gaussian pixel noise.

use super::model::Pair;

/// SplitMix64 with Box–Muller: deterministic Gaussian noise without a dependency.
pub(super) struct Noise(pub(super) u64);

impl Noise {
    pub(super) fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // 53 random bits, shifted off zero so ln() below is finite.
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub(super) fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A pinhole camera at height `h` above the table, `d` in front of the (vertical)
/// interception line, pitched down by `tilt`, focal length `f` px, principal row `cy`.
pub(super) struct Pinhole {
    f: f64,
    cy: f64,
    h: f64,
    d: f64,
    tilt: f64,
}

impl Pinhole {
    /// Height where the ray through row `y` meets the line, by direct ray casting.
    pub(super) fn cast(&self, y: f64) -> f64 {
        let t = (y - self.cy) / self.f;
        let (s, c) = self.tilt.sin_cos();
        // Ray = optical axis (c, −s) + t·image-down axis (−s, −c) in (forward, up).
        let (fwd, up) = (c - t * s, -s - t * c);
        self.h + self.d / fwd * up
    }

    /// Row seeing height `z` (inverse of `cast`), for generating pairs from heights.
    pub(super) fn row(&self, z: f64) -> f64 {
        // (z − h)/d = −(s + t·c)/(c − t·s)  ⇒  t = −(k·c + s)/(c − k·s), k = (z − h)/d.
        let (s, c) = self.tilt.sin_cos();
        let k = (z - self.h) / self.d;
        self.cy + self.f * (-(k * c + s) / (c - k * s))
    }

    /// p, q, r derived by hand: z = h − d·(f·s + (y − cy)·c)/(f·c − (y − cy)·s); with
    /// K = f·c + cy·s the denominator is K·(1 + r·y), r = −s/K.
    pub(super) fn pqr(&self) -> (f64, f64, f64) {
        let (s, c) = self.tilt.sin_cos();
        let k = self.f * c + self.cy * s;
        let p = -(self.h * s + self.d * c) / k;
        let q = self.h - self.d * (self.f * s - self.cy * c) / k;
        (p, q, -s / k)
    }
}

/// A wide-angle camera 25 cm from the line, pitched 45° down: heights 0.03–0.60 m span rows
/// 211–34, and the best quadratic misses the perspective curve by ~10 mm RMS.
pub(super) fn steep_camera() -> Pinhole {
    Pinhole {
        f: 200.0,
        cy: 120.0,
        h: 0.7,
        d: 0.25,
        tilt: 45f64.to_radians(),
    }
}

pub(super) fn heights(levels: usize) -> Vec<f64> {
    (0..levels)
        .map(|i| 0.03 + 0.57 * i as f64 / (levels - 1) as f64)
        .collect()
}

/// Field-like pairs: exact robot heights, `reps` noisy acquisitions of the row each.
pub(super) fn pinhole_pairs(
    cam: &Pinhole,
    levels: usize,
    reps: usize,
    sigma_px: f64,
    seed: u64,
) -> Vec<Pair> {
    let mut noise = Noise(seed);
    let mut pairs = Vec::new();
    for z in heights(levels) {
        for _ in 0..reps {
            pairs.push(Pair {
                pixel_y: cam.row(z) + sigma_px * noise.gauss(),
                robot_z_m: z,
            });
        }
    }
    pairs
}
