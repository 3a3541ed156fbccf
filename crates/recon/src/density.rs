//! Adaptive density control as 3DGS / 2DGS do it (`densify_and_prune`, `reset_opacity`):
//! per splat, the mean norm of the screen-space gradient of its projected centre over the views
//! it was visible in; splats above the threshold are cloned when small and split into two
//! children sampled from them (scales / 1.6) when large; transparent splats are pruned, and
//! after the first opacity reset also those too large on screen or in the world. New splats
//! start with zero optimiser moments, as 3DGS's `cat_tensors_to_optimizer` gives them.

use crate::config::TrainConfig;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use uf_field::Adam;
use uf_splat::{params, Gaussians, ParamGrad, Render};

/// Accumulated statistics between two density-control rounds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Sum over views of |dL/d(projected centre)| in NDC units.
    pub grad_sum: Vec<f64>,
    /// Views in which the splat was visible (3DGS `denom`).
    pub views: Vec<f64>,
    /// Largest screen radius in pixels over those views (3DGS `max_radii2D`).
    pub max_radius: Vec<f64>,
}

impl Stats {
    pub fn new(n: usize) -> Stats {
        Stats { grad_sum: vec![0.0; n], views: vec![0.0; n], max_radius: vec![0.0; n] }
    }

    /// Adds one rendered view: the rendered splats are `idx` (canonical indices, in render
    /// order), `dg` their gradients from `uf_splat::backward` and `r` the render; `absgrad`
    /// takes the sum of the pixels' absolute gradients (AbsGS) instead of the gradient's norm.
    pub fn add_view(&mut self, idx: &[usize], dg: &[ParamGrad], r: &Render, absgrad: bool) {
        // Pixels to NDC: x_ndc spans the width in 2 units (3DGS / 2DGS `0.5 * W`).
        let (sx, sy) = (0.5 * r.width as f64, 0.5 * r.height as f64);
        for (k, (&i, p)) in idx.iter().zip(dg).enumerate() {
            if !r.visible(k) {
                continue;
            }
            let m = if absgrad { p.mean2d_abs } else { p.mean2d };
            self.grad_sum[i] += (m[0] * sx).hypot(m[1] * sy);
            self.views[i] += 1.0;
            self.max_radius[i] = self.max_radius[i].max(r.radius(k));
        }
    }

    /// Mean gradient norm of splat i (0 when never visible).
    pub fn mean_grad(&self, i: usize) -> f64 {
        if self.views[i] > 0.0 {
            self.grad_sum[i] / self.views[i]
        } else {
            0.0
        }
    }
}

/// What one round did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Round {
    pub cloned: usize,
    pub split: usize,
    pub pruned: usize,
    /// Candidates left out because `max_splats` was reached.
    pub capped: usize,
}

/// The new model after a round and, for each of its splats, (source splat, fresh optimiser
/// state?).
pub struct Outcome {
    pub gauss: Gaussians,
    pub src: Vec<(usize, bool)>,
    pub round: Round,
}

/// One 3DGS `densify_and_prune` round. `prune_large` enables the screen and world size
/// pruning (3DGS: after the first opacity reset).
pub fn densify_and_prune(g: &Gaussians, stats: &Stats, cfg: &TrainConfig, extent: f64, prune_large: bool, rng: &mut impl Rng) -> Outcome {
    let n = g.len();
    let max_scale = |i: usize| g.log_scale[i][0].max(g.log_scale[i][1]).exp();
    let small_limit = cfg.percent_dense * extent;
    let mut cand: Vec<usize> = (0..n).filter(|&i| stats.mean_grad(i) >= cfg.densify_grad_threshold).collect();
    // The memory guard: the strongest gradients first when not all candidates fit (a clone and
    // a split each add one splat).
    let room = cfg.max_splats.saturating_sub(n);
    let mut round = Round::default();
    if cand.len() > room {
        cand.sort_by(|&a, &b| stats.mean_grad(b).total_cmp(&stats.mean_grad(a)).then(a.cmp(&b)));
        round.capped = cand.len() - room;
        cand.truncate(room);
        cand.sort_unstable();
    }
    let (clone, split): (Vec<usize>, Vec<usize>) = cand.into_iter().partition(|&i| max_scale(i) <= small_limit);
    round.cloned = clone.len();
    round.split = split.len();
    let mut is_split = vec![false; n];
    split.iter().for_each(|&i| is_split[i] = true);
    // 3DGS order: the originals (split parents removed), the clones, then the split children.
    let mut src: Vec<(usize, bool)> = (0..n).filter(|&i| !is_split[i]).map(|i| (i, false)).collect();
    src.extend(clone.iter().map(|&i| (i, true)));
    let first_child = src.len();
    src.extend(split.iter().flat_map(|&i| [(i, true), (i, true)]));
    let idx: Vec<usize> = src.iter().map(|s| s.0).collect();
    let mut out = g.gather(&idx);
    for j in first_child..out.len() {
        let i = idx[j];
        // A sample of the splat's own Gaussian in its plane (2DGS: the third std is 0).
        let r = uf_splat::project::rotation(uf_splat::project::normalize_quat(g.quat[i]).0);
        let s = [g.log_scale[i][0].exp(), g.log_scale[i][1].exp()];
        let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
        for k in 0..3 {
            out.mean[j][k] += r[k][0] * a * s[0] + r[k][1] * b * s[1];
        }
        // Scales / (0.8 N) with N = 2 children.
        out.log_scale[j] = g.log_scale[i].map(|v| v - 1.6f64.ln());
    }
    let keep: Vec<bool> = (0..out.len())
        .map(|j| {
            let transparent = crate::temporal::sigmoid(out.opacity[j]) < cfg.prune_opacity;
            // Only the originals carry screen statistics (new splats start at 0, as in 3DGS).
            let big_screen = prune_large && !src[j].1 && stats.max_radius[idx[j]] > cfg.prune_screen_radius;
            let big_world = prune_large && out.log_scale[j][0].max(out.log_scale[j][1]).exp() > cfg.prune_world_fraction * extent;
            !(transparent || big_screen || big_world)
        })
        .collect();
    round.pruned = keep.iter().filter(|&&k| !k).count();
    let kept: Vec<usize> = (0..out.len()).filter(|&j| keep[j]).collect();
    let gauss = out.gather(&kept);
    let src = kept.iter().map(|&j| src[j]).collect();
    Outcome { gauss, src, round }
}

/// 3DGS `reset_opacity`: opacities capped at `ceiling` and their optimiser moments zeroed.
pub fn reset_opacity(g: &mut Gaussians, adam: &mut Adam, ceiling: f64) {
    let logit = (ceiling / (1.0 - ceiling)).ln();
    g.opacity.iter_mut().for_each(|o| *o = o.min(logit));
    let k = params::index("opacity");
    if adam.m.len() > k {
        adam.m[k].iter_mut().for_each(|v| *v = 0.0);
        adam.v[k].iter_mut().for_each(|v| *v = 0.0);
    }
}

/// Rebuilds the moments of the per-splat tensors of `table` (the first tensors of the
/// optimiser, in table order): row j of the new state comes from row src[j].0, zeroed when
/// src[j].1.
pub fn remap_adam(adam: &mut Adam, src: &[(usize, bool)], table: &[params::ParamSpec]) {
    if adam.m.is_empty() {
        return;
    }
    for (t, spec) in table.iter().enumerate() {
        let w = spec.width;
        for st in [&mut adam.m[t], &mut adam.v[t]] {
            let old = std::mem::take(st);
            *st = Vec::with_capacity(src.len() * w);
            for &(i, fresh) in src {
                if fresh {
                    st.extend(std::iter::repeat_n(0.0, w));
                } else {
                    st.extend_from_slice(&old[i * w..(i + 1) * w]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn splat(g: &mut Gaussians, x: f64, log_scale: f64, opacity: f64) {
        g.push([x, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [log_scale, log_scale], (opacity / (1.0 - opacity)).ln(), [0.5; 3]);
    }

    fn stats(grads: &[f64], radii: &[f64]) -> Stats {
        Stats { grad_sum: grads.iter().map(|g| 2.0 * g).collect(), views: vec![2.0; grads.len()], max_radius: radii.to_vec() }
    }

    #[test]
    fn rules_clone_small_split_large_and_prune() {
        let cfg = TrainConfig { densify_grad_threshold: 2e-4, ..Default::default() };
        let extent = 10.0; // small / large boundary at 0.01 * 10 = 0.1
        let mut g = Gaussians::default();
        splat(&mut g, 0.0, 0.05f64.ln(), 0.5); // 0: high gradient, small -> cloned
        splat(&mut g, 1.0, 0.5f64.ln(), 0.5); // 1: high gradient, large -> split into 2
        splat(&mut g, 2.0, 0.05f64.ln(), 0.5); // 2: low gradient -> kept as is
        splat(&mut g, 3.0, 0.05f64.ln(), 0.001); // 3: transparent -> pruned
        splat(&mut g, 4.0, 0.05f64.ln(), 0.5); // 4: too large on screen -> pruned when enabled
        splat(&mut g, 5.0, 2.0f64.ln(), 0.5); // 5: too large in the world (> 1.0) -> pruned when enabled
        let st = stats(&[3e-4, 5e-4, 1e-4, 0.0, 0.0, 0.0], &[2.0, 5.0, 3.0, 1.0, 25.0, 4.0]);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let o = densify_and_prune(&g, &st, &cfg, extent, true, &mut rng);
        assert_eq!(o.round, Round { cloned: 1, split: 1, pruned: 3, capped: 0 });
        // Kept originals 0 and 2, the clone of 0, the two children of 1.
        assert_eq!(o.src, vec![(0, false), (2, false), (0, true), (1, true), (1, true)]);
        assert_eq!(o.gauss.mean[2], g.mean[0]);
        assert_eq!(o.gauss.log_scale[2], g.log_scale[0]);
        for c in [3, 4] {
            assert!((o.gauss.log_scale[c][0] - (0.5f64 / 1.6).ln()).abs() < 1e-12);
            // Sampled in the splat's plane (identity rotation: z unchanged), near the parent.
            assert_eq!(o.gauss.mean[c][2], 0.0);
            assert!((o.gauss.mean[c][0] - 1.0).abs() < 5.0 * 0.5);
            assert_eq!(o.gauss.opacity[c], g.opacity[1]);
        }
        assert_ne!(o.gauss.mean[3], o.gauss.mean[4]);
        // Without size pruning the large ones stay.
        let o = densify_and_prune(&g, &st, &cfg, extent, false, &mut rng);
        assert_eq!(o.round.pruned, 1);
        assert_eq!(o.gauss.len(), 7);
    }

    #[test]
    fn the_memory_guard_keeps_the_strongest_gradients_and_reports_the_rest() {
        let cfg = TrainConfig { max_splats: 5, densify_grad_threshold: 2e-4, ..Default::default() };
        let mut g = Gaussians::default();
        for x in 0..4 {
            splat(&mut g, x as f64, 0.01f64.ln(), 0.5);
        }
        let st = stats(&[3e-4, 9e-4, 1e-3, 2e-4], &[1.0; 4]);
        let o = densify_and_prune(&g, &st, &cfg, 10.0, false, &mut rand_pcg::Pcg64::seed_from_u64(0));
        assert_eq!(o.round, Round { cloned: 1, split: 0, pruned: 0, capped: 3 });
        assert_eq!(o.src.last(), Some(&(2, true)));
    }

    #[test]
    fn opacity_reset_caps_opacities_and_clears_their_moments() {
        let mut g = Gaussians::default();
        splat(&mut g, 0.0, 0.0, 0.9);
        splat(&mut g, 1.0, 0.0, 0.001);
        let mut adam = Adam { m: vec![vec![1.0; 6], vec![1.0; 8], vec![1.0; 4], vec![1.0; 2], vec![1.0; 6]], ..Default::default() };
        adam.v = adam.m.clone();
        let before = g.opacity[1];
        reset_opacity(&mut g, &mut adam, 0.01);
        assert!((1.0 / (1.0 + (-g.opacity[0]).exp()) - 0.01).abs() < 1e-12);
        assert_eq!(g.opacity[1], before);
        assert_eq!(adam.m[3], vec![0.0; 2]);
        assert_eq!(adam.v[3], vec![0.0; 2]);
        assert_eq!(adam.m[0], vec![1.0; 6]);
    }

    #[test]
    fn optimiser_state_follows_the_splats_by_name() {
        // Two splats, SH degree 0 (widths 3, 4, 2, 1, 3): row i of every tensor holds 10 * i + t.
        let table = params::table(0);
        let mut adam = Adam::default();
        adam.m = table
            .iter()
            .enumerate()
            .map(|(t, s)| (0..2).flat_map(|i| std::iter::repeat_n((10 * i + t) as f64, s.width)).collect())
            .collect();
        adam.v = adam.m.clone();
        // Keep splat 1, a fresh clone of 0, splat 1 again (a kept copy).
        let src = [(1, false), (0, true), (1, false)];
        remap_adam(&mut adam, &src, &table);
        for (t, s) in table.iter().enumerate() {
            let want: Vec<f64> = [10 + t, usize::MAX, 10 + t]
                .iter()
                .flat_map(|&v| std::iter::repeat_n(if v == usize::MAX { 0.0 } else { v as f64 }, s.width))
                .collect();
            assert_eq!(adam.m[t], want, "{}", s.name);
            assert_eq!(adam.v[t], want, "{}", s.name);
        }
    }
}
