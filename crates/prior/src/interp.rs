//! Separable resampling as (output x input) weight matrices, with the exact conventions of the
//! libraries the reference Depth Anything V2 code calls: OpenCV `INTER_CUBIC` for the input
//! resize, PyTorch `bicubic` (align_corners=False, explicit scale factor) for the position
//! embeddings and PyTorch `bilinear` (align_corners=True) inside the DPT head. A 2-D resize is
//! `Ry · X · Rxᵀ`, so the network applies them as matrix products.

/// Keys' cubic convolution weights for fractional offset `t`, with OpenCV's / PyTorch's A = -0.75.
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let w0 = ((A * (t + 1.0) - 5.0 * A) * (t + 1.0) + 8.0 * A) * (t + 1.0) - 4.0 * A;
    let w1 = ((A + 2.0) * t - (A + 3.0)) * t * t + 1.0;
    let u = 1.0 - t;
    let w2 = ((A + 2.0) * u - (A + 3.0)) * u * u + 1.0;
    [w0, w1, w2, 1.0 - w0 - w1 - w2]
}

/// Cubic resampling matrix where output sample `d` reads input coordinate `(d + 0.5) * step - 0.5`
/// and out-of-range taps are clamped to the border (both OpenCV and PyTorch do this).
fn cubic(n_in: usize, n_out: usize, step: f64) -> Vec<f32> {
    let mut m = vec![0f32; n_out * n_in];
    for d in 0..n_out {
        let src = (d as f64 + 0.5) * step - 0.5;
        let base = src.floor();
        let w = cubic_weights(src - base);
        for (k, wk) in w.iter().enumerate() {
            let i = (base as i64 - 1 + k as i64).clamp(0, n_in as i64 - 1) as usize;
            m[d * n_in + i] += *wk as f32;
        }
    }
    m
}

/// OpenCV `cv2.resize(..., interpolation=INTER_CUBIC)` along one axis (step = in / out).
pub fn opencv_cubic(n_in: usize, n_out: usize) -> Vec<f32> {
    cubic(n_in, n_out, n_in as f64 / n_out as f64)
}

/// PyTorch `F.interpolate(mode="bicubic", align_corners=False, scale_factor=s)` along one axis:
/// the output has `floor(n_in * s)` samples and the source step is `1 / s` (not in / out).
pub fn torch_bicubic_scale(n_in: usize, s: f64) -> (usize, Vec<f32>) {
    let n_out = (n_in as f64 * s).floor() as usize;
    (n_out, cubic(n_in, n_out, 1.0 / s))
}

/// PyTorch `F.interpolate(mode="bilinear", align_corners=True)` along one axis.
pub fn bilinear_align_corners(n_in: usize, n_out: usize) -> Vec<f32> {
    let mut m = vec![0f32; n_out * n_in];
    let step = if n_out > 1 { (n_in - 1) as f64 / (n_out - 1) as f64 } else { 0.0 };
    for d in 0..n_out {
        let src = d as f64 * step;
        let i0 = (src.floor() as usize).min(n_in - 1);
        let i1 = (i0 + 1).min(n_in - 1);
        let t = src - i0 as f64;
        m[d * n_in + i0] += (1.0 - t) as f32;
        m[d * n_in + i1] += t as f32;
    }
    m
}

/// Applies `Ry (oh x h) · X · Rxᵀ (w x ow)` to every channel of a CHW f32 image.
pub fn resize_chw(x: &[f32], c: usize, h: usize, w: usize, ry: &[f32], oh: usize, rx: &[f32], ow: usize) -> Vec<f32> {
    let mut out = vec![0f32; c * oh * ow];
    let mut tmp = vec![0f32; oh * w];
    for ch in 0..c {
        let src = &x[ch * h * w..(ch + 1) * h * w];
        tmp.iter_mut().for_each(|v| *v = 0.0);
        for oy in 0..oh {
            for iy in 0..h {
                let a = ry[oy * h + iy];
                if a != 0.0 {
                    for ix in 0..w {
                        tmp[oy * w + ix] += a * src[iy * w + ix];
                    }
                }
            }
        }
        let dst = &mut out[ch * oh * ow..(ch + 1) * oh * ow];
        for oy in 0..oh {
            for ox in 0..ow {
                let row = &rx[ox * w..(ox + 1) * w];
                dst[oy * ow + ox] = row.iter().zip(&tmp[oy * w..(oy + 1) * w]).map(|(a, b)| a * b).sum();
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_sum_to_one_and_identity_at_equal_size() {
        for (n_in, n_out) in [(7, 13), (13, 7), (4, 5)] {
            let (_, torch) = torch_bicubic_scale(n_in, n_out as f64 / n_in as f64);
            for m in [opencv_cubic(n_in, n_out), bilinear_align_corners(n_in, n_out), torch] {
                for row in m.chunks(n_in) {
                    assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
                }
            }
        }
        let id = opencv_cubic(6, 6);
        for d in 0..6 {
            for i in 0..6 {
                assert!((id[d * 6 + i] - if d == i { 1.0 } else { 0.0 }).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn bilinear_align_corners_keeps_corners_and_linear_ramps() {
        let m = bilinear_align_corners(4, 10);
        let ramp: Vec<f32> = (0..4).map(|i| 2.0 * i as f32 + 1.0).collect();
        for d in 0..10 {
            let v: f32 = (0..4).map(|i| m[d * 4 + i] * ramp[i]).sum();
            assert!((v - (1.0 + 6.0 * d as f32 / 9.0)).abs() < 1e-5);
        }
    }

    #[test]
    fn cubic_is_interpolating_and_matches_keys_weights() {
        // Upsampling by exactly 3 puts every third output on an input sample (offset t = 0):
        // the kernel must return that sample. Other outputs use Keys' weights at t = 1/3, 2/3.
        let (n_out, m) = torch_bicubic_scale(6, 3.0);
        assert_eq!(n_out, 18);
        let f: Vec<f32> = vec![0.3, -1.0, 2.0, 0.5, 4.0, -2.5];
        let at = |d: usize| (0..6).map(|i| m[d * 6 + i] * f[i]).sum::<f32>();
        for i in 1..6 {
            assert!((at(3 * i + 1) - f[i]).abs() < 1e-6);
        }
        // Keys (A = -0.75) at t = 1/3, from the kernel W(1/3+k) by hand: [-1/9, 43/54, 10/27, -1/18].
        let w = cubic_weights(1.0 / 3.0);
        let want = [-1.0 / 9.0, 43.0 / 54.0, 10.0 / 27.0, -1.0 / 18.0];
        for k in 0..4 {
            assert!((w[k] - want[k]).abs() < 1e-12, "{w:?}");
        }
    }
}
