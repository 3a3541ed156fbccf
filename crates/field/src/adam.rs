//! Adam with per-group learning rates and schedules (cosine decay to a floor, as the public
//! UniFusion code; log-linear exponential decay, as 3DGS position learning rates).

use crate::scalar::Real;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Schedule {
    Constant,
    /// Cosine from lr to `final_lr` over `steps`.
    Cosine {
        final_lr: f64,
        steps: usize,
    },
    /// exp(lerp(ln lr, ln final_lr, step / steps)), then held.
    Exponential {
        final_lr: f64,
        steps: usize,
    },
}

impl Schedule {
    pub fn lr(&self, base: f64, step: usize) -> f64 {
        match *self {
            Schedule::Constant => base,
            Schedule::Cosine { final_lr, steps } => {
                let t = (step as f64 / steps.max(1) as f64).min(1.0);
                final_lr + 0.5 * (base - final_lr) * (1.0 + (std::f64::consts::PI * t).cos())
            }
            Schedule::Exponential { final_lr, steps } => {
                let t = (step as f64 / steps.max(1) as f64).min(1.0);
                (base.ln() * (1.0 - t) + final_lr.ln() * t).exp()
            }
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub beta1: f64,
    pub beta2: f64,
    /// The public UniFusion/MAtCha code uses 1e-15.
    pub eps: f64,
    /// Base learning rate per group.
    pub lr: Vec<f64>,
    pub schedule: Vec<Schedule>,
}

/// First and second moments per tensor, in the order the tensors are passed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    pub cfg: Option<AdamConfig>,
    pub step: usize,
    pub m: Vec<Vec<f64>>,
    pub v: Vec<Vec<f64>>,
}

impl Adam {
    pub fn new(cfg: AdamConfig) -> Adam {
        Adam { cfg: Some(cfg), step: 0, m: Vec::new(), v: Vec::new() }
    }

    /// Current learning rate of a group.
    pub fn lr(&self, group: usize) -> f64 {
        let c = self.cfg.as_ref().expect("configured");
        c.schedule[group].lr(c.lr[group], self.step)
    }

    /// One update of every (parameters, gradient, group) tensor; gradients are scaled by
    /// `grad_scale` (e.g. 1 / accumulation steps).
    pub fn update<T: Real>(&mut self, tensors: &mut [(&mut [T], &[T], usize)], grad_scale: f64) {
        self.update_rows::<T, T>(&mut [], &[], tensors, grad_scale);
    }

    /// One update where the `sparse` tensors (their state first, in order, then the `dense`
    /// ones) change only in `rows`, which must be strictly increasing: the selective Adam of
    /// gsplat / Taming 3DGS, for splats absent from a view. Their gradients are compact, one
    /// row of `width` per entry of `rows`. The two kinds may differ in precision.
    pub fn update_rows<S: Real, T: Real>(
        &mut self,
        sparse: &mut [RowTensor<S>],
        rows: &[usize],
        dense: &mut [(&mut [T], &[T], usize)],
        grad_scale: f64,
    ) {
        // Borrowed, not cloned: its learning-rate vectors would be an allocation per step.
        let cfg = self.cfg.as_ref().expect("configured");
        if self.m.len() != sparse.len() + dense.len() {
            let lens: Vec<usize> =
                sparse.iter().map(|t| t.param.len() / t.stride * t.width).chain(dense.iter().map(|t| t.0.len())).collect();
            self.m = lens.iter().map(|&n| vec![0.0; n]).collect();
            self.v = self.m.clone();
        }
        debug_assert!(rows.windows(2).all(|w| w[0] < w[1]), "rows must be strictly increasing");
        self.step += 1;
        let t = self.step as f64;
        let (bc1, bc2) = (1.0 - cfg.beta1.powf(t), 1.0 - cfg.beta2.powf(t));
        let step = self.step;
        let lr = |group: usize| cfg.schedule[group].lr(cfg.lr[group], step - 1);
        let k = Moments { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.eps, bc1, bc2, grad_scale };
        // One row: columns before `at` at the first rate, the rest at the second.
        let row = |p: &mut [S], m: &mut [f64], v: &mut [f64], g: &[S], at: usize, lr0: f64, lr1: f64| {
            let (p0, p1) = p.split_at_mut(at);
            let (m0, m1) = m.split_at_mut(at);
            let (v0, v1) = v.split_at_mut(at);
            let (g0, g1) = g.split_at(at);
            span(p0, m0, v0, g0, lr0, k);
            // Most rows have one rate: no second call (one per splat and tensor adds up).
            if !p1.is_empty() {
                span(p1, m1, v1, g1, lr1, k);
            }
        };
        let (ms, md) = self.m.split_at_mut(sparse.len());
        let (vs, vd) = self.v.split_at_mut(sparse.len());
        sparse.par_iter_mut().zip(ms.par_iter_mut()).zip(vs.par_iter_mut()).enumerate().for_each(|(t, ((rt, m), v))| {
            let (lr0, lr1) = (lr(rt.group), rt.split.map_or(0.0, |(_, g)| lr(g)));
            let at = rt.split.map_or(rt.width, |(c, _)| c);
            let (w, stride, off) = (rt.width, rt.stride, rt.offset);
            assert_eq!(m.len(), rt.param.len() / stride * w, "optimizer state does not match tensor {t}");
            assert_eq!(rt.grad.len(), rows.len() * w, "gradient rows do not match tensor {t}");
            let n = rt.param.len() / stride;
            if rows.len() == n && rows.last().is_none_or(|&r| r + 1 == n) {
                // Every row (a static model: every splat takes part): contiguous row blocks
                // in parallel.
                const BLOCK: usize = 1024;
                (rt.param.par_chunks_mut(BLOCK * stride).zip(m.par_chunks_mut(BLOCK * w)).zip(v.par_chunks_mut(BLOCK * w)))
                    .zip(rt.grad.par_chunks(BLOCK * w))
                    .for_each(|(((p, m), v), g)| {
                        for (((p, m), v), g) in
                            p.chunks_mut(stride).zip(m.chunks_exact_mut(w)).zip(v.chunks_exact_mut(w)).zip(g.chunks_exact(w))
                        {
                            row(&mut p[off..off + w], m, v, g, at, lr0, lr1);
                        }
                    });
                return;
            }
            for (j, &r) in rows.iter().enumerate() {
                let p = &mut rt.param[r * stride + off..][..w];
                row(p, &mut m[r * w..(r + 1) * w], &mut v[r * w..(r + 1) * w], &rt.grad[j * w..(j + 1) * w], at, lr0, lr1);
            }
        });
        dense.par_iter_mut().zip(md.par_iter_mut()).zip(vd.par_iter_mut()).enumerate().for_each(|(t, (((p, g, group), m), v))| {
            assert_eq!(m.len(), p.len(), "optimizer state does not match tensor {}", sparse.len() + t);
            span(p, m, v, g, lr(*group), k);
        });
    }
}

/// The constants of one Adam step, as plain values: the loop in `span` then holds no pointer
/// the compiler must assume its stores may change, and vectorises (`vsqrtpd` / `vdivpd`; a
/// closure over the configuration stayed scalar, 13 % of a lego step in session 16).
#[derive(Clone, Copy)]
struct Moments {
    beta1: f64,
    beta2: f64,
    eps: f64,
    bc1: f64,
    bc2: f64,
    grad_scale: f64,
}

/// One Adam update of equal-length parameters, moments and gradients at one rate.
#[inline(never)]
fn span<S: Real>(p: &mut [S], m: &mut [f64], v: &mut [f64], g: &[S], lr: f64, k: Moments) {
    let n = p.len();
    let (m, v, g) = (&mut m[..n], &mut v[..n], &g[..n]);
    for i in 0..n {
        let gi = g[i].to_f64() * k.grad_scale;
        m[i] = k.beta1 * m[i] + (1.0 - k.beta1) * gi;
        v[i] = k.beta2 * v[i] + (1.0 - k.beta2) * gi * gi;
        p[i] -= S::from_f64(lr * (m[i] / k.bc1) / ((v[i] / k.bc2).sqrt() + k.eps));
    }
}

/// Columns `offset..offset + width` of every `stride`-wide row of `param`, with compact
/// gradients for the updated rows (`Adam::update_rows`).
pub struct RowTensor<'a, T> {
    pub param: &'a mut [T],
    pub stride: usize,
    pub offset: usize,
    pub width: usize,
    pub grad: &'a [T],
    pub group: usize,
    /// (column, group): columns from this one on (relative to `offset`) use another group's
    /// learning rate (3DGS: SH DC and the higher coefficients in one buffer).
    pub split: Option<(usize, usize)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_and_minimises_a_quadratic() {
        let cfg = AdamConfig { beta1: 0.9, beta2: 0.999, eps: 1e-15, lr: vec![0.1], schedule: vec![Schedule::Constant] };
        let mut a = Adam::new(cfg);
        let mut x = vec![3.0f64, -2.0];
        // Bias-corrected first step is lr * sign(g).
        let g = [2.0 * x[0], 2.0 * x[1]];
        a.update(&mut [(&mut x[..], &g[..], 0)], 1.0);
        assert!((x[0] - 2.9).abs() < 1e-12 && (x[1] + 1.9).abs() < 1e-12);
        for _ in 0..2000 {
            let g = [2.0 * x[0], 2.0 * x[1]];
            a.update(&mut [(&mut x[..], &g[..], 0)], 1.0);
        }
        assert!(x[0].abs() < 1e-2 && x[1].abs() < 1e-2, "{x:?}");
    }

    /// Two groups (lr 0.1 and 0.01), the second on `second`'s schedule.
    fn two_groups(second: Schedule) -> AdamConfig {
        AdamConfig { beta1: 0.9, beta2: 0.999, eps: 1e-15, lr: vec![0.1, 0.01], schedule: vec![Schedule::Constant, second] }
    }

    #[test]
    fn row_updates_match_dense_updates_on_the_rows_and_leave_the_rest() {
        let cfg = two_groups(Schedule::Constant);
        // Four rows of stride 3; the tensor is columns 1..3; rows 1 and 3 get gradients.
        let x0: Vec<f64> = (0..12).map(|i| i as f64 * 0.1).collect();
        let (mut dense_x, mut row_x) = (x0.clone(), x0.clone());
        let (mut a, mut b) = (Adam::new(cfg.clone()), Adam::new(cfg));
        let mut other_a = vec![1.0, 2.0];
        let mut other_b = other_a.clone();
        for s in 0..3 {
            let g_rows = [0.3 + s as f64, -0.2, 0.5, 0.1 * s as f64];
            // The dense equivalent: full-size gradient, zero outside rows 1 and 3; only the
            // updated rows are compared (dense Adam also moves zero-gradient entries by momentum).
            let mut g_dense = [0.0; 8];
            g_dense[2..4].copy_from_slice(&g_rows[..2]);
            g_dense[6..8].copy_from_slice(&g_rows[2..]);
            let mut cols: Vec<f64> = (0..4).flat_map(|r| [dense_x[3 * r + 1], dense_x[3 * r + 2]]).collect();
            a.update(&mut [(&mut cols[..], &g_dense[..], 0), (&mut other_a[..], &[1.0, -1.0][..], 1)], 1.0);
            for r in [1, 3] {
                dense_x[3 * r + 1] = cols[2 * r];
                dense_x[3 * r + 2] = cols[2 * r + 1];
            }
            let mut sp = [RowTensor { param: &mut row_x[..], stride: 3, offset: 1, width: 2, grad: &g_rows[..], group: 0, split: None }];
            b.update_rows(&mut sp, &[1, 3], &mut [(&mut other_b[..], &[1.0, -1.0][..], 1)], 1.0);
        }
        for i in 0..12 {
            assert!((dense_x[i] - row_x[i]).abs() < 1e-12, "{i}: {} vs {}", dense_x[i], row_x[i]);
        }
        // Rows 0 and 2 and column 0 never change.
        for i in [0, 1, 2, 3, 6, 7, 8, 9] {
            assert_eq!(row_x[i], x0[i]);
        }
        assert_eq!(other_a, other_b);
    }

    #[test]
    fn updating_every_row_takes_the_same_steps_as_the_row_by_row_path() {
        let cfg = two_groups(Schedule::Exponential { final_lr: 1e-3, steps: 4 });
        // 2,500 rows of stride 5 (more than one parallel block), columns 1..4, the last two
        // columns in group 1. The row-by-row path runs on the same rows plus one untouched row.
        let n = 2_500;
        let x0: Vec<f64> = (0..5 * (n + 1)).map(|i| ((i * 37) % 101) as f64 * 0.01 - 0.5).collect();
        let (mut all, mut some) = (x0[..5 * n].to_vec(), x0.clone());
        let (mut a, mut b) = (Adam::new(cfg.clone()), Adam::new(cfg));
        let rows: Vec<usize> = (0..n).collect();
        for s in 0..4 {
            let g: Vec<f64> = (0..3 * n).map(|i| (((i + 11 * s) * 53) % 97) as f64 * 0.02 - 1.0).collect();
            let t = |p| RowTensor { param: p, stride: 5, offset: 1, width: 3, grad: &g[..], group: 0, split: Some((1, 1)) };
            a.update_rows(&mut [t(&mut all[..])], &rows, &mut [] as &mut [(&mut [f64], &[f64], usize)], 1.0);
            b.update_rows(&mut [t(&mut some[..])], &rows, &mut [] as &mut [(&mut [f64], &[f64], usize)], 1.0);
        }
        assert_eq!(all[..], some[..5 * n]);
        assert_eq!(some[5 * n..], x0[5 * n..]);
        assert_ne!(all[..], x0[..5 * n]);
    }

    #[test]
    fn schedules_hit_their_end_points() {
        let c = Schedule::Cosine { final_lr: 5e-6, steps: 100 };
        assert!((c.lr(1e-2, 0) - 1e-2).abs() < 1e-15 && (c.lr(1e-2, 100) - 5e-6).abs() < 1e-15);
        let e = Schedule::Exponential { final_lr: 1.6e-6, steps: 10 };
        assert!((e.lr(1.6e-4, 5) - 1.6e-5).abs() < 1e-12);
        assert!((e.lr(1.6e-4, 50) - 1.6e-6).abs() < 1e-15);
    }
}
