//! Scalar abstraction over f32 / f64 with a strided GEMM from `matrixmultiply` (narrow f32
//! products go to `gemm_narrow`).

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + PartialOrd
    + std::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + std::iter::Sum
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn sqrt(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn abs(self) -> Self;
    fn max(self, o: Self) -> Self;
    fn min(self, o: Self) -> Self;
    /// C = alpha * A B + beta * C, with A m x k, B k x n, C m x n, arbitrary (row, col) strides.
    #[allow(clippy::too_many_arguments)]
    fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: &[Self],
        rsa: isize,
        csa: isize,
        b: &[Self],
        rsb: isize,
        csb: isize,
        beta: Self,
        c: &mut [Self],
        rsc: isize,
        csc: isize,
    );
    /// C (m x n, row-major with leading dimension ldc) = epilogue(A B): the MLP's layer
    /// products, fused into the narrow kernel where it applies.
    #[allow(clippy::too_many_arguments)]
    fn gemm_fused(
        m: usize,
        k: usize,
        n: usize,
        a: &[Self],
        rsa: isize,
        csa: isize,
        b: &[Self],
        rsb: isize,
        csb: isize,
        epi: Epilogue<Self>,
        c: &mut [Self],
        ldc: usize,
    );
}

/// What happens to a layer product before it is stored.
#[derive(Clone, Copy)]
pub enum Epilogue<'a, T> {
    /// + bias per column, then ReLU when `relu` (forward).
    BiasRelu { bias: &'a [T], relu: bool },
    /// Zero where `act` (C's layout) <= 0 (the ReLU's backward).
    ReluMask { act: &'a [T] },
}

/// `gemm_fused` as a GEMM plus one pass over C.
#[allow(clippy::too_many_arguments)]
fn gemm_fused_default<T: Real>(
    m: usize,
    k: usize,
    n: usize,
    a: &[T],
    rsa: isize,
    csa: isize,
    b: &[T],
    rsb: isize,
    csb: isize,
    epi: Epilogue<T>,
    c: &mut [T],
    ldc: usize,
) {
    match epi {
        Epilogue::BiasRelu { bias, relu } => {
            for r in 0..m {
                c[r * ldc..r * ldc + n].copy_from_slice(&bias[..n]);
            }
            T::gemm(m, k, n, T::ONE, a, rsa, csa, b, rsb, csb, T::ONE, c, ldc as isize, 1);
            if relu {
                for r in 0..m {
                    c[r * ldc..r * ldc + n].iter_mut().for_each(|v| *v = v.max(T::ZERO));
                }
            }
        }
        Epilogue::ReluMask { act } => {
            T::gemm(m, k, n, T::ONE, a, rsa, csa, b, rsb, csb, T::ZERO, c, ldc as isize, 1);
            for r in 0..m {
                for (g, &v) in c[r * ldc..r * ldc + n].iter_mut().zip(&act[r * ldc..r * ldc + n]) {
                    if v <= T::ZERO {
                        *g = T::ZERO;
                    }
                }
            }
        }
    }
}

fn check_extent(len: usize, rows: usize, cols: usize, rs: isize, cs: isize) {
    if rows == 0 || cols == 0 {
        return;
    }
    let last = (rows as isize - 1) * rs + (cols as isize - 1) * cs;
    assert!(rs >= 0 && cs >= 0 && (last as usize) < len, "GEMM operand out of bounds");
}

/// Per-type fast path for narrow products (f32 only); returns whether it ran.
trait Narrow: Sized {
    #[allow(clippy::too_many_arguments)]
    fn narrow(
        _m: usize,
        _k: usize,
        _n: usize,
        _alpha: Self,
        _a: &[Self],
        _rsa: isize,
        _csa: isize,
        _b: &[Self],
        _rsb: isize,
        _csb: isize,
        _beta: Self,
        _c: &mut [Self],
        _rsc: isize,
        _csc: isize,
    ) -> bool {
        false
    }
    #[allow(clippy::too_many_arguments)]
    fn fused(
        _m: usize,
        _k: usize,
        _n: usize,
        _a: &[Self],
        _rsa: isize,
        _csa: isize,
        _b: &[Self],
        _rsb: isize,
        _csb: isize,
        _epi: Epilogue<Self>,
        _c: &mut [Self],
        _ldc: usize,
    ) -> bool {
        false
    }
}

impl Narrow for f64 {}

impl Narrow for f32 {
    fn narrow(
        m: usize,
        k: usize,
        n: usize,
        alpha: f32,
        a: &[f32],
        rsa: isize,
        csa: isize,
        b: &[f32],
        rsb: isize,
        csb: isize,
        beta: f32,
        c: &mut [f32],
        rsc: isize,
        csc: isize,
    ) -> bool {
        if !crate::gemm_narrow::applies(m, n, csc) {
            return false;
        }
        crate::gemm_narrow::sgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc);
        true
    }

    fn fused(
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        rsa: isize,
        csa: isize,
        b: &[f32],
        rsb: isize,
        csb: isize,
        epi: Epilogue<f32>,
        c: &mut [f32],
        ldc: usize,
    ) -> bool {
        if !crate::gemm_narrow::applies(m, n, 1) || !crate::gemm_narrow::fuses(k) {
            return false;
        }
        check_extent(a.len(), m, k, rsa, csa);
        check_extent(b.len(), k, n, rsb, csb);
        check_extent(c.len(), m, n, ldc as isize, 1);
        let e = match epi {
            Epilogue::BiasRelu { bias, relu } => {
                assert!(bias.len() >= n, "bias shorter than the product's width");
                crate::gemm_narrow::Epi::BiasRelu { bias, relu }
            }
            Epilogue::ReluMask { act } => {
                check_extent(act.len(), m, n, ldc as isize, 1);
                crate::gemm_narrow::Epi::Mask { act }
            }
        };
        crate::gemm_narrow::sgemm_epi(m, k, n, a, rsa, csa, b, rsb, csb, e, c, ldc as isize);
        true
    }
}

macro_rules! impl_real {
    ($t:ty, $f:ident) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            fn max(self, o: Self) -> Self {
                <$t>::max(self, o)
            }
            fn min(self, o: Self) -> Self {
                <$t>::min(self, o)
            }
            fn gemm(
                m: usize,
                k: usize,
                n: usize,
                alpha: Self,
                a: &[Self],
                rsa: isize,
                csa: isize,
                b: &[Self],
                rsb: isize,
                csb: isize,
                beta: Self,
                c: &mut [Self],
                rsc: isize,
                csc: isize,
            ) {
                check_extent(a.len(), m, k, rsa, csa);
                check_extent(b.len(), k, n, rsb, csb);
                check_extent(c.len(), m, n, rsc, csc);
                if m == 0 || n == 0 {
                    return;
                }
                if <$t as Narrow>::narrow(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) {
                    return;
                }
                // SAFETY: the extents of all three operands were checked above.
                unsafe { matrixmultiply::$f(m, k, n, alpha, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb, beta, c.as_mut_ptr(), rsc, csc) }
            }
            fn gemm_fused(
                m: usize,
                k: usize,
                n: usize,
                a: &[Self],
                rsa: isize,
                csa: isize,
                b: &[Self],
                rsb: isize,
                csb: isize,
                epi: Epilogue<Self>,
                c: &mut [Self],
                ldc: usize,
            ) {
                if m == 0 || n == 0 {
                    return;
                }
                if !<$t as Narrow>::fused(m, k, n, a, rsa, csa, b, rsb, csb, epi, c, ldc) {
                    gemm_fused_default(m, k, n, a, rsa, csa, b, rsb, csb, epi, c, ldc);
                }
            }
        }
    };
}

/// `matrixmultiply`'s sgemm with the same checks, bypassing the narrow kernel (for benchmark
/// comparisons).
#[allow(clippy::too_many_arguments)]
pub fn sgemm_plain(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    rsa: isize,
    csa: isize,
    b: &[f32],
    rsb: isize,
    csb: isize,
    beta: f32,
    c: &mut [f32],
    rsc: isize,
    csc: isize,
) {
    check_extent(a.len(), m, k, rsa, csa);
    check_extent(b.len(), k, n, rsb, csb);
    check_extent(c.len(), m, n, rsc, csc);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the extents of all three operands were checked above.
    unsafe { matrixmultiply::sgemm(m, k, n, alpha, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb, beta, c.as_mut_ptr(), rsc, csc) }
}

impl_real!(f32, sgemm);
impl_real!(f64, dgemm);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_matches_naive_with_transposed_strides() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f64> = (0..m * k).map(|i| (i as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..n * k).map(|i| (i as f64 * 0.11).cos()).collect(); // stored n x k
        let mut c = vec![1.0; m * n];
        // C = 2 A B^T + 0.5 C
        f64::gemm(m, k, n, 2.0, &a, k as isize, 1, &b, 1, k as isize, 0.5, &mut c, n as isize, 1);
        for i in 0..m {
            for j in 0..n {
                let want: f64 = 2.0 * (0..k).map(|p| a[i * k + p] * b[j * k + p]).sum::<f64>() + 0.5;
                assert!((c[i * n + j] - want).abs() < 1e-12);
            }
        }
    }
}
