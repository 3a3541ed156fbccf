//! Stage 2 training (paper §3.3, appendix A.1; DESIGN.md §3): a static coarse stage, then the
//! deformation stage; photometric (1 - 0.2) L1 + 0.2 D-SSIM, confidence-weighted depth
//! supervision by the aligned depth and priors from its normals with a decaying weight
//! (MAtCha-style schedule), 2DGS normal consistency, optional 2DGS distortion; densification
//! (clone / split) and pruning with the optimizer state following the splats; 3DGS and
//! 4DGaussians learning rates scaled by the scene extent.

use crate::init;
use crate::loss::{depth_l1, photometric};
use crate::model::{DeformCache, Deformation};
use crate::temporal::{self, Lifespan};
use crate::normals::{normal_terms, prior_normals, Maps, NormalWeights, Prior, View};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::path::Path;
use uf_field::{Adam, AdamConfig, RowTensor, Schedule};
use uf_geom::{depth_normals::pixel_rays, Camera, DVec3};
use uf_io::{Error, RgbImage, Scene};
use uf_splat::{backward, render, Gaussians, ParamGrad, RenderGrad, Settings};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub iterations: usize,
    /// Fraction of iterations in the static coarse stage (4DGaussians' coarse stage).
    pub coarse_fraction: f64,
    /// D-SSIM weight (3DGS: 0.2).
    pub lambda_dssim: f64,
    /// Depth supervision weight at the start and at the end (exponential decay).
    pub depth_weight: f64,
    pub depth_weight_final: f64,
    /// 2DGS distortion weight (0 = off).
    pub distortion_weight: f64,
    /// 2DGS normal-consistency weight (2DGS `lambda_normal` = 0.05).
    pub normal_weight: f64,
    /// Fraction of the iterations before normal consistency starts (2DGS: 7,000 of 30,000).
    pub normal_from_fraction: f64,
    /// Priors from the aligned depth's normals (DESIGN.md §3, MAtCha's schedule): on the
    /// rendered normal and on the normal of the rendered depth; they decay with the depth weight.
    pub normal_prior_weight: f64,
    pub depth_normal_prior_weight: f64,
    /// Pixel stride of the initialisation from depth.
    pub init_stride: usize,
    /// Per-frame surfels for moving parts (`temporal`; our extension for large motion): static
    /// splats from the per-pixel temporal median of the aligned depth, and at every training
    /// frame splats where that frame's depth is nearer than the median by `dynamic_depth_tol`
    /// or its colour differs by `dynamic_colour_tol`, shown near their frame with a Gaussian
    /// lifespan of `dynamic_sigma` frames. `false`: the paper's single canonical-time init.
    pub dynamic_splats: bool,
    pub dynamic_depth_tol: f64,
    pub dynamic_colour_tol: f64,
    pub dynamic_stride: usize,
    pub dynamic_sigma: f64,
    /// Splats of the random initialisation (`--depth none` without reference geometry).
    pub random_init: usize,
    pub max_sh_degree: usize,
    /// Raise the SH degree every N iterations (3DGS: 1000).
    pub sh_interval: usize,
    pub densify_from: usize,
    pub densify_until_fraction: f64,
    pub densify_every: usize,
    /// Fraction of splats (by accumulated positional gradient) cloned or split per round.
    pub densify_fraction: f64,
    pub max_splats: usize,
    pub prune_opacity: f64,
    /// Split instead of clone when the larger scale exceeds this fraction of the extent
    /// (3DGS percent_dense 0.01).
    pub percent_dense: f64,
    /// 3DGS learning rates; positions are scaled by the scene extent.
    pub lr_position: f64,
    pub lr_position_final: f64,
    pub lr_rotation: f64,
    pub lr_scaling: f64,
    pub lr_opacity: f64,
    pub lr_sh: f64,
    /// 4DGaussians: grid 1.6e-3 -> 1.6e-4, deformation MLP 1.6e-4 -> 1.6e-5 (exponential),
    /// both times the scene extent (its `spatial_lr_scale`).
    pub lr_grid: f64,
    pub lr_grid_final: f64,
    pub lr_deform: f64,
    pub lr_deform_final: f64,
    pub background: [f64; 3],
    pub seed: u64,
    /// Hold out every frame with index % stride == 1 (0 = none).
    pub holdout_frame_stride: usize,
    /// Checkpoint every N iterations (0 = never).
    pub checkpoint_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            iterations: 3000,
            coarse_fraction: 0.2,
            lambda_dssim: 0.2,
            depth_weight: 1.0,
            depth_weight_final: 0.05,
            distortion_weight: 0.0,
            normal_weight: 0.05,
            normal_from_fraction: 0.23,
            normal_prior_weight: 0.2,
            depth_normal_prior_weight: 0.2,
            init_stride: 4,
            dynamic_splats: true,
            dynamic_depth_tol: 0.1,
            dynamic_colour_tol: 0.1,
            dynamic_stride: 2,
            dynamic_sigma: 0.6,
            random_init: 20_000,
            max_sh_degree: 1,
            sh_interval: 1000,
            densify_from: 200,
            densify_until_fraction: 0.6,
            densify_every: 100,
            densify_fraction: 0.05,
            max_splats: 60_000,
            prune_opacity: 0.005,
            percent_dense: 0.01,
            lr_position: 1.6e-4,
            lr_position_final: 1.6e-6,
            lr_rotation: 1e-3,
            lr_scaling: 5e-3,
            lr_opacity: 5e-2,
            lr_sh: 2.5e-3,
            lr_grid: 1.6e-3,
            lr_grid_final: 1.6e-4,
            lr_deform: 1.6e-4,
            lr_deform_final: 1.6e-5,
            background: [0.0; 3],
            seed: 0,
            holdout_frame_stride: 0,
            checkpoint_every: 500,
        }
    }
}

/// Where the depth supervision comes from.
pub enum DepthSource<'a> {
    /// A Stage 1 output directory (depth/, confidence/).
    Aligned(&'a Path),
    None,
}

#[derive(Clone, Serialize, Deserialize)]
pub struct Trainer {
    pub cfg: TrainConfig,
    pub gauss: Gaussians,
    pub deform: Deformation,
    pub adam: Adam,
    pub iter: usize,
    pub rng: Pcg64,
    pub curve: Vec<(usize, f64)>,
    /// Per-splat lifespans (`temporal`), in the order of `gauss`.
    pub life: Vec<Lifespan>,
    grad_accum: Vec<f64>,
    grad_count: Vec<f64>,
    extent: f64,
    /// Remaining shuffled training pairs of the current epoch.
    order: Vec<usize>,
}

/// Training views: (camera index, frame) pairs of the training cameras and frames.
pub fn train_frames(cfg: &TrainConfig, frames: usize) -> Vec<usize> {
    (0..frames).filter(|f| cfg.holdout_frame_stride == 0 || f % cfg.holdout_frame_stride != 1).collect()
}

struct Target {
    cam: usize,
    frame: usize,
    image: RgbImage,
    depth: Option<(Vec<f32>, Vec<f32>)>,
    /// World-space normals of the aligned depth (camera-facing).
    normals: Option<Vec<Option<DVec3>>>,
}

fn load_depth(dir: &Path, cam: &Camera, f: usize) -> Result<(Vec<f32>, Vec<f32>), Error> {
    let d = uf_io::arrays::read_f32_2d(&dir.join("depth").join(&cam.name).join(format!("{f:05}.npy")), Some((cam.height, cam.width)))?;
    let cp = dir.join("confidence").join(&cam.name).join(format!("{f:05}.npy"));
    let c = if cp.exists() { uf_io::arrays::read_f32_2d(&cp, Some((cam.height, cam.width)))?.iter().copied().collect() } else { vec![1.0; d.len()] };
    Ok((d.iter().copied().collect(), c))
}

/// Trains on `scene` (from `resume` when given, which must come from the same config); calls
/// `progress(iter, loss, splats)` every step and `checkpoint` every `checkpoint_every` steps.
pub fn train(
    scene: &Scene,
    depth: DepthSource,
    cfg: &TrainConfig,
    resume: Option<Trainer>,
    progress: &mut dyn FnMut(usize, f64, usize),
    checkpoint: &mut dyn FnMut(&Trainer),
) -> Result<Trainer, Error> {
    let mut rng = Pcg64::seed_from_u64(cfg.seed);
    let cams = scene.train_indices();
    let frames = train_frames(cfg, scene.frames());
    if frames.is_empty() {
        return Err(Error::new(scene.root(), "no training frames left after the hold-out"));
    }
    let (extent, center) = uf_geom::scene_extent(&cams.iter().map(|&c| scene.cameras[c].clone()).collect::<Vec<_>>());
    let rays: Vec<Vec<DVec3>> = scene.cameras.iter().map(pixel_rays).collect();
    let mut targets = Vec::new();
    for &c in &cams {
        let cam = &scene.cameras[c];
        for &f in &frames {
            let d = match &depth {
                DepthSource::Aligned(dir) => Some(load_depth(dir, cam, f)?),
                DepthSource::None => None,
            };
            let normals = d.as_ref().map(|(d, _)| prior_normals(d, cam.rotation(), &rays[c], cam.width, cam.height));
            targets.push(Target { cam: c, frame: f, image: scene.image(c, f)?, depth: d, normals });
        }
    }
    let mut g = Gaussians { sh_degree: 0, ..Default::default() };
    let f0 = frames[0];
    let mut life: Vec<Lifespan> = Vec::new();
    // targets[ci * frames.len() + fi] holds camera cams[ci] at frames[fi]: reuse its image and
    // aligned depth instead of reading them again.
    for (ci, &c) in cams.iter().enumerate() {
        let cam = &scene.cameras[c];
        let at = |fi: usize| &targets[ci * frames.len() + fi];
        let img = &at(0).image;
        match &at(0).depth {
            Some(_) if cfg.dynamic_splats => {
                let depths: Vec<&[f32]> = (0..frames.len()).map(|fi| at(fi).depth.as_ref().expect("aligned depth for every target").0.as_slice()).collect();
                let images: Vec<&RgbImage> = (0..frames.len()).map(|fi| &at(fi).image).collect();
                let bg = init::Background::new(&depths, &images);
                init::from_depth(&mut g, cam, &bg.depth, &bg.colour, cfg.init_stride);
                life.resize(g.len(), [0.0, 0.0]);
                for (fi, &f) in frames.iter().enumerate() {
                    let mask = bg.dynamic_mask(depths[fi], images[fi], cfg.dynamic_depth_tol as f32, cfg.dynamic_colour_tol as f32);
                    let k = init::from_masked_depth(&mut g, cam, depths[fi], &mask, images[fi], cfg.dynamic_stride);
                    life.extend(std::iter::repeat_n([f as f64, 1.0 / cfg.dynamic_sigma], k));
                }
            }
            Some((d0, _)) => {
                init::from_depth(&mut g, cam, d0, img, cfg.init_stride);
                // Background uncovered later by moving actors (every 4th training frame).
                for fi in (1..frames.len()).step_by(4) {
                    let t = at(fi);
                    init::disoccluded(&mut g, cam, d0, &t.depth.as_ref().expect("aligned depth for every target").0, &t.image, cfg.init_stride);
                }
            }
            None => {
                if let Some(r) = scene.reference(c, f0)? {
                    let d: Vec<f32> = r.depth.iter().copied().collect();
                    init::from_depth(&mut g, cam, &d, img, cfg.init_stride * 2);
                }
            }
        }
    }
    if g.is_empty() {
        let r = DVec3::splat(extent * 0.8);
        init::random(&mut g, center - r, center + r, cfg.random_init, extent * 0.01, &mut rng);
    }
    life.resize(g.len(), [0.0, 0.0]); // splats added without a lifespan are static
    // Deformation box: the initial splats' bounds, padded.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for m in &g.mean {
        for k in 0..3 {
            lo[k] = lo[k].min(m[k]);
            hi[k] = hi[k].max(m[k]);
        }
    }
    for k in 0..3 {
        let pad = 0.1 * (hi[k] - lo[k]).max(1e-3);
        lo[k] -= pad;
        hi[k] += pad;
    }
    let deform = Deformation::new(lo, hi, scene.frames(), &mut rng);
    let pos = Schedule::Exponential { final_lr: cfg.lr_position_final * extent, steps: cfg.iterations };
    let adam = Adam::new(AdamConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-15,
        // mean, quat, scale, opacity, sh dc, sh rest, planes, deformation MLP
        lr: vec![cfg.lr_position * extent, cfg.lr_rotation, cfg.lr_scaling, cfg.lr_opacity, cfg.lr_sh, cfg.lr_sh / 20.0, cfg.lr_grid * extent, cfg.lr_deform * extent],
        schedule: vec![
            pos,
            Schedule::Constant,
            Schedule::Constant,
            Schedule::Constant,
            Schedule::Constant,
            Schedule::Constant,
            Schedule::Exponential { final_lr: cfg.lr_grid_final * extent, steps: cfg.iterations },
            Schedule::Exponential { final_lr: cfg.lr_deform_final * extent, steps: cfg.iterations },
        ],
    });
    let n = g.len();
    let mut t = match resume {
        Some(r) => r,
        None => Trainer { cfg: cfg.clone(), gauss: g, deform, adam, iter: 0, rng, curve: Vec::new(), life, grad_accum: vec![0.0; n], grad_count: vec![0.0; n], extent, order: Vec::new() },
    };
    let settings = Settings { background: cfg.background };
    let coarse = (cfg.coarse_fraction * cfg.iterations as f64) as usize;
    // Reused across iterations (buffers sized on first use).
    let mut dc = DeformCache::default();
    while t.iter < cfg.iterations {
        if t.order.is_empty() {
            t.order = (0..targets.len()).collect();
            let mut order = std::mem::take(&mut t.order);
            order.shuffle(&mut t.rng);
            t.order = order;
        }
        let tg = &targets[t.order.pop().expect("refilled above")];
        let cam = &scene.cameras[tg.cam];
        t.gauss.sh_degree = (t.iter / cfg.sh_interval.max(1)).min(cfg.max_sh_degree);
        let deformed = t.iter >= coarse;
        // The splats alive at this frame, deformed, their opacity scaled by their lifespan.
        let (idx, fac) = temporal::active(&t.life, tg.frame);
        let sub = temporal::select(&t.gauss, &idx);
        let mut g_t = if deformed { t.deform.apply(&sub, tg.frame, &mut dc) } else { sub.clone() };
        temporal::fade(&mut g_t, &fac);
        let r = render(&g_t, cam, &settings);
        let (mut loss, grgb) = photometric(&r.rgb, &tg.image.data, cam.width, cam.height, cfg.lambda_dssim);
        let mut rg = RenderGrad { rgb: grgb, ..Default::default() };
        let wgt = Schedule::Exponential { final_lr: cfg.depth_weight_final, steps: cfg.iterations }.lr(cfg.depth_weight, t.iter);
        if let Some((d, c)) = &tg.depth {
            let (l, gd, ga) = depth_l1(&r.depth_sum, &r.alpha, d, c, wgt / extent);
            loss += l;
            rg.depth_sum = gd;
            rg.alpha = ga;
        }
        let decay = if cfg.depth_weight > 0.0 { wgt / cfg.depth_weight } else { 1.0 };
        let consistency = if t.iter as f64 >= cfg.normal_from_fraction * cfg.iterations as f64 { cfg.normal_weight } else { 0.0 };
        let prior = tg.normals.as_ref().zip(tg.depth.as_ref()).map(|(n, (_, c))| Prior { normals: n, conf: c });
        let wt = NormalWeights { consistency, rendered_prior: decay * cfg.normal_prior_weight, depth_prior: decay * cfg.depth_normal_prior_weight };
        if wt.consistency > 0.0 || (prior.is_some() && wt.rendered_prior + wt.depth_prior > 0.0) {
            let maps = Maps { normal_sum: &r.normal_sum, depth_sum: &r.depth_sum, alpha: &r.alpha, alpha_weight: &r.alpha };
            let view = View { rot: cam.rotation(), rays: &rays[tg.cam], w: cam.width, h: cam.height };
            let (l, ng) = normal_terms(&maps, prior, &view, wt);
            loss += l;
            add_into(&mut rg.normal_sum, &ng.normal_sum);
            add_into(&mut rg.depth_sum, &ng.depth_sum);
            add_into(&mut rg.alpha, &ng.alpha);
        }
        if cfg.distortion_weight > 0.0 {
            let npx = r.distortion.len() as f64;
            loss += cfg.distortion_weight * r.distortion.iter().sum::<f64>() / npx;
            rg.distortion = vec![cfg.distortion_weight / npx; r.distortion.len()];
        }
        let mut dg_t = backward(&g_t, cam, &r, &rg);
        temporal::fade_backward(&mut dg_t, &sub.opacity, &fac);
        let mut dgrad = t.deform.zero_grad();
        let dg_sub = if deformed { t.deform.backward(&sub, &dg_t, &mut dc, &mut dgrad) } else { dg_t };
        // Densification statistics over the splats that took part: positional gradient
        // magnitude (ranked, so its scale does not matter).
        for (p, &i) in dg_sub.iter().zip(&idx) {
            t.grad_accum[i] += DVec3::from_array(p.mean).length();
            t.grad_count[i] += 1.0;
        }
        t.step(&dg_sub, &idx, &dgrad, deformed);
        t.iter += 1;
        if t.iter % 10 == 0 {
            t.curve.push((t.iter, loss));
        }
        let until = (cfg.densify_until_fraction * cfg.iterations as f64) as usize;
        if t.iter >= cfg.densify_from && t.iter < until && t.iter % cfg.densify_every == 0 {
            t.densify_and_prune();
        }
        progress(t.iter, loss, t.gauss.len());
        if cfg.checkpoint_every > 0 && t.iter % cfg.checkpoint_every == 0 && t.iter < cfg.iterations {
            checkpoint(&t);
        }
    }
    Ok(t)
}

/// Adds a gradient into a render-gradient buffer (empty = zero).
fn add_into(acc: &mut Vec<f64>, g: &[f64]) {
    if acc.is_empty() {
        acc.extend_from_slice(g);
    } else {
        acc.iter_mut().zip(g).for_each(|(a, b)| *a += b);
    }
}

impl Trainer {
    /// Adam on the splats that took part in this view (`idx`, gradients `dg` in that order;
    /// selective Adam) and on the deformation field (dense; zero gradient in the coarse stage).
    fn step(&mut self, dg: &[ParamGrad], idx: &[usize], dgrad: &crate::model::DeformGrad, deformed: bool) {
        let rest_w = rest_width(self.cfg.max_sh_degree);
        let gm: Vec<f64> = dg.iter().flat_map(|p| p.mean).collect();
        let gq: Vec<f64> = dg.iter().flat_map(|p| p.quat).collect();
        let gs: Vec<f64> = dg.iter().flat_map(|p| p.log_scale).collect();
        let go: Vec<f64> = dg.iter().map(|p| p.opacity).collect();
        // SH DC (group 4) and the coefficients up to the maximum degree (group 5) as one row.
        let gsh: Vec<f64> = dg.iter().flat_map(|p| p.sh.as_flattened()[..3 + rest_w].to_vec()).collect();
        let zero_planes = vec![0.0f32; dgrad.planes.len()];
        let g = &mut self.gauss;
        let row = |param, stride, width, grad, group| RowTensor { param, stride, offset: 0, width, grad, group, split: None };
        let mut sparse = [
            row(g.mean.as_flattened_mut(), 3, 3, &gm[..], 0),
            row(g.quat.as_flattened_mut(), 4, 4, &gq[..], 1),
            row(g.log_scale.as_flattened_mut(), 2, 2, &gs[..], 2),
            row(g.opacity.as_mut_slice(), 1, 1, &go[..], 3),
            RowTensor { split: Some((3, 5)), ..row(g.sh.as_flattened_mut().as_flattened_mut(), 48, 3 + rest_w, &gsh[..], 4) },
        ];
        let mut dense: Vec<(&mut [f32], &[f32], usize)> = vec![(self.deform.planes.data.as_mut_slice(), if deformed { &dgrad.planes } else { &zero_planes }, 6)];
        for (p, gr, _) in self.deform.mlp.tensors(&dgrad.mlp) {
            dense.push((p, gr, 7));
        }
        self.adam.update_rows(&mut sparse, idx, &mut dense, 1.0);
    }

    /// Clones (small) or splits (large) the splats with the largest accumulated positional
    /// gradients, prunes transparent ones; Adam moments follow (copied for clones, reset
    /// for split children and dropped for pruned splats).
    pub fn densify_and_prune(&mut self) {
        let n = self.gauss.len();
        let avg: Vec<f64> = (0..n).map(|i| if self.grad_count[i] > 0.0 { self.grad_accum[i] / self.grad_count[i] } else { 0.0 }).collect();
        let mut idx: Vec<usize> = (0..n).collect();
        idx.sort_by(|&a, &b| avg[b].total_cmp(&avg[a]).then(a.cmp(&b)));
        let room = self.cfg.max_splats.saturating_sub(n);
        let k = ((self.cfg.densify_fraction * n as f64) as usize).min(room);
        let chosen: Vec<usize> = idx[..k].iter().copied().filter(|&i| avg[i] > 0.0).collect();
        // (source index, reset state?) for every splat after this round.
        let mut src: Vec<(usize, bool)> = Vec::with_capacity(n + chosen.len());
        let mut keep = vec![true; n];
        for i in 0..n {
            let op = 1.0 / (1.0 + (-self.gauss.opacity[i]).exp());
            if op < self.cfg.prune_opacity {
                keep[i] = false;
            }
        }
        let mut newg = self.gauss.clone();
        let mut is_split = vec![false; n];
        for &i in &chosen {
            let s = self.gauss.log_scale[i];
            let big = s[0].max(s[1]).exp() > self.cfg.percent_dense * self.extent;
            if big {
                is_split[i] = true;
                // Two children sampled on the splat's plane, scales divided by 1.6 (3DGS).
                let r = uf_splat::project::rotation(uf_splat::project::normalize_quat(self.gauss.quat[i]).0);
                for _ in 0..2 {
                    let (a, b): (f64, f64) = (self.rng.gen_range(-1.0..1.0), self.rng.gen_range(-1.0..1.0));
                    let off = [0, 1, 2].map(|k| r[k][0] * a * s[0].exp() + r[k][1] * b * s[1].exp());
                    let m = self.gauss.mean[i];
                    newg.mean.push([m[0] + off[0], m[1] + off[1], m[2] + off[2]]);
                    newg.quat.push(self.gauss.quat[i]);
                    newg.log_scale.push([s[0] - 1.6f64.ln(), s[1] - 1.6f64.ln()]);
                    newg.opacity.push(self.gauss.opacity[i]);
                    newg.sh.push(self.gauss.sh[i]);
                    src.push((i, true));
                }
            } else {
                newg.mean.push(self.gauss.mean[i]);
                newg.quat.push(self.gauss.quat[i]);
                newg.log_scale.push(s);
                newg.opacity.push(self.gauss.opacity[i]);
                newg.sh.push(self.gauss.sh[i]);
                src.push((i, false));
            }
        }
        let mut keep_all = keep.clone();
        for (i, &sp) in is_split.iter().enumerate() {
            if sp {
                keep_all[i] = false; // the parent of a split is replaced by its children
            }
        }
        keep_all.extend(std::iter::repeat_n(true, src.len()));
        let mut full_src: Vec<(usize, bool)> = (0..n).map(|i| (i, false)).collect();
        full_src.extend(src);
        let kept: Vec<(usize, bool)> = full_src.iter().zip(&keep_all).filter(|(_, &k)| k).map(|(s, _)| *s).collect();
        newg.retain(&keep_all);
        remap_adam(&mut self.adam, &kept, &[3, 4, 2, 1, 3 + rest_width(self.cfg.max_sh_degree)]);
        // Every splat inherits its source's lifespan (the Trainer may predate lifespans: static).
        self.life.resize(n, [0.0, 0.0]);
        self.life = kept.iter().map(|&(i, _)| self.life[i]).collect();
        self.gauss = newg;
        let m = self.gauss.len();
        self.grad_accum = vec![0.0; m];
        self.grad_count = vec![0.0; m];
    }
}

/// Floats of the SH coefficients above degree 0 up to `degree` (3 per coefficient).
fn rest_width(degree: usize) -> usize {
    3 * ((degree + 1) * (degree + 1) - 1)
}

/// Rebuilds the moments of the first `widths.len()` tensors (per-splat rows of the given
/// widths): row j of the new state comes from row src[j].0, zeroed when src[j].1.
pub fn remap_adam(adam: &mut Adam, src: &[(usize, bool)], widths: &[usize]) {
    if adam.m.is_empty() {
        return;
    }
    for (t, &w) in widths.iter().enumerate() {
        for st in [&mut adam.m[t], &mut adam.v[t]] {
            let old = std::mem::take(st);
            *st = src.iter().flat_map(|&(i, reset)| if reset { vec![0.0; w] } else { old[i * w..(i + 1) * w].to_vec() }).collect();
        }
    }
}

impl Trainer {
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), Error> {
        let bytes = bincode::serialize(self).map_err(|e| Error::new(path, e.to_string()))?;
        uf_io::atomic::write_bytes(path, &bytes)
    }

    pub fn load_checkpoint(path: &Path, cfg: &TrainConfig) -> Result<Trainer, Error> {
        let bytes = std::fs::read(path).map_err(|e| Error::new(path, format!("cannot read checkpoint: {e}")))?;
        let t: Trainer = bincode::deserialize(&bytes).map_err(|e| Error::new(path, format!("corrupt checkpoint: {e}")))?;
        if serde_json::to_string(&t.cfg).ok() != serde_json::to_string(cfg).ok() {
            return Err(Error::new(path, "checkpoint was written with a different training configuration"));
        }
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_state_follows_cloned_split_and_pruned_splats() {
        let mut adam = Adam::default();
        // Two tensors: width 2 and width 1, three splats with recognisable moments.
        adam.m = vec![vec![0.0, 0.1, 1.0, 1.1, 2.0, 2.1], vec![10.0, 11.0, 12.0]];
        adam.v = adam.m.clone();
        // Keep splat 2, drop 0 (pruned) and 1 (split into two fresh children), clone 2.
        let src = [(2, false), (1, true), (1, true), (2, false)];
        remap_adam(&mut adam, &src, &[2, 1]);
        assert_eq!(adam.m[0], vec![2.0, 2.1, 0.0, 0.0, 0.0, 0.0, 2.0, 2.1]);
        assert_eq!(adam.m[1], vec![12.0, 0.0, 0.0, 12.0]);
        assert_eq!(adam.v, adam.m);
    }
}
