//! GEMM for the narrow products of the fields' MLPs (n <= 64 output columns, e.g. the 64-wide
//! hidden layers): C = alpha A B + beta C with B packed once into k x 16·v rows and a 4-row x
//! 64-column AVX-512 register block, A read in place. `matrixmultiply` packs both operands
//! for every call and reached ~45 % of its own peak on these shapes (docs/BENCHMARKS.md).
//! Chosen at run time; other CPUs and shapes use `matrixmultiply`.

/// Whether the CPU has the kernel (AVX-512F) and `UF_GEMM_PLAIN` is not set (which forces
/// `matrixmultiply`, for comparisons).
pub fn available() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        let cpu = std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        cpu && std::env::var_os("UF_GEMM_PLAIN").is_none()
    })
}

/// Whether the kernel applies: 16 <= n <= 64, at least 4 rows, unit column stride of C.
pub fn applies(m: usize, n: usize, csc: isize) -> bool {
    m >= 4 && (16..=64).contains(&n) && csc == 1 && available()
}

#[cfg(target_arch = "x86_64")]
thread_local! {
    static PACK: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// What the kernel does with each finished row of A B before storing it into C.
#[derive(Clone, Copy)]
pub enum Epi<'a> {
    /// C = alpha A B + beta C.
    Scale { alpha: f32, beta: f32 },
    /// C = A B + bias (per column), then max(0, .) when `relu` (an MLP layer's forward).
    BiasRelu { bias: &'a [f32], relu: bool },
    /// C = A B where act > 0, else 0; `act` has C's layout (the ReLU's backward).
    Mask { act: &'a [f32] },
}

/// C (m x n, row stride rsc, unit column stride) = alpha A B + beta C. The caller has checked
/// the operands' extents and `applies`. B is read in place when its rows are contiguous
/// (csb = 1), else packed first.
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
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
) {
    sgemm_epi(m, k, n, a, rsa, csa, b, rsb, csb, Epi::Scale { alpha, beta }, c, rsc)
}

/// Whether `sgemm_epi` takes a fused epilogue for depth k (one pass over B).
pub fn fuses(k: usize) -> bool {
    k <= KC
}

/// Depth of one pass over B (128 rows x 64 columns = 32 KB, L1-resident across the row blocks).
const KC: usize = 128;

/// `sgemm` with an epilogue; BiasRelu and Mask need `fuses(k)`, the extents of bias (n) and
/// act (as C) checked by the caller.
#[allow(clippy::too_many_arguments)]
pub fn sgemm_epi(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: isize,
    csa: isize,
    b: &[f32],
    rsb: isize,
    csb: isize,
    epi: Epi,
    c: &mut [f32],
    rsc: isize,
) {
    assert!(matches!(epi, Epi::Scale { .. }) || fuses(k), "fused epilogue needs k <= {KC}");
    #[cfg(target_arch = "x86_64")]
    {
        let nv = n.div_ceil(16);
        let mut go = |bm: &[f32], ldb: usize| {
            // SAFETY: AVX-512F was detected by `applies`; the operands' extents were checked
            // (B's tail lanes beyond n are masked off, never read).
            unsafe {
                match nv {
                    1 => x86::run::<1>(m, k, n, a, rsa, csa, bm, ldb, epi, c, rsc),
                    2 => x86::run::<2>(m, k, n, a, rsa, csa, bm, ldb, epi, c, rsc),
                    3 => x86::run::<3>(m, k, n, a, rsa, csa, bm, ldb, epi, c, rsc),
                    _ => x86::run::<4>(m, k, n, a, rsa, csa, bm, ldb, epi, c, rsc),
                }
            }
        };
        if csb == 1 {
            return go(b, rsb as usize);
        }
        PACK.with(|p| {
            let mut bp = p.borrow_mut();
            bp.clear();
            bp.resize(k * n, 0.0);
            for (kk, row) in bp.chunks_exact_mut(n).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = b[(kk as isize * rsb + j as isize * csb) as usize];
                }
            }
            go(&bp, n)
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    unreachable!(
        "gemm_narrow::sgemm without x86_64 ({m}x{k}x{n} {rsa} {csa} {rsb} {csb} {rsc} {} {} {} {})",
        a.len(),
        b.len(),
        c.len(),
        matches!(epi, Epi::Scale { .. })
    );
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Epi, KC};
    use std::arch::x86_64::*;

    const MR: usize = 4;

    /// All row blocks for each depth slice: MR rows at a time, then the remaining rows one by
    /// one. B is row-major with leading dimension ldb (>= n).
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn run<const NV: usize>(
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        rsa: isize,
        csa: isize,
        b: &[f32],
        ldb: usize,
        epi: Epi,
        c: &mut [f32],
        rsc: isize,
    ) {
        let tail = n - 16 * (NV - 1);
        let mask: __mmask16 = if tail == 16 { 0xffff } else { (1u16 << tail) - 1 };
        let mut k0 = 0;
        loop {
            let kc = KC.min(k - k0);
            // The first slice applies beta; later ones accumulate (fused epilogues have one).
            let e = match epi {
                Epi::Scale { alpha, .. } if k0 > 0 => Epi::Scale { alpha, beta: 1.0 },
                e => e,
            };
            let s = Slice { k0, kc, n, epi: e, mask };
            let mut i = 0;
            while i + MR <= m {
                block::<MR, NV>(i, &s, a, rsa, csa, b, ldb, c, rsc);
                i += MR;
            }
            while i < m {
                block::<1, NV>(i, &s, a, rsa, csa, b, ldb, c, rsc);
                i += 1;
            }
            k0 += kc;
            if k0 >= k {
                break;
            }
        }
    }

    struct Slice<'a> {
        k0: usize,
        kc: usize,
        n: usize,
        epi: Epi<'a>,
        mask: __mmask16,
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn block<const R: usize, const NV: usize>(
        i0: usize,
        s: &Slice,
        a: &[f32],
        rsa: isize,
        csa: isize,
        b: &[f32],
        ldb: usize,
        c: &mut [f32],
        rsc: isize,
    ) {
        let mut acc = [[_mm512_setzero_ps(); NV]; R];
        let ap = a.as_ptr();
        let bptr = b.as_ptr();
        for kk in s.k0..s.k0 + s.kc {
            let brow = bptr.add(kk * ldb);
            let mut bv = [_mm512_setzero_ps(); NV];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = if v + 1 == NV { _mm512_maskz_loadu_ps(s.mask, brow.add(16 * v)) } else { _mm512_loadu_ps(brow.add(16 * v)) };
            }
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.offset((i0 + r) as isize * rsa + kk as isize * csa));
                for v in 0..NV {
                    row[v] = _mm512_fmadd_ps(av, bv[v], row[v]);
                }
            }
        }
        let mut tmp = [0.0f32; 64];
        for (r, row) in acc.iter().enumerate() {
            for v in 0..NV {
                _mm512_storeu_ps(tmp.as_mut_ptr().add(16 * v), row[v]);
            }
            let off = ((i0 + r) as isize * rsc) as usize;
            let crow = &mut c[off..off + s.n];
            match s.epi {
                Epi::Scale { alpha, beta: 0.0 } => {
                    for (o, &t) in crow.iter_mut().zip(&tmp) {
                        *o = alpha * t;
                    }
                }
                Epi::Scale { alpha, beta } => {
                    for (o, &t) in crow.iter_mut().zip(&tmp) {
                        *o = alpha * t + beta * *o;
                    }
                }
                Epi::BiasRelu { bias, relu } => {
                    for ((o, &t), &bj) in crow.iter_mut().zip(&tmp).zip(bias) {
                        let v = t + bj;
                        *o = if relu { v.max(0.0) } else { v };
                    }
                }
                Epi::Mask { act } => {
                    for ((o, &t), &aj) in crow.iter_mut().zip(&tmp).zip(&act[off..off + s.n]) {
                        *o = if aj > 0.0 { t } else { 0.0 };
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_naive_product_for_every_width_and_layout() {
        if !applies(4, 16, 1) {
            eprintln!("no AVX-512F here: the kernel is not used, nothing to test");
            return;
        }
        for &(m, k, n) in &[(7, 5, 16), (9, 64, 33), (13, 1, 64), (64, 300, 48), (5, 64, 64), (6, 1030, 20)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 37) % 23) as f32 / 23.0 - 0.5).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 11) % 19) as f32 / 19.0 - 0.5).collect();
            for (transposed_a, beta) in [(false, 0.0f32), (true, 1.0), (false, 0.5)] {
                let (rsa, csa) = if transposed_a { (1, m as isize) } else { (k as isize, 1) };
                // B given transposed (n x k storage) to exercise the packing strides.
                let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
                let rsc = n as isize + 3;
                let c_init: Vec<f32> = (0..m * (n + 3)).map(|i| (i % 7) as f32 * 0.1).collect();
                let c0 = c_init.clone();
                let mut c = c_init.clone();
                sgemm(m, k, n, 1.5, &a, rsa, csa, &bt, 1, k as isize, beta, &mut c, rsc);
                // And B in place (contiguous rows): the same result.
                let mut c2 = c_init.clone();
                sgemm(m, k, n, 1.5, &a, rsa, csa, &b, n as isize, 1, beta, &mut c2, rsc);
                assert_eq!(c, c2);
                for i in 0..m {
                    for j in 0..n + 3 {
                        let idx = i * (n + 3) + j;
                        let want = if j < n {
                            let s: f64 =
                                (0..k).map(|p| a[(i as isize * rsa + p as isize * csa) as usize] as f64 * b[p * n + j] as f64).sum();
                            1.5 * s + beta as f64 * c0[idx] as f64
                        } else {
                            c0[idx] as f64 // padding columns untouched
                        };
                        // f32 accumulation over k terms of magnitude <= 0.25: k * eps * 0.25.
                        let tol = 1e-6 + (k as f64) * 0.25 * 1.5 * f32::EPSILON as f64 * 2.0;
                        assert!(
                            (c[idx] as f64 - want).abs() <= tol,
                            "{m}x{k}x{n} t={transposed_a} beta={beta} [{i},{j}] {} vs {want}",
                            c[idx]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn fused_epilogues_match_gemm_then_a_pass() {
        if !applies(4, 16, 1) {
            return;
        }
        let (m, k, n) = (11, 64, 40);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 37) % 23) as f32 / 23.0 - 0.5).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 11) % 19) as f32 / 19.0 - 0.5).collect();
        let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.05 - 1.0).collect();
        let act: Vec<f32> = (0..m * n).map(|i| if i % 3 == 0 { 0.0 } else { (i % 5) as f32 - 2.0 }).collect();
        let mut plain = vec![0.0f32; m * n];
        sgemm(m, k, n, 1.0, &a, k as isize, 1, &b, n as isize, 1, 0.0, &mut plain, n as isize);
        for relu in [false, true] {
            let mut c = vec![9.0f32; m * n];
            sgemm_epi(m, k, n, &a, k as isize, 1, &b, n as isize, 1, Epi::BiasRelu { bias: &bias, relu }, &mut c, n as isize);
            for i in 0..m * n {
                let v = plain[i] + bias[i % n];
                assert_eq!(c[i], if relu { v.max(0.0) } else { v }, "[{i}] relu={relu}");
            }
        }
        let mut c = vec![9.0f32; m * n];
        sgemm_epi(m, k, n, &a, k as isize, 1, &b, n as isize, 1, Epi::Mask { act: &act }, &mut c, n as isize);
        for i in 0..m * n {
            assert_eq!(c[i], if act[i] > 0.0 { plain[i] } else { 0.0 }, "[{i}]");
        }
    }
}
