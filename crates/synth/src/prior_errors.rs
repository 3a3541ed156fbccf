//! Optional error families of the simulated monocular prior (issue 20), on top of the base
//! prior of `prior::mono_prior` (soft edges, a per-view gamma response, a drifting smooth
//! bias, a per-frame affine map, noise). Chosen by name (`synth --prior-errors`), with
//! amplitudes that follow the difficulty (`bias_amp` relative to medium's 0.12). Their random
//! constants come from streams of their own, so a scene without families is the same scene
//! it always was.
//!
//! - `scale`: a spatially varying scale, exp of a smooth field (a prior whose error is not one
//!   affine map per image but changes across it);
//! - `bleed`: foreground disparity bleeding over depth edges into the background, as dense
//!   predictors blur object boundaries outward;
//! - `drift`: a scale ramp across the image whose slope drifts slowly over time, per view
//!   (temporal inconsistency beyond flicker: a global scale per frame would be one affine map
//!   per image, which the per-frame affine init removes exactly);
//! - `dynamic`: moving parts (the scene's dynamic mask) at a scale of their own each frame.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// One family of prior error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    Scale,
    Bleed,
    Drift,
    Dynamic,
}

pub const NAMES: [&str; 4] = ["scale", "bleed", "drift", "dynamic"];

impl Family {
    pub fn named(name: &str) -> Result<Family, String> {
        Ok(match name {
            "scale" => Family::Scale,
            "bleed" => Family::Bleed,
            "drift" => Family::Drift,
            "dynamic" => Family::Dynamic,
            _ => return Err(format!("unknown prior error family '{name}' (one of {})", NAMES.join(", "))),
        })
    }
}

/// A view's constants of the chosen families, drawn once per view.
#[derive(Clone, Debug)]
pub struct ViewErrors {
    families: Vec<Family>,
    /// Amplitude relative to the medium difficulty.
    k: f64,
    /// Scale field: (cycles along u, along v, phase) of two cosines.
    scale_terms: [(f64, f64, f64); 2],
    /// Drift: angular rate (rad/s), phase and the ramp's direction in the image (rad).
    drift: (f64, f64, f64),
}

impl ViewErrors {
    pub fn draw(families: &[Family], bias_amp: f64, rng: &mut impl Rng) -> ViewErrors {
        let mut term = || (rng.gen_range(0.2..0.8), rng.gen_range(0.2..0.8), rng.gen_range(0.0..6.3));
        let scale_terms = [term(), term()];
        let drift = (rng.gen_range(0.5..2.0), rng.gen_range(0.0..6.3), rng.gen_range(0.0..6.3));
        ViewErrors { families: families.to_vec(), k: bias_amp / 0.12, scale_terms, drift }
    }

    /// Bleed radius in pixels (1 at easy, 2 at medium, 3 at hard).
    fn radius(&self) -> usize {
        (1.0 + self.k).round().max(1.0) as usize
    }

    /// Applies the families to one frame's prior (`w` x `h`, at time `t`); `dynamic` marks the
    /// moving pixels; `rng` is this (view, frame)'s stream.
    pub fn apply(&self, prior: &mut [f32], dynamic: &[bool], w: usize, h: usize, t: f64, rng: &mut impl Rng) {
        for &f in &self.families {
            match f {
                Family::Scale => {
                    for y in 0..h {
                        for x in 0..w {
                            let (u, v) = ((x as f64 + 0.5) / w as f64, (y as f64 + 0.5) / h as f64);
                            let field: f64 = (self.scale_terms.iter())
                                .map(|&(fu, fv, ph)| (std::f64::consts::TAU * (fu * u + fv * v) + ph).cos())
                                .sum::<f64>()
                                / 2.0;
                            prior[y * w + x] *= (0.35 * self.k * field).exp() as f32;
                        }
                    }
                }
                Family::Bleed => bleed(prior, w, h, self.radius()),
                Family::Drift => {
                    // Log scale +-0.3 k at the image's far sides along the ramp's direction,
                    // zero through its centre, the slope swinging over time.
                    let (rate, phase, dir) = self.drift;
                    let slope = 0.3 * self.k * (rate * t + phase).sin();
                    for y in 0..h {
                        for x in 0..w {
                            let (u, v) = ((x as f64 + 0.5) / w as f64 - 0.5, (y as f64 + 0.5) / h as f64 - 0.5);
                            prior[y * w + x] *= (2.0 * slope * (u * dir.cos() + v * dir.sin())).exp() as f32;
                        }
                    }
                }
                Family::Dynamic => {
                    let n: f64 = StandardNormal.sample(rng);
                    let s = (1.0 + 0.25 * self.k * n).max(0.2) as f32;
                    for (p, &d) in prior.iter_mut().zip(dynamic) {
                        if d {
                            *p *= s;
                        }
                    }
                }
            }
        }
    }
}

/// Each pixel takes the largest disparity within `r` pixels (a separable max filter): near
/// surfaces grow over their edges into what lies behind them.
fn bleed(p: &mut [f32], w: usize, h: usize, r: usize) {
    let pass = |src: &[f32], horiz: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (lo, hi) = if horiz { (x.saturating_sub(r), (x + r).min(w - 1)) } else { (y.saturating_sub(r), (y + r).min(h - 1)) };
                out[y * w + x] = (lo..=hi).map(|j| if horiz { src[y * w + j] } else { src[j * w + x] }).fold(f32::MIN, f32::max);
            }
        }
        out
    };
    let out = pass(&pass(p, true), false);
    p.copy_from_slice(&out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A near square (disparity 0.5) on a far background (0.2), the square marked dynamic.
    fn scene(w: usize, h: usize) -> (Vec<f32>, Vec<bool>) {
        let inside = |x: usize, y: usize| (20..40).contains(&x) && (10..30).contains(&y);
        let p = (0..w * h).map(|i| if inside(i % w, i / w) { 0.5 } else { 0.2 }).collect();
        let d = (0..w * h).map(|i| inside(i % w, i / w)).collect();
        (p, d)
    }

    fn with(f: Family, t: f64, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<bool>) {
        let (w, h) = (64, 40);
        let (base, dynamic) = scene(w, h);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let e = ViewErrors::draw(&[f], 0.12, &mut rng);
        let mut p = base.clone();
        e.apply(&mut p, &dynamic, w, h, t, &mut rng);
        (base, p, dynamic)
    }

    #[test]
    fn each_family_changes_the_prior_as_it_says() {
        let (w, h) = (64, 40);
        // scale: a smooth multiplicative field that varies across the image.
        let (base, p, _) = with(Family::Scale, 0.0, 1);
        let lr: Vec<f64> = p.iter().zip(&base).map(|(a, b)| (*a as f64 / *b as f64).ln()).collect();
        let mean = lr.iter().sum::<f64>() / lr.len() as f64;
        let sd = (lr.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / lr.len() as f64).sqrt();
        let step =
            (0..h).flat_map(|y| (1..w).map(move |x| (y, x))).map(|(y, x)| (lr[y * w + x] - lr[y * w + x - 1]).abs()).fold(0.0, f64::max);
        // A pixel step changes the log scale by at most 0.35 x (2 pi x 0.8 cycles) / w: the
        // field's steepest slope (both cosines at their highest frequency, in phase).
        let steepest = 0.35 * std::f64::consts::TAU * 0.8 / w as f64;
        assert!(sd > 0.05 && step <= steepest * 1.001, "scale field: sd {sd}, largest step {step} (bound {steepest})");
        // bleed: the background within 2 px of the square takes its disparity, the rest of the
        // background keeps its own.
        let (base, p, _) = with(Family::Bleed, 0.0, 2);
        assert_eq!((p[20 * w + 18], p[20 * w + 41], p[8 * w + 30]), (0.5, 0.5, 0.5));
        assert_eq!((p[20 * w + 17], p[20 * w + 42], p[5 * w + 5]), (base[20 * w + 17], base[20 * w + 42], base[5 * w + 5]));
        // drift: a scale ramp, 1 through the image's centre, opposite scales at opposite
        // corners, another ramp at another time.
        let (base, p0, _) = with(Family::Drift, 0.0, 3);
        let (_, p1, _) = with(Family::Drift, 1.5, 3);
        let lr = |p: &[f32], i: usize| (p[i] / base[i]).ln();
        let (first, last) = (0, w * h - 1);
        assert!((lr(&p0, first) + lr(&p0, last)).abs() < 1e-5, "ramp not odd about the centre");
        assert!(lr(&p0, first).abs() > 0.01 && (lr(&p0, first) - lr(&p1, first)).abs() > 0.01);
        // dynamic: moving pixels rescaled, static ones untouched.
        let (base, p, dynamic) = with(Family::Dynamic, 0.0, 4);
        let moved = p.iter().zip(&base).zip(&dynamic).filter(|((a, b), _)| a != b).map(|(_, d)| *d).collect::<Vec<_>>();
        assert!(!moved.is_empty() && moved.iter().all(|&d| d), "only dynamic pixels change");
        assert_eq!(Family::named("warp").unwrap_err(), "unknown prior error family 'warp' (one of scale, bleed, drift, dynamic)");
    }
}
