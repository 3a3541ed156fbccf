//! Simulated inputs with known error structure (docs/METHOD.md §4):
//! - the monocular prior: disparity with soft edges, a per-view non-affine response, a smooth
//!   low-frequency bias that drifts and flickers over time, an unknown per-(view, frame)
//!   affine map and pixel noise — so no single affine fit recovers ground truth;
//! - the reference geometry: coarse (block-sampled) depth with a smooth world-space error field
//!   shared by all views (multi-view consistent), confidence, holes, outliers, and much worse
//!   on moving parts.

use crate::texture::value_noise;
use glam::{DVec2, DVec3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use uf_geom::Camera;

/// Difficulty knobs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difficulty {
    pub blur_sigma: f64,
    pub bias_amp: f64,
    pub gamma_spread: f64,
    pub noise: f64,
    pub flicker: f64,
    pub ref_block: usize,
    pub ref_err: f64,
    pub ref_holes: f64,
    pub ref_outliers: f64,
}

impl Difficulty {
    pub fn named(name: &str) -> Option<Difficulty> {
        Some(match name {
            "easy" => Difficulty {
                blur_sigma: 0.7,
                bias_amp: 0.05,
                gamma_spread: 0.05,
                noise: 0.003,
                flicker: 0.02,
                ref_block: 4,
                ref_err: 0.01,
                ref_holes: 0.08,
                ref_outliers: 0.005,
            },
            "medium" => Difficulty {
                blur_sigma: 1.2,
                bias_amp: 0.12,
                gamma_spread: 0.12,
                noise: 0.008,
                flicker: 0.05,
                ref_block: 6,
                ref_err: 0.02,
                ref_holes: 0.15,
                ref_outliers: 0.01,
            },
            "hard" => Difficulty {
                blur_sigma: 2.0,
                bias_amp: 0.25,
                gamma_spread: 0.2,
                noise: 0.015,
                flicker: 0.1,
                ref_block: 8,
                ref_err: 0.03,
                ref_holes: 0.25,
                ref_outliers: 0.02,
            },
            _ => return None,
        })
    }
}

/// Per-view constants of the prior, drawn once.
#[derive(Clone, Debug)]
pub struct ViewPrior {
    gamma: f64,
    scale: f64,
    /// (fx, fy cycles per image, phase, drift rad/s) for three bias terms.
    terms: [(f64, f64, f64, f64); 3],
}

impl ViewPrior {
    pub fn draw(d: &Difficulty, rng: &mut impl Rng) -> ViewPrior {
        let mut term = || (rng.gen_range(0.3..1.5), rng.gen_range(0.3..1.5), rng.gen_range(0.0..6.3), rng.gen_range(0.5..2.0));
        let terms = [term(), term(), term()];
        ViewPrior { gamma: 1.0 + rng.gen_range(-d.gamma_spread..=d.gamma_spread), scale: (rng.gen_range(-1.2f64..1.2)).exp(), terms }
    }
}

fn gaussian_blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let ks: f64 = k.iter().sum();
    let pass = |src: &[f64], horiz: bool| -> Vec<f64> {
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let o = j as isize - r;
                    let (xx, yy) = if horiz {
                        ((x as isize + o).clamp(0, w as isize - 1) as usize, y)
                    } else {
                        (x, (y as isize + o).clamp(0, h as isize - 1) as usize)
                    };
                    s += kv * src[yy * w + xx];
                }
                out[y * w + x] = s / ks;
            }
        }
        out
    };
    pass(&pass(src, true), false)
}

/// Monocular disparity prior for one (view, frame) from GT z-depth (0 = none).
pub fn mono_prior(depth: &[f32], w: usize, h: usize, t: f64, vp: &ViewPrior, d: &Difficulty, rng: &mut impl Rng) -> Vec<f32> {
    let far = depth.iter().copied().fold(0.0f32, f32::max).max(1e-3) as f64;
    let disp: Vec<f64> = depth.iter().map(|&z| if z > 0.0 { 1.0 / z as f64 } else { 1.0 / far }).collect();
    let soft = gaussian_blur(&disp, w, h, d.blur_sigma);
    // Per-frame flicker of the bias terms and of the affine map.
    let fl: Vec<f64> = (0..3)
        .map(|_| {
            1.0 + d.flicker
                * {
                    let n: f64 = StandardNormal.sample(rng);
                    n
                }
                * 3.0
        })
        .collect();
    let s = vp.scale
        * (1.0
            + d.flicker * {
                let n: f64 = StandardNormal.sample(rng);
                n
            });
    let mean_soft = soft.iter().sum::<f64>() / soft.len() as f64;
    let o = rng.gen_range(0.0..0.3) * s * mean_soft;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x as f64 + 0.5) / w as f64, (y as f64 + 0.5) / h as f64);
            let bias: f64 = vp
                .terms
                .iter()
                .zip(&fl)
                .map(|(&(fx, fy, ph, om), f)| f * (std::f64::consts::TAU * (fx * u + fy * v) + ph + om * t).cos())
                .sum::<f64>()
                / 3.0;
            let dv = (soft[y * w + x] / mean_soft).powf(vp.gamma) * mean_soft * (1.0 + d.bias_amp * bias);
            let n: f64 = StandardNormal.sample(rng);
            out.push(((s * dv + o) * (1.0 + d.noise * n)).max(0.0) as f32);
        }
    }
    out
}

/// Smooth world-space relative error field shared by all views (multi-view consistent).
#[derive(Clone, Debug)]
pub struct WorldError {
    k: [DVec3; 2],
    phase: [f64; 2],
}

impl WorldError {
    pub fn draw(rng: &mut impl Rng) -> WorldError {
        let mut k = || {
            DVec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)).normalize() * rng.gen_range(1.5..3.5)
        };
        let k = [k(), k()];
        WorldError { k, phase: [rng.gen_range(0.0..6.3), rng.gen_range(0.0..6.3)] }
    }
    pub fn at(&self, p: DVec3) -> f64 {
        0.5 * ((self.k[0].dot(p) + self.phase[0]).sin() + (self.k[1].dot(p) + self.phase[1]).sin())
    }
}

/// Reference depth (0 = none) and confidence for one (view, frame).
#[allow(clippy::too_many_arguments)]
pub fn reference(
    cam: &Camera,
    depth: &[f32],
    dynamic: &[bool],
    we: &WorldError,
    d: &Difficulty,
    hole_seed: u64,
    rng: &mut impl Rng,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (cam.width, cam.height);
    let b = d.ref_block;
    let (bw, bh) = (w.div_ceil(b), h.div_ceil(b));
    // Block-centre samples and the depth range inside each block.
    let mut bz = vec![0.0f64; bw * bh];
    let mut brange = vec![0.0f64; bw * bh];
    for by in 0..bh {
        for bx in 0..bw {
            let (cx, cy) = ((bx * b + b / 2).min(w - 1), (by * b + b / 2).min(h - 1));
            bz[by * bw + bx] = depth[cy * w + cx] as f64;
            let mut lo = f64::INFINITY;
            let mut hi = 0.0f64;
            for y in by * b..((by + 1) * b).min(h) {
                for x in bx * b..((bx + 1) * b).min(w) {
                    let z = depth[y * w + x] as f64;
                    lo = lo.min(z);
                    hi = hi.max(z);
                }
            }
            brange[by * bw + bx] = if lo > 0.0 { hi / lo - 1.0 } else { f64::INFINITY };
        }
    }
    let mut rd = vec![0.0f32; w * h];
    let mut rc = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if depth[i] <= 0.0 {
                continue;
            }
            // Bilinear interpolation of block centres: low detail, smooth across edges.
            let fx = ((x as f64 + 0.5) / b as f64 - 0.5).clamp(0.0, (bw - 1) as f64);
            let fy = ((y as f64 + 0.5) / b as f64 - 0.5).clamp(0.0, (bh - 1) as f64);
            let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(bw - 1), (y0 + 1).min(bh - 1));
            let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
            let g = |xx: usize, yy: usize| bz[yy * bw + xx];
            let z = (g(x0, y0) * (1.0 - ax) + g(x1, y0) * ax) * (1.0 - ay) + (g(x0, y1) * (1.0 - ax) + g(x1, y1) * ax) * ay;
            let edge = brange[(y / b) * bw + x / b];
            let hole = value_noise(DVec2::new(x as f64 / 9.0, y as f64 / 9.0), hole_seed) < d.ref_holes * 1.6 - 0.2;
            if z <= 0.0 || edge > 0.3 || hole {
                continue;
            }
            let p = cam.unproject_pixel(x, y, z);
            let mut zr = z * (1.0 + d.ref_err * we.at(p));
            let mut conf = 0.95 - 1.5 * edge.min(0.3);
            if dynamic[i] {
                if rng.gen::<f64>() < 0.5 {
                    continue;
                }
                let n: f64 = StandardNormal.sample(rng);
                zr *= 1.0 + 3.0 * d.ref_err * n;
                conf *= 0.4;
            }
            if rng.gen::<f64>() < d.ref_outliers {
                zr *= rng.gen_range(0.7..1.3);
                conf = rng.gen_range(0.05..0.6);
            }
            conf += rng.gen_range(-0.05..0.05);
            rd[i] = zr.max(0.0) as f32;
            rc[i] = conf.clamp(0.05, 1.0) as f32;
        }
    }
    (rd, rc)
}
