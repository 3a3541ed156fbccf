//! Per-frame surfels for moving parts: a splat may carry a lifespan, a Gaussian in time
//! (centre frame, 1/sigma in frames) that scales its opacity, as in Spacetime Gaussians'
//! temporal opacity. Static splats have 1/sigma = 0 and are always on. Large motions (a person
//! walking across the room) are beyond what a HexPlane deformation learns from a frame-0
//! canonical set, while the aligned depth gives every frame's geometry; splats initialised from
//! it at each frame and shown only near that frame represent the motion directly.

use uf_splat::{Gaussians, ParamGrad};

/// [centre frame, 1/sigma (frames^-1)]; 1/sigma = 0 means static.
pub type Lifespan = [f64; 2];

/// Splats whose temporal factor falls below this are left out of a frame's render (at the
/// initial opacity 0.1 their alpha would already be under the rasteriser's 1/255).
pub const MIN_FACTOR: f64 = 0.01;

/// Temporal opacity factor of a splat at `frame`.
pub fn factor(l: Lifespan, frame: f64) -> f64 {
    let u = (frame - l[0]) * l[1];
    (-0.5 * u * u).exp()
}

/// The splats visible at `frame` and their factors (all of them, factor 1, when every splat is static).
pub fn active(life: &[Lifespan], frame: usize) -> (Vec<usize>, Vec<f64>) {
    let (mut idx, mut fac) = (Vec::new(), Vec::new());
    active_into(life, frame, &mut idx, &mut fac);
    (idx, fac)
}

/// [`active`] into `idx` and `fac`, reusing their allocations.
pub fn active_into(life: &[Lifespan], frame: usize, idx: &mut Vec<usize>, fac: &mut Vec<f64>) {
    idx.clear();
    fac.clear();
    for (i, &l) in life.iter().enumerate() {
        let f = factor(l, frame as f64);
        if f >= MIN_FACTOR {
            idx.push(i);
            fac.push(f);
        }
    }
}

/// The splats `idx` of `g`, in that order.
pub fn select(g: &Gaussians, idx: &[usize]) -> Gaussians {
    g.gather(idx)
}

/// The logistic function (opacity logits to opacities).
pub(crate) fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Replaces each opacity logit o by logit(sigmoid(o) * factor).
pub fn fade(g: &mut Gaussians, fac: &[f64]) {
    for (o, &f) in g.opacity.iter_mut().zip(fac) {
        if f < 1.0 {
            let a = sigmoid(*o) * f;
            *o = (a / (1.0 - a)).ln();
        }
    }
}

/// Chains opacity gradients through `fade`: d logit(s f) / d o = (1 - s) / (1 - s f), with s =
/// sigmoid(o) of the unfaded logits `opacity`.
pub fn fade_backward(dg: &mut [ParamGrad], opacity: &[f64], fac: &[f64]) {
    for ((p, &o), &f) in dg.iter_mut().zip(opacity).zip(fac) {
        if f < 1.0 {
            let s = sigmoid(o);
            p.opacity *= (1.0 - s) / (1.0 - s * f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fade_gradient_matches_finite_differences() {
        // L = sum_i w_i * logit(sigmoid(o_i) f_i); dL/do_i by the chain rule against f64 central differences.
        let o = [-2.0, 0.3, 1.5, 4.0];
        let f = [0.05, 0.5, 0.99, 1.0];
        let w = [0.7, -1.3, 2.0, 0.4];
        let loss = |o: &[f64]| {
            let mut g = Gaussians::default();
            for &v in o {
                g.push([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 2], v, [0.5; 3]);
            }
            fade(&mut g, &f);
            g.opacity.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut dg: Vec<ParamGrad> = w.iter().map(|&v| ParamGrad { opacity: v, ..Default::default() }).collect();
        fade_backward(&mut dg, &o, &f);
        let h = 1e-6;
        for i in 0..4 {
            let (mut p, mut m) = (o, o);
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&p) - loss(&m)) / (2.0 * h);
            assert!((fd - dg[i].opacity).abs() <= 1e-7 * fd.abs().max(1.0), "{i}: {fd} vs {}", dg[i].opacity);
        }
    }

    #[test]
    fn lifespans_select_the_frames_near_their_centre() {
        let life = [[0.0, 0.0], [5.0, 1.0 / 0.6], [9.0, 1.0 / 0.6]];
        let (idx, fac) = active(&life, 5);
        assert_eq!(idx, vec![0, 1]);
        assert_eq!(fac, vec![1.0, 1.0]);
        // One frame away: exp(-0.5 / 0.36).
        let (idx, fac) = active(&life, 6);
        assert_eq!(idx, vec![0, 1]);
        assert!((fac[1] - (-0.5f64 / 0.36).exp()).abs() < 1e-12);
        // Two frames away is below MIN_FACTOR (exp(-5.6)).
        assert_eq!(active(&life, 3).0, vec![0]);
    }
}
