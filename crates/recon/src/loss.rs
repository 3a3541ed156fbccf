//! Stage 2 image and depth losses with gradients w.r.t. the rendered maps:
//! (1 - 0.2) L1 + 0.2 D-SSIM (11x11 Gaussian window, sigma 1.5, reflect padding), and
//! confidence-weighted L1 on the expected depth.

use uf_metrics::image::{gaussian_kernel as kernel, refl};

/// Separable Gaussian filter (reflect padding) and its adjoint. The image is padded once
/// (5 pixels, half-sample symmetric) and convolved tap by tap over whole rows (loops the
/// compiler vectorises); the adjoint convolves the transposed way and folds the padding back
/// onto the pixels it came from.
fn filter(src: &[f64], w: usize, h: usize, adjoint: bool) -> Vec<f64> {
    let k = kernel();
    let (pw, ph) = (w + 10, h + 10);
    // Padded column / row -> source column / row.
    let col: Vec<usize> = (0..pw).map(|x| refl(x as isize - 5, w)).collect();
    let row: Vec<usize> = (0..ph).map(|y| refl(y as isize - 5, h)).collect();
    if !adjoint {
        // Horizontal pass over the padded rows, then vertical.
        let mut t = vec![0.0; w * ph];
        let mut padded = vec![0.0; pw];
        for y in 0..ph {
            let s = &src[row[y] * w..(row[y] + 1) * w];
            padded.iter_mut().zip(&col).for_each(|(p, &c)| *p = s[c]);
            let tr = &mut t[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                tr.iter_mut().zip(&padded[j..j + w]).for_each(|(o, &v)| *o += kj * v);
            }
        }
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            let o = &mut out[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                o.iter_mut().zip(&t[(y + j) * w..(y + j + 1) * w]).for_each(|(o, &v)| *o += kj * v);
            }
        }
        out
    } else {
        let mut t = vec![0.0; w * ph];
        for y in 0..h {
            let s = &src[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                t[(y + j) * w..(y + j + 1) * w].iter_mut().zip(s).for_each(|(o, &v)| *o += kj * v);
            }
        }
        let mut out = vec![0.0; w * h];
        let mut padded = vec![0.0; pw];
        for y in 0..ph {
            padded.iter_mut().for_each(|p| *p = 0.0);
            let tr = &t[y * w..(y + 1) * w];
            for (j, &kj) in k.iter().enumerate() {
                padded[j..j + w].iter_mut().zip(tr).for_each(|(p, &v)| *p += kj * v);
            }
            let o = &mut out[row[y] * w..(row[y] + 1) * w];
            padded.iter().zip(&col).for_each(|(&p, &c)| o[c] += p);
        }
        out
    }
}

/// Mean SSIM of one channel pair and d(mean SSIM)/dx.
fn ssim_channel(x: &[f64], y: &[f64], w: usize, h: usize) -> (f64, Vec<f64>) {
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let n = (w * h) as f64;
    let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
    let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
    let xy: Vec<f64> = x.iter().zip(y).map(|(a, b)| a * b).collect();
    let (mx, my, exx, eyy, exy) =
        (filter(x, w, h, false), filter(y, w, h, false), filter(&xx, w, h, false), filter(&yy, w, h, false), filter(&xy, w, h, false));
    let (mut s, mut dmx, mut dexx, mut dexy) = (0.0, vec![0.0; w * h], vec![0.0; w * h], vec![0.0; w * h]);
    for i in 0..w * h {
        let (a1, a2) = (2.0 * mx[i] * my[i] + c1, 2.0 * (exy[i] - mx[i] * my[i]) + c2);
        let (b1, b2) = (mx[i] * mx[i] + my[i] * my[i] + c1, (exx[i] - mx[i] * mx[i]) + (eyy[i] - my[i] * my[i]) + c2);
        let v = a1 * a2 / (b1 * b2);
        s += v / n;
        dmx[i] = ((2.0 * my[i] * a2 - 2.0 * my[i] * a1) / (b1 * b2) - v * (2.0 * mx[i] / b1 - 2.0 * mx[i] / b2)) / n;
        dexx[i] = -v / b2 / n;
        dexy[i] = 2.0 * a1 / (b1 * b2) / n;
    }
    let (gm, gxx, gxy) = (filter(&dmx, w, h, true), filter(&dexx, w, h, true), filter(&dexy, w, h, true));
    let g = (0..w * h).map(|i| gm[i] + 2.0 * x[i] * gxx[i] + y[i] * gxy[i]).collect();
    (s, g)
}

/// Photometric loss (1 - lambda) L1 + lambda (1 - SSIM) over h x w x 3 images; returns the
/// loss and dL/d(render).
pub fn photometric(render: &[f64], target: &[f32], w: usize, h: usize, lambda: f64) -> (f64, Vec<f64>) {
    let n = render.len() as f64;
    let mut g = vec![0.0; render.len()];
    let mut l1 = 0.0;
    for i in 0..render.len() {
        let d = render[i] - target[i] as f64;
        l1 += d.abs() / n;
        g[i] = (1.0 - lambda) * d.signum() / n;
    }
    use rayon::prelude::*;
    let per: Vec<(f64, Vec<f64>)> = (0..3)
        .into_par_iter()
        .map(|c| {
            let x: Vec<f64> = (0..w * h).map(|i| render[3 * i + c]).collect();
            let y: Vec<f64> = (0..w * h).map(|i| target[3 * i + c] as f64).collect();
            ssim_channel(&x, &y, w, h)
        })
        .collect();
    let mut ssim = 0.0;
    for (c, (s, gs)) in per.into_iter().enumerate() {
        ssim += s / 3.0;
        for i in 0..w * h {
            g[3 * i + c] -= lambda * gs[i] / 3.0;
        }
    }
    ((1.0 - lambda) * l1 + lambda * (1.0 - ssim), g)
}

/// Confidence-weighted L1 between expected depth (depth_sum / alpha) and a target depth
/// (0 = none); gradients w.r.t. depth_sum and alpha.
pub fn depth_l1(depth_sum: &[f64], alpha: &[f64], target: &[f32], conf: &[f32], weight: f64) -> (f64, Vec<f64>, Vec<f64>) {
    let mut gd = vec![0.0; depth_sum.len()];
    let mut ga = vec![0.0; depth_sum.len()];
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
    (l, gd, ga)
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
