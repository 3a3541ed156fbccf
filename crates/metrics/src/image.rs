//! PSNR (data range 1) and SSIM (11x11 Gaussian window, sigma 1.5, C1 = 0.01^2,
//! C2 = 0.03^2, population covariance: scikit-image with gaussian_weights=True,
//! use_sample_covariance=False, channels averaged). Images are row-major HxWxC in [0, 1].

/// PSNR in dB with data range 1 (infinite for identical images is capped at 100 dB).
pub fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse: f64 = a.iter().zip(b).map(|(&x, &y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len().max(1) as f64;
    if mse <= 1e-10 {
        return 100.0;
    }
    -10.0 * mse.log10()
}

/// Normalised 11-tap Gaussian window, sigma 1.5 (skimage / scipy truncate 3.5).
pub fn gaussian_kernel() -> [f64; 11] {
    let mut k = [0.0; 11];
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - 5.0;
        *v = (-x * x / (2.0 * 1.5 * 1.5)).exp();
    }
    let s: f64 = k.iter().sum();
    k.map(|v| v / s)
}

/// Index reflection of scipy's 'reflect' mode (half-sample symmetric).
pub fn refl(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    loop {
        if i < 0 {
            i = -i - 1;
        } else if i >= n {
            i = 2 * n - i - 1;
        } else {
            return i as usize;
        }
    }
}

/// Separable Gaussian filter with reflect padding (scipy's 'reflect' = half-sample symmetric,
/// as skimage uses via scipy.ndimage).
fn filter(src: &[f64], w: usize, h: usize) -> Vec<f64> {
    let k = gaussian_kernel();
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = (0..11).map(|j| k[j] * src[y * w + refl(x as isize + j as isize - 5, w)]).sum();
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = (0..11).map(|j| k[j] * tmp[refl(y as isize + j as isize - 5, h) * w + x]).sum();
        }
    }
    out
}

/// Mean SSIM over channels; skimage crops a border of (win_size - 1) / 2 = 5 pixels before
/// averaging.
pub fn ssim(a: &[f32], b: &[f32], w: usize, h: usize, channels: usize) -> f64 {
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let mut total = 0.0;
    for ch in 0..channels {
        let x: Vec<f64> = (0..w * h).map(|i| a[i * channels + ch] as f64).collect();
        let y: Vec<f64> = (0..w * h).map(|i| b[i * channels + ch] as f64).collect();
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let (ux, uy, uxx, uyy, uxy) = (filter(&x, w, h), filter(&y, w, h), filter(&xx, w, h), filter(&yy, w, h), filter(&xy, w, h));
        let (mut s, mut n) = (0.0, 0usize);
        for yy_ in 5..h.saturating_sub(5) {
            for xx_ in 5..w.saturating_sub(5) {
                let i = yy_ * w + xx_;
                let (vx, vy, cxy) = (uxx[i] - ux[i] * ux[i], uyy[i] - uy[i] * uy[i], uxy[i] - ux[i] * uy[i]);
                let num = (2.0 * ux[i] * uy[i] + c1) * (2.0 * cxy + c2);
                let den = (ux[i] * ux[i] + uy[i] * uy[i] + c1) * (vx + vy + c2);
                s += num / den;
                n += 1;
            }
        }
        total += s / n.max(1) as f64;
    }
    total / channels as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_and_ssim_on_hand_computable_cases() {
        let (w, h) = (24, 20);
        let a: Vec<f32> = (0..w * h * 3).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
        assert_eq!(psnr(&a, &a), 100.0);
        assert!((ssim(&a, &a, w, h, 3) - 1.0).abs() < 1e-12);
        // A constant offset of 0.1: MSE = 0.01 -> 20 dB.
        let b: Vec<f32> = a.iter().map(|v| v + 0.1).collect();
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-4);
        // SSIM of a constant shift only loses the luminance term: (2 mu mu' + C1) / (mu^2 + mu'^2 + C1) < 1.
        let s = ssim(&a, &b, w, h, 3);
        assert!(s < 1.0 && s > 0.9, "{s}");
    }
}

/// The paper's dynamic-region protocol (appendix): the bounding box of the dynamic mask is
/// cropped from an image and centred on a white canvas `pad` times its size (1.4). Returns
/// the canvas (h x w x 3) and its size, or None when the mask is empty.
pub fn dynamic_crop(img: &[f32], mask: &[bool], w: usize, h: usize, pad: f64) -> Option<(Vec<f32>, usize, usize)> {
    debug_assert_eq!(mask.len(), w * h);
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for (i, &m) in mask.iter().enumerate() {
        if m {
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 == usize::MAX {
        return None;
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let (cw, ch) = (((bw as f64 * pad).round() as usize).max(bw), ((bh as f64 * pad).round() as usize).max(bh));
    let (ox, oy) = ((cw - bw) / 2, (ch - bh) / 2);
    let mut out = vec![1.0f32; cw * ch * 3];
    for y in 0..bh {
        for x in 0..bw {
            let s = ((y0 + y) * w + x0 + x) * 3;
            let d = ((oy + y) * cw + ox + x) * 3;
            out[d..d + 3].copy_from_slice(&img[s..s + 3]);
        }
    }
    Some((out, cw, ch))
}

#[cfg(test)]
mod dyn_tests {
    use super::*;

    #[test]
    fn dynamic_crop_centres_the_box_on_white() {
        let (w, h) = (10, 8);
        let img: Vec<f32> = (0..w * h * 3).map(|i| (i % 7) as f32 / 10.0).collect();
        let mut mask = vec![false; w * h];
        for y in 2..4 {
            for x in 3..8 {
                mask[y * w + x] = true;
            }
        }
        let (c, cw, ch) = dynamic_crop(&img, &mask, w, h, 1.4).unwrap();
        assert_eq!((cw, ch), (7, 3));
        // Box is 5 x 2, canvas 7 x 3: offset (1, 0); corners outside the box are white.
        assert_eq!(&c[0..3], &[1.0, 1.0, 1.0]);
        assert_eq!(&c[3..6], &img[(2 * w + 3) * 3..(2 * w + 3) * 3 + 3]);
        assert!(dynamic_crop(&img, &vec![false; w * h], w, h, 1.4).is_none());
    }
}
