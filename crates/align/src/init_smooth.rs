//! Our change to the initial depth (docs/METHOD.md §1): after the per-chart affine fit, a
//! smooth multiplicative correction D0 <- D0 exp(sum_k c_k B_k(u, v)) over a K x K cosine
//! basis B_(i,j) = cos(pi i u) cos(pi j v) (u, v in [0, 1]), fitted to log(D_ref / D0) at
//! the reference pixels by ridge-regularised, Cauchy-weighted least squares (IRLS).
//!
//! Why: a monocular prior's error is largely a low-frequency scale field that no affine map
//! removes, and a sparse (triangulated) reference touches ~0.3 % of the pixels, so the fit loss
//! alone corrects it only where a point lies. Fitted on the whole ground truth the 4 x 4 basis
//! halves the affine init's AbsRel on the small synth scenes; fitted on the triangulated points
//! it gives 0.87x (docs/BENCHMARKS.md, session 12). The robust weights matter: reference points
//! sit on corners, which are often on depth edges where the blurred prior is far off.

/// Cauchy scale of the log-depth residual (3 %: the triangulated points' inliers are within
/// ~1 %, a point on a depth edge tens of percent off).
const CAUCHY: f64 = 0.03;
const IRLS_STEPS: usize = 15;
/// At most this many reference pixels enter the fit (evenly strided): 16 smooth terms need no
/// more, and a dense reference (MASt3R point maps: every pixel) would otherwise cost
/// IRLS_STEPS x pixels x K^4 per chart.
const MAX_ROWS: usize = 4096;

/// The separable cosine basis of a w x h image: cos(pi i u) per column and cos(pi j v) per
/// row, tabulated once (a dense chart would otherwise cost n^2 cosines per pixel).
struct Basis {
    n: usize,
    w: usize,
    h: usize,
    /// cu[i * w + x], cv[j * h + y].
    cu: Vec<f64>,
    cv: Vec<f64>,
}

impl Basis {
    fn new(w: usize, h: usize, n: usize) -> Basis {
        let table = |len: usize| -> Vec<f64> {
            (0..n).flat_map(|i| (0..len).map(move |x| (std::f64::consts::PI * i as f64 * ((x as f64 + 0.5) / len as f64)).cos())).collect()
        };
        Basis { n, w, h, cu: table(w), cv: table(h) }
    }

    /// The basis values at pixel p (row-major), k = i * n + j.
    fn at(&self, p: usize, out: &mut [f64]) {
        let (x, y) = (p % self.w, p / self.w);
        for i in 0..self.n {
            let cu = self.cu[i * self.w + x];
            for j in 0..self.n {
                out[i * self.n + j] = cu * self.cv[j * self.h + y];
            }
        }
    }
}

/// Solves the symmetric positive definite system a x = b (n x n, row-major) by Gaussian
/// elimination with partial pivoting; None when singular.
fn solve(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for c in 0..n {
        let p = (c..n).max_by(|&r, &s| a[r * n + c].abs().total_cmp(&a[s * n + c].abs()))?;
        if a[p * n + c].abs() < 1e-12 {
            return None;
        }
        if p != c {
            for k in 0..n {
                a.swap(c * n + k, p * n + k);
            }
            b.swap(c, p);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| a[c * n + k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c * n + c];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Corrects `d0` (w x h, positive) in place towards the reference `dref` (0 = none) with
/// weights `wref`; `n` basis functions per axis (0 = off), `ridge` the penalty on the
/// non-constant terms (scaled by their frequency, 1 + i^2 + j^2, and by the total weight / 100,
/// so it does not depend on the point count). Returns false (d0 untouched) with fewer than
/// max(10, n^2) reference pixels or a singular system.
pub fn correct(d0: &mut [f64], dref: &[f64], wref: &[f64], w: usize, h: usize, n: usize, ridge: f64) -> bool {
    if n == 0 {
        return false;
    }
    let m = n * n;
    let mut pix: Vec<usize> = (0..dref.len()).filter(|&p| dref[p] > crate::init::MIN_DEPTH && wref[p] > 0.0 && d0[p] > 0.0).collect();
    if pix.len() < m.max(10) {
        return false;
    }
    if pix.len() > MAX_ROWS {
        let step = pix.len() as f64 / MAX_ROWS as f64;
        pix = (0..MAX_ROWS).map(|k| pix[(k as f64 * step) as usize]).collect();
    }
    let basis = Basis::new(w, h, n);
    let mut b = vec![0.0; m];
    let rows: Vec<(Vec<f64>, f64, f64)> = pix
        .iter()
        .map(|&p| {
            basis.at(p, &mut b);
            (b.clone(), (dref[p] / d0[p]).ln(), wref[p])
        })
        .collect();
    let mut c = vec![0.0; m];
    let mut robust = vec![1.0; rows.len()];
    for _ in 0..IRLS_STEPS {
        let (mut a, mut rhs) = (vec![0.0; m * m], vec![0.0; m]);
        let mut total = 0.0;
        for ((bk, y, wt), r) in rows.iter().zip(&robust) {
            let s = wt * r;
            total += s;
            for i in 0..m {
                rhs[i] += s * bk[i] * y;
                for j in 0..m {
                    a[i * m + j] += s * bk[i] * bk[j];
                }
            }
        }
        for i in 1..m {
            let (fi, fj) = ((i / n) as f64, (i % n) as f64);
            a[i * m + i] += ridge * (1.0 + fi * fi + fj * fj) * total / 100.0;
        }
        let Some(next) = solve(a, rhs, m) else { return false };
        c = next;
        for ((bk, y, _), r) in rows.iter().zip(robust.iter_mut()) {
            let e = bk.iter().zip(&c).map(|(x, k)| x * k).sum::<f64>() - y;
            *r = 1.0 / (1.0 + (e / CAUCHY).powi(2));
        }
    }
    for (p, d) in d0.iter_mut().enumerate() {
        basis.at(p, &mut b);
        *d *= b.iter().zip(&c).map(|(x, k)| x * k).sum::<f64>().exp();
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_smooth_scale_field_is_removed_from_sparse_points_with_outliers() {
        let (w, h) = (64, 48);
        let truth: Vec<f64> = (0..w * h).map(|p| 2.0 + ((p % w) as f64 / w as f64) + 0.5 * ((p / w) as f64 / h as f64)).collect();
        // The init is off by a smooth field inside the 4 x 4 basis (up to ~15 %).
        let field = |p: usize| {
            let (u, v) = (((p % w) as f64 + 0.5) / w as f64, ((p / w) as f64 + 0.5) / h as f64);
            0.08 * (std::f64::consts::PI * u).cos() - 0.06 * (std::f64::consts::PI * 2.0 * v).cos()
                + 0.04 * (std::f64::consts::PI * 3.0 * u).cos()
        };
        let d0: Vec<f64> = truth.iter().enumerate().map(|(p, z)| z * field(p).exp()).collect();
        // 80 reference pixels, 10 of them 40 % off (gross outliers), the rest exact.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let (mut dref, wref) = (vec![0.0; w * h], vec![1.0; w * h]);
        for k in 0..80 {
            let p = rng.gen_range(0..w * h);
            dref[p] = truth[p] * if k < 10 { 1.4 } else { 1.0 };
        }
        let worst = |d: &[f64]| d.iter().zip(&truth).map(|(a, b)| (a / b - 1.0).abs()).fold(0.0, f64::max);
        let mut d = d0.clone();
        assert!(correct(&mut d, &dref, &wref, w, h, 4, 1e-4));
        assert!(worst(&d0) > 0.1 && worst(&d) < 0.01, "{} -> {}", worst(&d0), worst(&d));
        // Off, too few points: untouched.
        let mut d = d0.clone();
        assert!(!correct(&mut d, &dref, &wref, w, h, 0, 1.0) && d == d0);
        // 12 reference pixels: fewer than the 16 terms.
        let mut few = vec![0.0; w * h];
        for p in dref.iter().enumerate().filter(|x| *x.1 > 0.0).map(|x| x.0).take(12) {
            few[p] = dref[p];
        }
        assert!(!correct(&mut d, &few, &wref, w, h, 4, 1.0) && d == d0);
        // A strong ridge keeps only the constant term: a uniform scale, so ratios are preserved.
        let mut d = d0.clone();
        assert!(correct(&mut d, &dref, &wref, w, h, 4, 1e9));
        let r: Vec<f64> = d.iter().zip(&d0).map(|(a, b)| a / b).collect();
        assert!(r.iter().all(|x| (x - r[0]).abs() < 1e-6));
    }
}
