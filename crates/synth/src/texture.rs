//! Materials: procedural textures (value noise, checkers, stripes) and image textures sampled
//! bilinearly with wrap-around. Colours are linear RGB; the renderer encodes to sRGB.

use glam::{DVec2, DVec3};
use std::sync::Arc;

/// Integer hash to [0, 1): deterministic, no state.
pub fn hash01(x: i64, y: i64, seed: u64) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth 2-D value noise in [0, 1].
pub fn value_noise(p: DVec2, seed: u64) -> f64 {
    let (x0, y0) = (p.x.floor(), p.y.floor());
    let (fx, fy) = (p.x - x0, p.y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let (xi, yi) = (x0 as i64, y0 as i64);
    let a = hash01(xi, yi, seed);
    let b = hash01(xi + 1, yi, seed);
    let c = hash01(xi, yi + 1, seed);
    let d = hash01(xi + 1, yi + 1, seed);
    (a + (b - a) * sx) + ((c + (d - c) * sx) - (a + (b - a) * sx)) * sy
}

/// Fractal (4-octave) value noise in [0, 1].
pub fn fbm(p: DVec2, seed: u64) -> f64 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut f = 1.0;
    for o in 0..4 {
        sum += amp * value_noise(p * f, seed.wrapping_add(o * 7919));
        amp *= 0.5;
        f *= 2.03;
    }
    sum / 0.9375
}

/// An RGBA8 image texture (glTF base colour), stored as linear RGB.
#[derive(Clone, Debug)]
pub struct ImageTexture {
    pub width: usize,
    pub height: usize,
    pub linear: Vec<[f32; 3]>,
}

pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

pub fn linear_to_srgb(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

impl ImageTexture {
    /// Bilinear sample with wrap-around (glTF REPEAT), uv in texture space (v down).
    pub fn sample(&self, uv: DVec2) -> DVec3 {
        let x = uv.x * self.width as f64 - 0.5;
        let y = uv.y * self.height as f64 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f64, yi: f64| {
            let xi = (xi as i64).rem_euclid(self.width as i64) as usize;
            let yi = (yi as i64).rem_euclid(self.height as i64) as usize;
            let c = self.linear[yi * self.width + xi];
            DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)
        };
        let top = at(x0, y0).lerp(at(x0 + 1.0, y0), fx);
        let bot = at(x0, y0 + 1.0).lerp(at(x0 + 1.0, y0 + 1.0), fx);
        top.lerp(bot, fy)
    }
}

/// Surface colour from material coordinates.
#[derive(Clone, Debug)]
pub enum Material {
    /// Two colours in a checkerboard of `scale` metres, modulated by noise.
    Checker {
        a: DVec3,
        b: DVec3,
        scale: f64,
        seed: u64,
    },
    /// Fractal noise between two colours (plaster, wood).
    Noise {
        a: DVec3,
        b: DVec3,
        scale: f64,
        seed: u64,
    },
    /// Stripes along u (clothing).
    Stripes {
        a: DVec3,
        b: DVec3,
        period: f64,
    },
    Solid(DVec3),
    Image(Arc<ImageTexture>),
}

impl Material {
    pub fn albedo(&self, uv: DVec2) -> DVec3 {
        match self {
            Material::Checker { a, b, scale, seed } => {
                let q = (uv / *scale).floor();
                let k = ((q.x as i64 + q.y as i64).rem_euclid(2)) as f64;
                let n = 0.75 + 0.5 * fbm(uv * 3.0, *seed);
                a.lerp(*b, k) * n
            }
            Material::Noise { a, b, scale, seed } => a.lerp(*b, fbm(uv / *scale, *seed)),
            Material::Stripes { a, b, period } => {
                let s = 0.5 + 0.5 * (uv.y * std::f64::consts::TAU / period).sin();
                a.lerp(*b, s.round())
            }
            Material::Solid(c) => *c,
            Material::Image(t) => t.sample(uv),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_smooth_and_deterministic() {
        let mut prev = value_noise(DVec2::new(0.0, 0.3), 1);
        for i in 1..1000 {
            let p = DVec2::new(i as f64 * 0.01, 0.3);
            let v = value_noise(p, 1);
            assert!((0.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "not continuous");
            prev = v;
            assert_eq!(v, value_noise(p, 1));
        }
        assert!((0.0..=1.0).contains(&fbm(DVec2::new(3.3, -7.1), 5)));
    }

    #[test]
    fn srgb_round_trip() {
        for i in 0..=20 {
            let c = i as f64 / 20.0;
            assert!((linear_to_srgb(srgb_to_linear(c)) - c).abs() < 1e-9);
        }
    }
}
