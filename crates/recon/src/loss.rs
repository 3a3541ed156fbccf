//! Stage 2 image and depth losses with gradients w.r.t. the rendered maps:
//! (1 - lambda) L1 + lambda D-SSIM (`lambda_dssim`; 3DGS 0.2; 11x11 Gaussian window, sigma 1.5,
//! reflect padding), and confidence-weighted L1 on the expected depth.

use uf_metrics::image::{gaussian_kernel as kernel, refl};

/// `v` as `n` zeros, reusing its allocation (the losses' gradient and working maps).
pub(crate) fn zeroed(v: &mut Vec<f64>, n: usize) {
    v.clear();
    v.resize(n, 0.0);
}

/// The filter's working rows, kept across calls.
#[derive(Clone, Default)]
struct FilterBuffers {
    /// The horizontal (forward) or vertical (adjoint) pass over the padded rows.
    t: Vec<f64>,
    padded: Vec<f64>,
    /// Padded column / row -> source column / row.
    col: Vec<usize>,
    row: Vec<usize>,
}

/// Separable Gaussian filter (reflect padding) and its adjoint, into `out`. The image is
/// padded once (5 pixels, half-sample symmetric) and convolved tap by tap over whole rows
/// (loops the compiler vectorises); the adjoint convolves the transposed way and folds the
/// padding back onto the pixels it came from.
fn filter_into(src: &[f64], w: usize, h: usize, adjoint: bool, out: &mut Vec<f64>, b: &mut FilterBuffers) {
    let k = kernel();
    let (pw, ph) = (w + 10, h + 10);
    b.col.clear();
    b.col.extend((0..pw).map(|x| refl(x as isize - 5, w)));
    b.row.clear();
    b.row.extend((0..ph).map(|y| refl(y as isize - 5, h)));
    let (col, row) = (&b.col, &b.row);
    zeroed(&mut b.t, w * ph);
    zeroed(out, w * h);
    zeroed(&mut b.padded, pw);
    let (t, padded) = (&mut b.t, &mut b.padded);
    if !adjoint {
        // Horizontal pass over the padded rows, then vertical.
        for y in 0..ph {
            let s = &src[row[y] * w..(row[y] + 1) * w];
            padded.iter_mut().zip(col).for_each(|(p, &c)| *p = s[c]);
            let tr = &mut t[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                tr.iter_mut().zip(&padded[j..j + w]).for_each(|(o, &v)| *o += kj * v);
            }
        }
        for y in 0..h {
            let o = &mut out[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                o.iter_mut().zip(&t[(y + j) * w..(y + j + 1) * w]).for_each(|(o, &v)| *o += kj * v);
            }
        }
    } else {
        for y in 0..h {
            let s = &src[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                t[(y + j) * w..(y + j + 1) * w].iter_mut().zip(s).for_each(|(o, &v)| *o += kj * v);
            }
        }
        for y in 0..ph {
            padded.iter_mut().for_each(|p| *p = 0.0);
            let tr = &t[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                padded[j..j + w].iter_mut().zip(tr).for_each(|(p, &v)| *p += kj * v);
            }
            let o = &mut out[row[y] * w..(row[y] + 1) * w];
            padded.iter().zip(col).for_each(|(&p, &c)| o[c] += p);
        }
    }
}

#[cfg(test)]
fn filter(src: &[f64], w: usize, h: usize, adjoint: bool) -> Vec<f64> {
    let mut out = Vec::new();
    filter_into(src, w, h, adjoint, &mut out, &mut FilterBuffers::default());
    out
}

/// One channel's maps in `ssim_channel`, kept across calls.
#[derive(Clone, Default)]
struct ChannelBuffers {
    /// x, y, x^2, y^2, xy; their filtered means; the three adjoint inputs; two adjoint outputs.
    maps: [Vec<f64>; 15],
    /// d(mean SSIM)/dx (first the third adjoint output).
    grad: Vec<f64>,
    filter: FilterBuffers,
}

/// The buffers of `photometric_into`, kept across views (one set per colour channel).
#[derive(Clone, Default)]
pub struct PhotoBuffers {
    ch: [ChannelBuffers; 3],
}

/// Mean SSIM of channel c of two h x w x 3 images (x rendered, y the target); d(mean SSIM)/dx
/// is left in `b.grad`.
fn ssim_channel(render: &[f64], target: &[f32], c: usize, w: usize, h: usize, b: &mut ChannelBuffers) -> f64 {
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let np = w * h;
    let n = np as f64;
    let [x, y, xx, yy, xy, mx, my, exx, eyy, exy, dmx, dexx, dexy, gm, gxx] = &mut b.maps;
    let g = &mut b.grad;
    for (v, f) in [(&mut *x, 0), (&mut *y, 1), (&mut *xx, 2), (&mut *yy, 3), (&mut *xy, 4)] {
        v.clear();
        v.extend((0..np).map(|i| {
            let (a, t) = (render[3 * i + c], target[3 * i + c] as f64);
            [a, t, a * a, t * t, a * t][f]
        }));
    }
    for (src, out) in [(&*x, &mut *mx), (&*y, &mut *my), (&*xx, &mut *exx), (&*yy, &mut *eyy), (&*xy, &mut *exy)] {
        filter_into(src, w, h, false, out, &mut b.filter);
    }
    for v in [&mut *dmx, &mut *dexx, &mut *dexy] {
        v.resize(np, 0.0);
    }
    let mut s = 0.0;
    for i in 0..np {
        let (a1, a2) = (2.0 * mx[i] * my[i] + c1, 2.0 * (exy[i] - mx[i] * my[i]) + c2);
        let (b1, b2) = (mx[i] * mx[i] + my[i] * my[i] + c1, (exx[i] - mx[i] * mx[i]) + (eyy[i] - my[i] * my[i]) + c2);
        let v = a1 * a2 / (b1 * b2);
        s += v / n;
        dmx[i] = ((2.0 * my[i] * a2 - 2.0 * my[i] * a1) / (b1 * b2) - v * (2.0 * mx[i] / b1 - 2.0 * mx[i] / b2)) / n;
        dexx[i] = -v / b2 / n;
        dexy[i] = 2.0 * a1 / (b1 * b2) / n;
    }
    // gm, gxx and g (holding the xy term first) are the adjoint filters of the three.
    filter_into(dmx, w, h, true, gm, &mut b.filter);
    filter_into(dexx, w, h, true, gxx, &mut b.filter);
    filter_into(dexy, w, h, true, g, &mut b.filter);
    for i in 0..np {
        g[i] = gm[i] + 2.0 * x[i] * gxx[i] + y[i] * g[i];
    }
    s
}

/// Photometric loss (1 - lambda) L1 + lambda (1 - SSIM) over h x w x 3 images; returns the
/// loss and dL/d(render).
pub fn photometric(render: &[f64], target: &[f32], w: usize, h: usize, lambda: f64) -> (f64, Vec<f64>) {
    let mut g = Vec::new();
    let l = photometric_into(render, target, w, h, lambda, &mut g, &mut PhotoBuffers::default());
    (l, g)
}

/// [`photometric`] with its gradient written to `g` and its working maps in `b`: a training
/// loop that keeps both allocates nothing per view.
pub fn photometric_into(render: &[f64], target: &[f32], w: usize, h: usize, lambda: f64, g: &mut Vec<f64>, b: &mut PhotoBuffers) -> f64 {
    let n = render.len() as f64;
    zeroed(g, render.len());
    let mut l1 = 0.0;
    for i in 0..render.len() {
        let d = render[i] - target[i] as f64;
        l1 += d.abs() / n;
        g[i] = (1.0 - lambda) * d.signum() / n;
    }
    use rayon::prelude::*;
    let mut per = [0.0; 3];
    per.par_iter_mut().zip(b.ch.par_iter_mut()).enumerate().for_each(|(c, (s, cb))| *s = ssim_channel(render, target, c, w, h, cb));
    let mut ssim = 0.0;
    for (c, (s, cb)) in per.iter().zip(&b.ch).enumerate() {
        ssim += s / 3.0;
        let gs = &cb.grad;
        for i in 0..w * h {
            g[3 * i + c] -= lambda * gs[i] / 3.0;
        }
    }
    (1.0 - lambda) * l1 + lambda * (1.0 - ssim)
}

/// Confidence-weighted L1 between expected depth (depth_sum / alpha) and a target depth
/// (0 = none); gradients w.r.t. depth_sum and alpha.
pub fn depth_l1(depth_sum: &[f64], alpha: &[f64], target: &[f32], conf: &[f32], weight: f64) -> (f64, Vec<f64>, Vec<f64>) {
    let (mut gd, mut ga) = (Vec::new(), Vec::new());
    let l = depth_l1_into(depth_sum, alpha, target, conf, weight, &mut gd, &mut ga);
    (l, gd, ga)
}

/// [`depth_l1`] with its gradients written to `gd` (depth_sum) and `ga` (alpha).
pub fn depth_l1_into(
    depth_sum: &[f64],
    alpha: &[f64],
    target: &[f32],
    conf: &[f32],
    weight: f64,
    gd: &mut Vec<f64>,
    ga: &mut Vec<f64>,
) -> f64 {
    zeroed(gd, depth_sum.len());
    zeroed(ga, depth_sum.len());
    let valid = target.iter().zip(alpha).filter(|(&t, &a)| t > 0.0 && a > 0.05).count().max(1) as f64;
    let mut l = 0.0;
    for i in 0..depth_sum.len() {
        if target[i] <= 0.0 || alpha[i] <= 0.05 {
            continue;
        }
        let e = depth_sum[i] / alpha[i];
        let r = e - target[i] as f64;
        let k = weight * conf[i] as f64 / valid;
        l += k * r.abs();
        let de = k * r.signum();
        gd[i] = de / alpha[i];
        ga[i] = -de * depth_sum[i] / (alpha[i] * alpha[i]);
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filter_adjoint_is_the_transpose() {
        // <F x, y> = <x, F^T y> for random x, y.
        let (w, h) = (17, 9);
        let x: Vec<f64> = (0..w * h).map(|i| ((i * 7919) % 97) as f64 / 97.0).collect();
        let y: Vec<f64> = (0..w * h).map(|i| ((i * 104729) % 89) as f64 / 89.0 - 0.5).collect();
        let fx = filter(&x, w, h, false);
        let fty = filter(&y, w, h, true);
        let a: f64 = fx.iter().zip(&y).map(|(p, q)| p * q).sum();
        let b: f64 = x.iter().zip(&fty).map(|(p, q)| p * q).sum();
        assert!((a - b).abs() < 1e-10, "{a} vs {b}");
        // A constant image is preserved (normalised kernel, symmetric padding).
        let c = filter(&vec![0.7; w * h], w, h, false);
        assert!(c.iter().all(|v| (v - 0.7).abs() < 1e-12));
    }

    #[test]
    fn kernel_is_normalised_gaussian() {
        let k = kernel();
        let s: f64 = k.iter().sum();
        assert!((s - 1.0).abs() < 1e-12);
        assert!((k[4] / k[5] - (-1.0f64 / 4.5).exp()).abs() < 1e-12);
    }

    #[test]
    fn photometric_and_depth_gradients_match_finite_differences() {
        let (w, h) = (13, 11);
        let r: Vec<f64> = (0..w * h * 3).map(|i| 0.5 + 0.4 * ((i * 7919 % 101) as f64 / 101.0 - 0.5)).collect();
        let t: Vec<f32> = (0..w * h * 3).map(|i| (0.3123 + 0.5 * ((i * 104729 % 89) as f64 / 89.0)) as f32).collect();
        let hh = 1e-6;
        for lam in [0.0, 1.0, 0.2] {
            let (_, g) = photometric(&r, &t, w, h, lam);
            for i in (0..r.len()).step_by(7) {
                let mut p = r.clone();
                p[i] += hh;
                let mut m = r.clone();
                m[i] -= hh;
                let fd = (photometric(&p, &t, w, h, lam).0 - photometric(&m, &t, w, h, lam).0) / (2.0 * hh);
                assert!((fd - g[i]).abs() < 1e-4 * fd.abs().max(1e-4), "lambda {lam} [{i}]: {fd} vs {}", g[i]);
            }
        }
        let ds: Vec<f64> = (0..20).map(|i| 1.0 + i as f64 * 0.1).collect();
        let al: Vec<f64> = (0..20).map(|i| 0.3 + i as f64 * 0.03).collect();
        let tg: Vec<f32> = (0..20).map(|i| if i % 3 == 0 { 0.0 } else { 2.0 + i as f32 * 0.05 }).collect();
        let cf: Vec<f32> = (0..20).map(|i| 0.5 + i as f32 * 0.02).collect();
        let (_, gd, ga) = depth_l1(&ds, &al, &tg, &cf, 1.5);
        for i in 0..20 {
            for (x, gg, is_d) in [(&ds, &gd, true), (&al, &ga, false)] {
                let mut p = x.clone();
                p[i] += hh;
                let mut m = x.clone();
                m[i] -= hh;
                let (lp, lm) = if is_d {
                    (depth_l1(&p, &al, &tg, &cf, 1.5).0, depth_l1(&m, &al, &tg, &cf, 1.5).0)
                } else {
                    (depth_l1(&ds, &p, &tg, &cf, 1.5).0, depth_l1(&ds, &m, &tg, &cf, 1.5).0)
                };
                let fd = (lp - lm) / (2.0 * hh);
                assert!((fd - gg[i]).abs() < 1e-6, "{i}");
            }
        }
    }
}
