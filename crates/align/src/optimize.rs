//! The Stage 1 optimisation: all views and frames jointly, `frames_per_iter` random time steps
//! (with all their views) per iteration, Adam with per-group learning rates and cosine decay.

use crate::config::{AlignConfig, SsiKind, Temporal};
use crate::losses::{
    fit::fit,
    matching::matching,
    order::{reprojection, Terms},
    ssi,
    structure::{structure, StructWeights},
};
use crate::model::{DepthField, FieldGrad, Workspace};
use crate::problem::Problem;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use uf_field::{Adam, AdamConfig, Schedule};

/// Loss components of one iteration (weighted, as they enter the total).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossParts {
    pub fit: f64,
    pub structure: f64,
    pub matching: f64,
    pub order: f64,
    /// L_consist (`losses::consistency`; absent from logs written before it).
    #[serde(default)]
    pub consist: f64,
    pub ssi: f64,
    pub reg: f64,
}

impl LossParts {
    pub fn total(&self) -> f64 {
        self.fit + self.structure + self.matching + self.order + self.consist + self.ssi + self.reg
    }
    /// Every term times `k` (the mean over accumulated batches).
    pub(crate) fn scaled(&self, k: f64) -> LossParts {
        LossParts {
            fit: self.fit * k,
            structure: self.structure * k,
            matching: self.matching * k,
            order: self.order * k,
            consist: self.consist * k,
            ssi: self.ssi * k,
            reg: self.reg * k,
        }
    }
    pub(crate) fn add(&mut self, o: &LossParts) {
        self.fit += o.fit;
        self.structure += o.structure;
        self.matching += o.matching;
        self.order += o.order;
        self.consist += o.consist;
        self.ssi += o.ssi;
        self.reg += o.reg;
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LogRow {
    pub iter: usize,
    pub total: f64,
    pub parts: LossParts,
}

/// Losses of a batch of charts (all views of `frames`, in frame-major order) given their
/// depths and confidence logits. Returns the parts and dL/dD, dL/dtheta per batch chart.
pub fn batch_loss(p: &Problem, frames: &[usize], depths: &[Vec<f64>], thetas: &[Vec<f64>]) -> (LossParts, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    batch_loss_terms(p, frames, depths, Some(thetas))
}

/// `batch_loss`, with L_fit left out where `thetas` is None (the device evaluates it,
/// `crate::device`); the confidence gradients are then empty.
pub(crate) fn batch_loss_terms(
    p: &Problem,
    frames: &[usize],
    depths: &[Vec<f64>],
    thetas: Option<&[Vec<f64>]>,
) -> (LossParts, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let cfg = &p.cfg;
    let nv = p.views.len();
    let nb = frames.len() * nv;
    let chart_w = 1.0 / nb as f64;
    let sw = struct_weights(cfg);
    // Per-chart terms in parallel.
    let per: Vec<(LossParts, Vec<f64>, Vec<f64>)> = (0..nb)
        .into_par_iter()
        .map(|b| {
            let (f, v) = (frames[b / nv], b % nv);
            let c = p.chart(v, f);
            let g = &p.views[v];
            let n = g.len();
            let (mut gd, mut gt) = (vec![0.0; n], vec![0.0; if thetas.is_some() { n } else { 0 }]);
            let mut lp = LossParts::default();
            if let Some(th) = thetas {
                lp.fit = fit(&depths[b], &c.dref, &c.wfit, &th[b], cfg.fit_alpha, chart_w, &mut gd, &mut gt);
            }
            if cfg.w_struct > 0.0 {
                lp.structure = structure(&depths[b], &c.d0, &g.rays, g.cam.width, g.cam.height, sw, cfg.w_struct * chart_w, &mut gd);
            }
            if cfg.w_ssi > 0.0 {
                let valid: Vec<usize> = (0..n).collect();
                lp.ssi = match cfg.ssi {
                    SsiKind::MedianMad => ssi::ssi_median_mad(&depths[b], &c.d0, &valid, cfg.w_ssi * chart_w, &mut gd),
                    SsiKind::LeastSquares => ssi::ssi_least_squares(&depths[b], &c.d0, &valid, cfg.w_ssi * chart_w, &mut gd),
                };
            }
            (lp, gd, gt)
        })
        .collect();
    let mut parts = LossParts::default();
    let mut gds = Vec::with_capacity(nb);
    let mut gts = Vec::with_capacity(nb);
    for (lp, gd, gt) in per {
        parts.add(&lp);
        gds.push(gd);
        gts.push(gt);
    }
    // Cross-view terms per time step.
    let frame_w = 1.0 / frames.len() as f64;
    let views: Vec<&crate::losses::ViewGeom> = p.views.iter().collect();
    for (fi, &f) in frames.iter().enumerate() {
        let ds: Vec<&[f64]> = (0..nv).map(|v| depths[fi * nv + v].as_slice()).collect();
        let mut gs: Vec<&mut [f64]> = gds[fi * nv..(fi + 1) * nv].iter_mut().map(|g| g.as_mut_slice()).collect();
        if cfg.w_order > 0.0 || cfg.w_consist > 0.0 {
            let (o, c) =
                reprojection(&views, &ds, (cfg.w_order * frame_w, order_terms(cfg)), (cfg.w_consist * frame_w, cfg.consist_band), &mut gs);
            parts.order += o;
            parts.consist += c;
        }
        if cfg.w_match > 0.0 {
            parts.matching += matching(&views, &ds, &p.matches[f], p.extent(), cfg.w_match * frame_w, &mut gs);
        }
    }
    (parts, gds, gts)
}

/// L_struct's inner weights as the config sets them (the CPU and the device step).
pub(crate) fn struct_weights(cfg: &AlignConfig) -> StructWeights {
    StructWeights { normal: cfg.w_normal, curvature: cfg.w_curvature, depth_grad: cfg.w_depth_grad }
}

/// How L_order is applied, as the config sets it (the CPU and the device step).
pub(crate) fn order_terms(cfg: &AlignConfig) -> Terms {
    Terms { surface_share: cfg.order_surface_share, max_violation: cfg.order_max_violation }
}

/// A chart's depth from its field output: D = D0 + E out / |r|, clamped below at 1e-3.
pub(crate) fn depth_of(p: &Problem, view: usize, c: &crate::problem::Chart, out: &[f32]) -> Vec<f64> {
    let e = p.extent();
    c.d0.iter().zip(out).zip(&p.inv_rnorm[view]).map(|((&d0, &o), &ir)| (d0 + e * o as f64 * ir).max(1e-3)).collect()
}

/// dL/d(field output) from dL/dD through `depth_of` (nothing where the clamp held).
pub(crate) fn output_grad<'a>(p: &'a Problem, view: usize, gd: &'a [f64], d: &'a [f64]) -> impl Iterator<Item = f32> + 'a {
    let e = p.extent();
    gd.iter().zip(&p.inv_rnorm[view]).zip(d).map(move |((&g, &ir), &d)| if d > 1e-3 { (g * e * ir) as f32 } else { 0.0 })
}

/// Everything that changes during optimisation (what a checkpoint holds).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct State {
    /// The configuration the state was created with (a resumed run must match it).
    pub cfg: AlignConfig,
    pub fields: Vec<DepthField>,
    /// Confidence logits per chart (c = 1 + exp(theta)).
    pub theta: Vec<Vec<f32>>,
    pub adam: Adam,
    pub rng: Pcg64,
    pub iter: usize,
    pub curve: Vec<LogRow>,
}

/// Which field and which of its frames serve chart (view, frame).
pub fn field_of(cfg: &AlignConfig, frames: usize, view: usize, frame: usize) -> (usize, usize) {
    match cfg.temporal {
        Temporal::PerFrame => (view * frames + frame, 0),
        _ => (view, frame),
    }
}

impl State {
    pub fn new(p: &Problem) -> State {
        let cfg = &p.cfg;
        let mut rng = Pcg64::seed_from_u64(cfg.seed);
        let nfields = if cfg.temporal == Temporal::PerFrame { p.views.len() * p.frames } else { p.views.len() };
        let fields: Vec<DepthField> = (0..nfields)
            .map(|k| {
                let v = if cfg.temporal == Temporal::PerFrame { k / p.frames } else { k };
                let fr = if cfg.temporal == Temporal::PerFrame { 1 } else { p.frames };
                DepthField::new(cfg, p.views[v].cam.width, p.views[v].cam.height, fr, &mut rng)
            })
            .collect();
        let theta = p.charts.iter().map(|c| vec![0.0f32; c.d0.len()]).collect();
        let sched = Schedule::Cosine { final_lr: cfg.lr_final, steps: cfg.iterations };
        let adam = Adam::new(AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: cfg.adam_eps,
            // groups: 0 encodings, 1 MLP, 2 ResField, 3 confidence
            lr: vec![cfg.lr_encoding, cfg.lr_mlp, cfg.lr_mlp, cfg.lr_mlp],
            schedule: vec![sched; 4],
        });
        State { cfg: cfg.clone(), fields, theta, adam, rng, iter: 0, curve: Vec::new() }
    }

    /// Depth map of chart (view, frame) from the current fields (workspace kept for backward).
    pub fn depth(&self, p: &Problem, view: usize, frame: usize, ws: &mut Workspace) -> Vec<f64> {
        let (fi, ff) = field_of(&p.cfg, p.frames, view, frame);
        let c = p.chart(view, frame);
        let t = if p.frames > 1 { frame as f64 / (p.frames - 1) as f64 } else { 0.0 };
        self.fields[fi].forward(&p.uv[view], &c.zq, ff, t, ws);
        depth_of(p, view, c, &ws.out)
    }

    /// One optimisation step (with gradient accumulation); returns the mean loss parts.
    pub fn step(&mut self, p: &Problem, wss: &mut Vec<Workspace>) -> LossParts {
        let cfg = &p.cfg;
        let nv = p.views.len();
        let mut grads: Vec<FieldGrad> = self.fields.iter().map(|f| f.zero_grad()).collect();
        let mut gtheta: Vec<Option<Vec<f32>>> = vec![None; p.charts.len()];
        let mut parts = LossParts::default();
        let all: Vec<usize> = (0..p.frames).collect();
        for _ in 0..cfg.accumulation {
            let frames: Vec<usize> = all.choose_multiple(&mut self.rng, cfg.frames_per_iter.min(p.frames)).copied().collect();
            let nb = frames.len() * nv;
            wss.resize_with(nb, Workspace::default);
            let mut depths = Vec::with_capacity(nb);
            let mut thetas = Vec::with_capacity(nb);
            for b in 0..nb {
                let (f, v) = (frames[b / nv], b % nv);
                depths.push(self.depth(p, v, f, &mut wss[b]));
                thetas.push(self.theta[v * p.frames + f].iter().map(|&x| x as f64).collect::<Vec<f64>>());
            }
            let (lp, gds, gts) = batch_loss(p, &frames, &depths, &thetas);
            parts.add(&lp);
            for b in 0..nb {
                let (f, v) = (frames[b / nv], b % nv);
                let ws = &mut wss[b];
                ws.dout.clear();
                ws.dout.extend(output_grad(p, v, &gds[b], &depths[b]));
                let (fi, _) = field_of(cfg, p.frames, v, f);
                self.fields[fi].backward(&p.uv[v], &p.chart(v, f).zq, ws, &mut grads[fi]);
                let ci = v * p.frames + f;
                let gt = gtheta[ci].get_or_insert_with(|| vec![0.0; gts[b].len()]);
                for (a, &g) in gt.iter_mut().zip(&gts[b]) {
                    *a += g as f32;
                }
            }
        }
        let inv = 1.0 / cfg.accumulation as f64;
        let mut reg = 0.0;
        for (f, g) in self.fields.iter().zip(&mut grads) {
            reg += f.regularise(cfg.w_enc_l2 * cfg.accumulation as f64, cfg.w_depth_tv * cfg.accumulation as f64, g);
        }
        parts.reg += reg;
        let zero: Vec<Vec<f32>> = self.theta.iter().map(|t| vec![0.0; t.len()]).collect();
        {
            let mut tensors: Vec<(&mut [f32], &[f32], usize)> = Vec::new();
            for (f, g) in self.fields.iter_mut().zip(&grads) {
                tensors.push((f.grid.data.as_mut_slice(), g.grid.as_slice(), 0));
                tensors.push((f.zgrid.data.as_mut_slice(), g.zgrid.as_slice(), 0));
                for (t, gr, grp) in f.mlp.tensors(&g.mlp) {
                    tensors.push((t, gr, 1 + grp));
                }
            }
            for (i, th) in self.theta.iter_mut().enumerate() {
                let g = gtheta[i].as_deref().unwrap_or(&zero[i]);
                tensors.push((th.as_mut_slice(), g, 3));
            }
            self.adam.update(&mut tensors, inv);
        }
        self.iter += 1;
        parts.scaled(inv)
    }

    /// Runs until `cfg.iterations`, calling `on_step` after each step; `on_checkpoint` every
    /// `checkpoint_every` steps. Stops with the cause when the loss stops being finite (the
    /// state is then past saving; the last checkpoint is the one to resume from).
    pub fn run(
        &mut self,
        p: &Problem,
        on_step: &mut dyn FnMut(&State, &LossParts),
        on_checkpoint: &mut dyn FnMut(&State),
    ) -> Result<(), String> {
        let mut wss = Vec::new();
        while self.iter < p.cfg.iterations {
            let lp = self.step(p, &mut wss);
            if !lp.total().is_finite() {
                return Err(format!(
                    "alignment stopped at iteration {}: the loss is not finite (fit {}, structure {}, matching {}, order {}, consist {}, ssi {}, reg {})",
                    self.iter, lp.fit, lp.structure, lp.matching, lp.order, lp.consist, lp.ssi, lp.reg
                ));
            }
            self.log(&lp, p);
            on_step(self, &lp);
            if p.cfg.checkpoint_every > 0 && self.iter.is_multiple_of(p.cfg.checkpoint_every) && self.iter < p.cfg.iterations {
                on_checkpoint(self);
            }
        }
        Ok(())
    }

    /// Records a step's losses in the curve every `log_every` iterations (and the first).
    pub fn log(&mut self, lp: &LossParts, p: &Problem) {
        if self.iter.is_multiple_of(p.cfg.log_every.max(1)) || self.iter == 1 {
            self.curve.push(LogRow { iter: self.iter, total: lp.total(), parts: *lp });
        }
    }

    /// Final aligned depth (normalised units) and confidence in [0, 1] for every chart.
    pub fn results(&self, p: &Problem) -> Vec<(Vec<f64>, Vec<f32>)> {
        let mut ws = Workspace::default();
        p.charts
            .iter()
            .enumerate()
            .map(|(ci, c)| {
                let d = self.depth(p, c.view, c.frame, &mut ws);
                // Learned fit confidence c = 1 + exp(theta) mapped to [0, 1] as sigmoid(theta).
                let conf = self.theta[ci].iter().map(|&t| 1.0 / (1.0 + (-t).exp())).collect();
                (d, conf)
            })
            .collect()
    }
}

impl State {
    /// Writes a checkpoint atomically (`uf_io::checkpoint`).
    /// Writes the state as a checkpoint of the scene with `Scene::fingerprint` `scene`.
    pub fn save(&self, path: &std::path::Path, scene: u32) -> Result<(), uf_io::Error> {
        uf_io::checkpoint::save(path, uf_io::checkpoint::Kind::Align, scene, self)
    }

    /// Loads a checkpoint written by `save` for the same scene and configuration.
    pub fn load(path: &std::path::Path, cfg: &AlignConfig, scene: u32) -> Result<State, uf_io::Error> {
        let s: State = uf_io::checkpoint::load(path, uf_io::checkpoint::Kind::Align, scene)?;
        if &s.cfg != cfg {
            return Err(uf_io::Error::new(path, "checkpoint was written with a different configuration (preset, overrides or seed)"));
        }
        Ok(s)
    }
}
