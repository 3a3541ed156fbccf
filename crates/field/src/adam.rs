//! Adam with per-group learning rates and schedules (cosine decay to a floor, as the public
//! UniFusion code; log-linear exponential decay, as 3DGS position learning rates).

use crate::real::Real;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Schedule {
    Constant,
    /// Cosine from lr to `final_lr` over `steps`.
    Cosine { final_lr: f64, steps: usize },
    /// exp(lerp(ln lr, ln final_lr, step / steps)), then held.
    Exponential { final_lr: f64, steps: usize },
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
        let cfg = self.cfg.clone().expect("configured");
        if self.m.len() != tensors.len() {
            self.m = tensors.iter().map(|t| vec![0.0; t.0.len()]).collect();
            self.v = tensors.iter().map(|t| vec![0.0; t.0.len()]).collect();
        }
        self.step += 1;
        let t = self.step as f64;
        let (bc1, bc2) = (1.0 - cfg.beta1.powf(t), 1.0 - cfg.beta2.powf(t));
        let step = self.step;
        tensors.par_iter_mut().zip(self.m.par_iter_mut()).zip(self.v.par_iter_mut()).enumerate().for_each(|(k, (((p, g, group), m), v))| {
            let lr = cfg.schedule[*group].lr(cfg.lr[*group], step - 1);
            assert_eq!(m.len(), p.len(), "optimizer state does not match tensor {k}");
            for i in 0..p.len() {
                let gi = g[i].to_f64() * grad_scale;
                m[i] = cfg.beta1 * m[i] + (1.0 - cfg.beta1) * gi;
                v[i] = cfg.beta2 * v[i] + (1.0 - cfg.beta2) * gi * gi;
                let upd = lr * (m[i] / bc1) / ((v[i] / bc2).sqrt() + cfg.eps);
                p[i] -= T::from_f64(upd);
            }
        });
    }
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
        let g = vec![2.0 * x[0], 2.0 * x[1]];
        a.update(&mut [(&mut x[..], &g[..], 0)], 1.0);
        assert!((x[0] - 2.9).abs() < 1e-12 && (x[1] + 1.9).abs() < 1e-12);
        for _ in 0..2000 {
            let g = vec![2.0 * x[0], 2.0 * x[1]];
            a.update(&mut [(&mut x[..], &g[..], 0)], 1.0);
        }
        assert!(x[0].abs() < 1e-2 && x[1].abs() < 1e-2, "{x:?}");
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
