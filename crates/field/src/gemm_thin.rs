//! Products with few output columns, below the narrow kernel's width of 16: an MLP's last
//! layer (1 output in Stage 1, 9 in the Stage 2 deformation head). A packed GEMM would copy
//! the whole activation block to produce one column; direct dot products and row updates
//! do not. All orders of summation are fixed (deterministic).

use crate::scalar::Real;

/// Below this output width the MLP uses these loops.
pub const MAX_WIDTH: usize = 16;

/// Dot product with eight partial sums (vectorisable without reassociating floats).
#[inline]
fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut tail = T::ZERO;
    for (&x, &y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// out[r, o] = b[o] + sum_i x[r, i] w[o, i], then ReLU when `relu`; x: rows x fi, w: fo x fi.
pub fn forward<T: Real>(x: &[T], rows: usize, fi: usize, w: &[T], b: &[T], fo: usize, relu: bool, out: &mut [T]) {
    for r in 0..rows {
        let xr = &x[r * fi..(r + 1) * fi];
        for o in 0..fo {
            let v = b[o] + dot(xr, &w[o * fi..(o + 1) * fi]);
            out[r * fo + o] = if relu { v.max(T::ZERO) } else { v };
        }
    }
}

/// dw[o, i] += sum_r d[r, o] x[r, i]; d: rows x fo.
pub fn weight_grad<T: Real>(d: &[T], rows: usize, fo: usize, x: &[T], fi: usize, dw: &mut [T]) {
    for r in 0..rows {
        let xr = &x[r * fi..(r + 1) * fi];
        for o in 0..fo {
            let g = d[r * fo + o];
            for (a, &v) in dw[o * fi..(o + 1) * fi].iter_mut().zip(xr) {
                *a += g * v;
            }
        }
    }
}

/// dx[r, i] = sum_o d[r, o] w[o, i], zeroed where act[r, i] <= 0 when `act` is given.
pub fn input_grad<T: Real>(d: &[T], rows: usize, fo: usize, w: &[T], fi: usize, act: Option<&[T]>, dx: &mut [T]) {
    for r in 0..rows {
        let out = &mut dx[r * fi..(r + 1) * fi];
        out.iter_mut().for_each(|v| *v = T::ZERO);
        for o in 0..fo {
            let g = d[r * fo + o];
            for (a, &v) in out.iter_mut().zip(&w[o * fi..(o + 1) * fi]) {
                *a += g * v;
            }
        }
        if let Some(act) = act {
            for (a, &v) in out.iter_mut().zip(&act[r * fi..(r + 1) * fi]) {
                if v <= T::ZERO {
                    *a = T::ZERO;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thin_products_match_naive_sums() {
        let (rows, fi, fo) = (7, 21, 3);
        let x: Vec<f64> = (0..rows * fi).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1).collect();
        let w: Vec<f64> = (0..fo * fi).map(|i| ((i * 13 % 7) as f64 - 3.0) * 0.2).collect();
        let b = [0.3, -0.1, 0.05];
        let d: Vec<f64> = (0..rows * fo).map(|i| ((i * 5 % 9) as f64 - 4.0) * 0.3).collect();
        let mut out = vec![0.0; rows * fo];
        forward(&x, rows, fi, &w, &b, fo, true, &mut out);
        let mut dw = vec![1.0; fo * fi];
        weight_grad(&d, rows, fo, &x, fi, &mut dw);
        let mut dx = vec![9.0; rows * fi];
        input_grad(&d, rows, fo, &w, fi, Some(&x), &mut dx);
        for r in 0..rows {
            for o in 0..fo {
                let v: f64 = b[o] + (0..fi).map(|i| x[r * fi + i] * w[o * fi + i]).sum::<f64>();
                assert!((out[r * fo + o] - v.max(0.0)).abs() < 1e-12);
            }
            for i in 0..fi {
                let v: f64 = (0..fo).map(|o| d[r * fo + o] * w[o * fi + i]).sum();
                let want = if x[r * fi + i] > 0.0 { v } else { 0.0 };
                assert!((dx[r * fi + i] - want).abs() < 1e-12);
            }
        }
        for o in 0..fo {
            for i in 0..fi {
                let v: f64 = 1.0 + (0..rows).map(|r| d[r * fo + o] * x[r * fi + i]).sum::<f64>();
                assert!((dw[o * fi + i] - v).abs() < 1e-12);
            }
        }
    }
}
