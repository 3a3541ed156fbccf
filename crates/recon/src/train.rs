//! Stage 2 training (paper §3.3, appendix A.1; docs/METHOD.md §2): a static coarse stage, then the
//! deformation stage; photometric (1 - lambda) L1 + lambda D-SSIM (`lambda_dssim`),
//! confidence-weighted depth supervision by the aligned depth and priors from its normals with a
//! decaying weight (MAtCha-style schedule), 2DGS normal consistency, optional 2DGS distortion; 3DGS adaptive
//! density control (`density`) with the optimizer state following the splats; 3DGS and
//! 4DGaussians learning rates scaled by the scene extent.

use crate::config::TrainConfig;
use crate::deformation::{DeformCache, DeformGrad, Deformation};
use crate::density::{self, Round, Stats};
use crate::init;
use crate::loss::{depth_l1_into, photometric_into, PhotoBuffers};
use crate::normals::{normal_terms_into, prior_normals, Maps, NormalBuffers, NormalGrad, NormalWeights, Prior, View};
use crate::temporal::{self, Lifespan};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::path::Path;
use uf_field::{Adam, AdamConfig, RowTensor, Schedule};
use uf_geom::{depth_normals::pixel_rays, Camera, DVec3};
use uf_io::{Error, RgbImage, Scene};
use uf_splat::{backward_into, params, render_into, Gaussians, ParamGrad, Render, RenderGrad, Settings};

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
    /// Density-control statistics since the last round, and what each round did.
    pub stats: Stats,
    pub rounds: Vec<(usize, Round)>,
    pub initial_splats: usize,
    /// Steps that ran resident on a GPU (`device`).
    #[serde(default)]
    pub device_steps: usize,
    pub(crate) extent: f64,
    /// Remaining shuffled training pairs of the current epoch.
    order: Vec<usize>,
    /// Buffers of a step, kept across iterations (not part of a checkpoint).
    #[serde(skip)]
    work: StepBuffers,
    /// The SH degree this scene trains up to (`TrainConfig::sh_degree_for` its training
    /// cameras): the optimised SH row holds only its coefficients. Saved, so that a trainer
    /// read from a checkpoint densifies with the table its Adam state was made for.
    sh_max: usize,
}

/// What a step writes and reads back within one view, sized by the largest view so far: once
/// they have grown, a step allocates nothing that grows with the splats or the pixels
/// (tested in tests/step_alloc.rs).
#[derive(Clone, Default)]
struct StepBuffers {
    /// The splats alive at the view's frame and their lifespan factors (`temporal::active`).
    idx: Vec<usize>,
    fac: Vec<f64>,
    /// Those splats when not all are (`temporal::select`), and the model as rendered when it
    /// differs from both (deformed and / or faded).
    sel: Gaussians,
    shown: Gaussians,
    render: Render,
    grad: RenderGrad,
    photo: PhotoBuffers,
    normal: NormalGrad,
    normal_buf: NormalBuffers,
    /// Per-splat gradients of the view's splats (deformed, then canonical in place).
    dg: Vec<ParamGrad>,
    /// The deformation field's gradient (zeroed each view).
    dgrad: Option<DeformGrad>,
    /// Gradients packed as the optimiser's rows: mean, quat, log-scale, opacity, SH.
    rows: [Vec<f64>; 5],
    /// The target image re-composited onto this step's random background.
    target: Vec<f32>,
}

/// Training frames: all frames but the held-out ones.
pub fn train_frames(cfg: &TrainConfig, frames: usize) -> Vec<usize> {
    (0..frames).filter(|f| cfg.holdout_frame_stride == 0 || f % cfg.holdout_frame_stride != 1).collect()
}

/// One training view: a training camera at a training frame, with its supervision.
struct Target {
    cam: usize,
    frame: usize,
    image: RgbImage,
    /// The image's alpha, for random backgrounds (`image` is flattened onto the training
    /// background).
    alpha: Option<Vec<f32>>,
    depth: Option<(Vec<f32>, Vec<f32>)>,
    /// World-space normals of the aligned depth (camera-facing).
    normals: Option<Vec<Option<DVec3>>>,
}

impl Target {
    /// What the device step needs of the target (`device::Session::start`).
    fn device(&self) -> crate::device::TargetData<'_> {
        crate::device::TargetData {
            image: self.image.data.as_slice(),
            alpha: self.alpha.as_deref(),
            depth: self.depth.as_ref().map(|(d, c)| (d.as_slice(), c.as_slice())),
            normals: self.normals.as_deref(),
        }
    }
}

fn load_depth(dir: &Path, cam: &Camera, f: usize) -> Result<(Vec<f32>, Vec<f32>), Error> {
    let layout = uf_io::layout::AlignDir::new(dir);
    let d = uf_io::arrays::read_f32_2d(&layout.depth(&cam.name, f), Some((cam.height, cam.width)))?;
    let cp = layout.confidence(&cam.name, f);
    let c = if cp.exists() {
        uf_io::arrays::read_f32_2d(&cp, Some((cam.height, cam.width)))?.iter().copied().collect()
    } else {
        vec![1.0; d.len()]
    };
    Ok((d.iter().copied().collect(), c))
}

/// Everything fixed during training: the views, their rays, the scene extent.
struct Data {
    targets: Vec<Target>,
    rays: Vec<Vec<DVec3>>,
    cams: Vec<usize>,
    frames: Vec<usize>,
    extent: f64,
    center: DVec3,
}

impl Data {
    fn load(scene: &Scene, depth: &DepthSource, cfg: &TrainConfig) -> Result<Data, Error> {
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
                let d = match depth {
                    DepthSource::Aligned(dir) => Some(load_depth(dir, cam, f)?),
                    DepthSource::None => None,
                };
                let normals = d.as_ref().map(|(d, _)| prior_normals(d, cam.rotation(), &rays[c], cam.width, cam.height));
                // The image over the training background (re-composited when it has alpha and
                // was flattened onto another colour), and its alpha for random backgrounds.
                let (image, alpha) = scene.image_over(c, f, cfg.background.map(|v| v as f32))?;
                let alpha = alpha.filter(|_| cfg.random_background);
                targets.push(Target { cam: c, frame: f, image, alpha, depth: d, normals });
            }
        }
        Ok(Data { targets, rays, cams, frames, extent, center })
    }

    /// targets[ci * frames.len() + fi] holds camera cams[ci] at frames[fi].
    fn at(&self, ci: usize, fi: usize) -> &Target {
        &self.targets[ci * self.frames.len() + fi]
    }
}

/// The aligned depth of a view, when training with one.
fn aligned(t: &Target) -> Option<&[f32]> {
    t.depth.as_ref().map(|d| d.0.as_slice())
}

/// The initial splats and their lifespans: from the aligned depth (static background plus
/// per-frame moving parts, or the paper's canonical-time init), from the reference geometry
/// (`--depth none`, Def-2DGS from SfM points), or at random.
fn initial_splats(scene: &Scene, data: &Data, cfg: &TrainConfig, rng: &mut Pcg64) -> Result<(Gaussians, Vec<Lifespan>), Error> {
    let mut g = Gaussians { sh_degree: 0, ..Default::default() };
    let mut life: Vec<Lifespan> = Vec::new();
    if data.targets[0].depth.is_none() {
        // Def-2DGS: from the scene's reference points (SfM / triangulation), as 3DGS and
        // 4DGaussians initialise from COLMAP points.
        if let Some((pts, rgb)) = scene.reference_points_canonical(data.frames[0])? {
            if !pts.is_empty() {
                let colours = match rgb {
                    Some(c) if c.iter().any(|v| v.iter().any(|&b| b > 0)) => c.iter().map(|v| v.map(|b| b as f64 / 255.0)).collect(),
                    _ => point_colours(scene, data, &pts),
                };
                init::from_points(&mut g, &pts, &colours, rng);
                life.resize(g.len(), [0.0, 0.0]);
                return Ok((g, life));
            }
        }
    }
    for (ci, &c) in data.cams.iter().enumerate() {
        let cam = &scene.cameras[c];
        let nf = data.frames.len();
        let first = data.at(ci, 0);
        match aligned(first) {
            Some(_) if cfg.dynamic_splats => {
                let depths: Vec<&[f32]> = (0..nf).map(|fi| aligned(data.at(ci, fi)).expect("aligned depth for every target")).collect();
                let images: Vec<&RgbImage> = (0..nf).map(|fi| &data.at(ci, fi).image).collect();
                let bg = init::Background::new(&depths, &images);
                init::from_depth(&mut g, cam, &bg.depth, &bg.colour, cfg.init_stride);
                life.resize(g.len(), [0.0, 0.0]);
                for (fi, &f) in data.frames.iter().enumerate() {
                    let mask = bg.dynamic_mask(depths[fi], images[fi], cfg.dynamic_depth_tol as f32, cfg.dynamic_colour_tol as f32);
                    let k = init::from_masked_depth(&mut g, cam, depths[fi], &mask, images[fi], cfg.dynamic_stride);
                    life.extend(std::iter::repeat_n([f as f64, 1.0 / cfg.dynamic_sigma], k));
                }
            }
            Some(d0) => {
                init::from_depth(&mut g, cam, d0, &first.image, cfg.init_stride);
                // Background uncovered later by moving actors (every 4th training frame).
                for fi in (1..nf).step_by(4) {
                    let t = data.at(ci, fi);
                    init::disoccluded(&mut g, cam, d0, aligned(t).expect("aligned depth for every target"), &t.image, cfg.init_stride);
                }
            }
            None => {
                if let Some(r) = scene.reference(c, data.frames[0])? {
                    let d: Vec<f32> = r.depth.iter().copied().collect();
                    init::from_depth(&mut g, cam, &d, &first.image, cfg.reference_stride);
                }
            }
        }
    }
    if g.is_empty() {
        // Around where the cameras look (the camera centres' mean for a forward-facing set),
        // 0.3 x the camera extent: 3DGS's [-1.3, 1.3]^3 box on NeRF-synthetic (extent 4.4).
        let train: Vec<Camera> = data.cams.iter().map(|&c| scene.cameras[c].clone()).collect();
        let focus = uf_geom::axes_focus(&train).unwrap_or(data.center);
        let r = DVec3::splat(0.3 * data.extent);
        init::random(&mut g, focus - r, focus + r, cfg.random_init, rng);
    }
    life.resize(g.len(), [0.0, 0.0]); // splats added without a lifespan are static
    Ok((g, life))
}

/// Mean colour of each point over the training images (first training frame) it projects into.
fn point_colours(scene: &Scene, data: &Data, pts: &[[f64; 3]]) -> Vec<[f64; 3]> {
    pts.iter()
        .map(|p| {
            let (mut sum, mut n) = ([0.0; 3], 0.0);
            for (ci, &c) in data.cams.iter().enumerate() {
                let cam = &scene.cameras[c];
                if let Some((px, _)) = cam.project(DVec3::from_array(*p)).filter(|(px, _)| cam.contains(*px)) {
                    let v = data.at(ci, 0).image.get(px.x as usize, px.y as usize);
                    (0..3).for_each(|k| sum[k] += v[k] as f64);
                    n += 1.0;
                }
            }
            if n > 0.0 {
                sum.map(|v| v / n)
            } else {
                [0.5; 3]
            }
        })
        .collect()
}

/// The deformation field over the initial splats' bounds, padded by 10 %.
fn new_deformation(g: &Gaussians, frames: usize, cfg: &TrainConfig, rng: &mut Pcg64) -> Deformation {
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
    Deformation::new(lo, hi, frames, &cfg.deform, rng)
}

/// 3DGS / 4DGaussians learning rates per group (the per-splat groups of `params::table`,
/// then the HexPlane and the deformation MLP).
fn optimizer(cfg: &TrainConfig, extent: f64) -> Adam {
    let expo = |final_lr: f64| Schedule::Exponential { final_lr, steps: cfg.iterations };
    let c = Schedule::Constant;
    let k = cfg.lr_factor();
    Adam::new(AdamConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-15,
        lr: vec![
            k * cfg.lr_position * extent,
            k * cfg.lr_rotation,
            k * cfg.lr_scaling,
            k * cfg.lr_opacity,
            k * cfg.lr_sh,
            k * cfg.lr_sh_rest,
            cfg.lr_grid * extent,
            cfg.lr_deform * extent,
        ],
        schedule: vec![
            expo(k * cfg.lr_position_final * extent),
            c,
            c,
            c,
            c,
            c,
            expo(cfg.lr_grid_final * extent),
            expo(cfg.lr_deform_final * extent),
        ],
    })
}

/// Trains on `scene` (from `resume` when given, which must come from the same config); calls
/// `progress(trainer, loss)` after every step, before that iteration's density control (the
/// trainer as it stands, e.g. to score it), and
/// `checkpoint` every `checkpoint_every` steps.
pub fn train(
    scene: &Scene,
    depth: DepthSource,
    cfg: &TrainConfig,
    resume: Option<Trainer>,
    progress: &mut dyn FnMut(&Trainer, f64),
    checkpoint: &mut dyn FnMut(&Trainer),
) -> Result<Trainer, Error> {
    train_observed(scene, depth, cfg, resume, progress, &|_| false, checkpoint)
}

/// [`train`], where `observe(iteration)` says at which iterations `progress` reads the
/// model itself (e.g. scores it): a run whose steps are on the device brings its state back
/// to the host for those (and every 100 iterations); between them `progress` sees the model's
/// size and the latest loss read back, not its parameters.
pub fn train_observed(
    scene: &Scene,
    depth: DepthSource,
    cfg: &TrainConfig,
    resume: Option<Trainer>,
    progress: &mut dyn FnMut(&Trainer, f64),
    observe: &dyn Fn(usize) -> bool,
    checkpoint: &mut dyn FnMut(&Trainer),
) -> Result<Trainer, Error> {
    cfg.validate().map_err(|e| Error::new(scene.root(), format!("training config: {e}")))?;
    let data = Data::load(scene, &depth, cfg)?;
    let sh_max = cfg.sh_degree_for(data.cams.len());
    let mut t = match resume {
        Some(r) => {
            r.check_matches(scene, data.extent, sh_max)?;
            r
        }
        None => {
            let mut rng = Pcg64::seed_from_u64(cfg.seed);
            let (gauss, life) = initial_splats(scene, &data, cfg, &mut rng)?;
            let deform = new_deformation(&gauss, scene.frames(), cfg, &mut rng);
            let stats = Stats::new(gauss.len());
            let adam = optimizer(cfg, data.extent);
            Trainer {
                cfg: cfg.clone(),
                initial_splats: gauss.len(),
                device_steps: 0,
                gauss,
                deform,
                adam,
                iter: 0,
                rng,
                curve: Vec::new(),
                life,
                stats,
                rounds: Vec::new(),
                extent: data.extent,
                order: Vec::new(),
                work: StepBuffers::default(),
                sh_max,
            }
        }
    };
    // A single-frame scene is static 2DGS: no deformation stage.
    let coarse = if scene.frames() == 1 { cfg.iterations } else { (cfg.coarse_fraction * cfg.iterations as f64) as usize };
    let white = cfg.background == [1.0; 3];
    let mut dc = DeformCache::default();
    // The device step (`device`), when the process has a GPU and the images are large enough
    // for its SSIM filter.
    let fits = data.targets.iter().all(|tg| tg.image.width >= 6 && tg.image.height >= 6);
    let mut gpu = crate::device::Runner::new(fits);
    let mut loss = 0.0;
    while t.iter < cfg.iterations {
        let ti = t.next_target(data.targets.len());
        let deformed = t.iter >= coarse;
        let tg = &data.targets[ti];
        let can = crate::device::supports(cfg);
        let images = || data.targets.iter().map(Target::device).collect::<Vec<_>>();
        match gpu.step(&mut t, cfg, can, (&scene.cameras[tg.cam], tg.cam, &data.rays[tg.cam]), ti, (tg.frame, deformed), images) {
            Ok(true) => {}
            Ok(false) => loss = t.view_step(scene, &data, tg, deformed, &mut dc),
            // A loss of the device's last steps that is no longer finite: stopped below.
            Err(bad) => loss = bad,
        }
        t.iter += 1;
        let last = t.iter == cfg.iterations;
        let density = cfg.densify_now(t.iter, data.targets.len());
        let reset = cfg.reset_now(t.iter, white);
        let save = cfg.checkpoint_every > 0 && t.iter % cfg.checkpoint_every == 0 && t.iter < cfg.iterations;
        // On the device: the losses every 10 steps; the whole state whenever the host reads or
        // changes it (density control, a reset, a checkpoint, `observe`, every 100 steps, the end).
        let sync = last || density || reset || save || observe(t.iter) || t.iter.is_multiple_of(100);
        if let Some(l) = gpu.after_step(&mut t, cfg, sync) {
            loss = l;
        }
        // A loss or (checked every 100 iterations and at the end) a parameter that is no
        // longer finite stops the run: nothing after it could be saved.
        if !loss.is_finite() || ((t.iter.is_multiple_of(100) || last) && !t.gauss.is_finite()) {
            let what = if loss.is_finite() { "splat parameters are" } else { "the loss is" };
            return Err(Error::new(
                scene.root(),
                format!("training stopped at iteration {}: {what} not finite (diverged; lower the learning rates)", t.iter),
            ));
        }
        if t.iter % 10 == 0 {
            t.curve.push((t.iter, loss));
        }
        // Before density control, as 3DGS's `training_report`: a model scored at an opacity
        // reset's iteration is scored as it was trained, not with every opacity at 0.01.
        progress(&t, loss);
        if density {
            t.densify_and_prune();
        }
        if reset {
            density::reset_opacity(&mut t.gauss, &mut t.adam, 0.01);
        }
        if density || reset {
            gpu.reload(&mut t);
        }
        if save {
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
    /// The SH degree this scene trains up to.
    pub(crate) fn sh_max(&self) -> usize {
        self.sh_max
    }

    /// The optimiser's moments allocated (zero) for every tensor, as its first update would:
    /// the per-splat rows of `params::table`, then the deformation field's tensors.
    pub(crate) fn ensure_adam_state(&mut self) {
        if !self.adam.m.is_empty() {
            return;
        }
        let n = self.gauss.len();
        let mut lens: Vec<usize> = params::table(self.sh_max).iter().map(|s| s.width * n).collect();
        let mut d = self.deform.clone();
        let g = d.zero_grad();
        lens.push(g.planes.len());
        lens.extend(d.mlp.tensors(&g.mlp).iter().map(|t| t.0.len()));
        self.adam.m = lens.iter().map(|&l| vec![0.0; l]).collect();
        self.adam.v = self.adam.m.clone();
    }

    /// The next training view of a shuffled epoch.
    fn next_target(&mut self, n: usize) -> usize {
        if self.order.is_empty() {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut self.rng);
            self.order = order;
        }
        self.order.pop().expect("refilled above")
    }

    /// Renders one view, computes the losses and their gradients, accumulates the density
    /// statistics and takes one optimiser step; returns the loss. Every per-view buffer is
    /// `self.work`'s, taken out for the step and put back.
    fn view_step(&mut self, scene: &Scene, data: &Data, tg: &Target, deformed: bool, dc: &mut DeformCache) -> f64 {
        let mut w = std::mem::take(&mut self.work);
        let loss = self.view_step_with(scene, data, tg, deformed, dc, &mut w);
        self.work = w;
        loss
    }

    fn view_step_with(
        &mut self,
        scene: &Scene,
        data: &Data,
        tg: &Target,
        deformed: bool,
        dc: &mut DeformCache,
        w: &mut StepBuffers,
    ) -> f64 {
        let cfg = &self.cfg;
        let cam = &scene.cameras[tg.cam];
        self.gauss.sh_degree = (self.iter / cfg.steps(cfg.sh_interval)).min(self.sh_max);
        // The splats alive at this frame, deformed, their opacity scaled by their lifespan.
        temporal::active_into(&self.life, tg.frame, &mut w.idx, &mut w.fac);
        // Every splat alive at full opacity (a static model): render the model itself rather
        // than copies of it.
        let all = w.idx.len() == self.gauss.len() && w.fac.iter().all(|&f| f == 1.0);
        if !all {
            self.gauss.gather_into(&w.idx, &mut w.sel);
        }
        let sub = if all { &self.gauss } else { &w.sel };
        if deformed {
            self.deform.apply_into(sub, tg.frame, dc, &mut w.shown);
        } else if !all {
            w.shown.copy_from(sub);
        }
        if !all {
            temporal::fade(&mut w.shown, &w.fac);
        }
        let g_t = if deformed || !all { &w.shown } else { sub };
        let background = match &tg.alpha {
            Some(alpha) => {
                let to: [f32; 3] = [self.rng.gen(), self.rng.gen(), self.rng.gen()];
                uf_io::images::recomposite(&tg.image.data, alpha, cfg.background.map(|v| v as f32), to, &mut w.target);
                to.map(f64::from)
            }
            None => cfg.background,
        };
        let target = if tg.alpha.is_some() { &w.target } else { &tg.image.data };
        let settings = Settings {
            precision: cfg.rasteriser,
            absgrad: cfg.densify_absgrad,
            unclamped: cfg.unclamped_colour,
            ..Settings::new(background)
        };
        render_into(g_t, cam, &settings, &mut w.render);
        let (r, rg) = (&w.render, &mut w.grad);
        let mut loss = photometric_into(&r.rgb, target, cam.width, cam.height, cfg.lambda_dssim, &mut rg.rgb, &mut w.photo);
        let wgt = Schedule::Exponential { final_lr: cfg.depth_weight_final, steps: cfg.iterations }.lr(cfg.depth_weight, self.iter);
        match &tg.depth {
            Some((d, c)) => loss += depth_l1_into(&r.depth_sum, &r.alpha, d, c, wgt / self.extent, &mut rg.depth_sum, &mut rg.alpha),
            None => {
                rg.depth_sum.clear();
                rg.alpha.clear();
            }
        }
        let decay = if cfg.depth_weight > 0.0 { wgt / cfg.depth_weight } else { 1.0 };
        let consistency = if self.iter >= cfg.steps(cfg.normal_from) { cfg.normal_weight } else { 0.0 };
        let prior = tg.normals.as_ref().zip(tg.depth.as_ref()).map(|(n, (_, c))| Prior { normals: n, conf: c });
        let wt = NormalWeights {
            consistency,
            rendered_prior: decay * cfg.normal_prior_weight,
            depth_prior: decay * cfg.depth_normal_prior_weight,
        };
        rg.normal_sum.clear();
        if wt.consistency > 0.0 || (prior.is_some() && wt.rendered_prior + wt.depth_prior > 0.0) {
            let maps = Maps { normal_sum: &r.normal_sum, depth_sum: &r.depth_sum, alpha: &r.alpha, alpha_weight: &r.alpha };
            let view = View { rot: cam.rotation(), rays: &data.rays[tg.cam], w: cam.width, h: cam.height };
            loss += normal_terms_into(&maps, prior, &view, wt, &mut w.normal, &mut w.normal_buf);
            add_into(&mut rg.normal_sum, &w.normal.normal_sum);
            add_into(&mut rg.depth_sum, &w.normal.depth_sum);
            add_into(&mut rg.alpha, &w.normal.alpha);
        }
        rg.distortion.clear();
        if cfg.distortion_weight > 0.0 {
            let npx = r.distortion.len() as f64;
            loss += cfg.distortion_weight * r.distortion.iter().sum::<f64>() / npx;
            rg.distortion.resize(r.distortion.len(), cfg.distortion_weight / npx);
        }
        backward_into(g_t, cam, r, rg, &mut w.dg);
        // Screen-space statistics of the splats as rendered (deformed), by canonical index.
        self.stats.add_view(&w.idx, &w.dg, r, cfg.densify_absgrad);
        temporal::fade_backward(&mut w.dg, &sub.opacity, &w.fac);
        let dgrad = w.dgrad.get_or_insert_with(|| self.deform.zero_grad());
        dgrad.zero();
        if deformed {
            self.deform.backward(sub, &mut w.dg, dc, dgrad);
        }
        self.step(&w.dg, &w.idx, dgrad, &mut w.rows);
        loss
    }

    /// Adam on the splats that took part in this view (`idx`, gradients `dg` in that order;
    /// selective Adam) and on the deformation field (dense; zero gradient in the coarse stage).
    fn step(&mut self, dg: &[ParamGrad], idx: &[usize], dgrad: &DeformGrad, rows: &mut [Vec<f64>; 5]) {
        let table = params::table(self.sh_max);
        let sh_w = table[params::index("sh")].width;
        let [gm, gq, gs, go, gsh] = rows;
        for v in [&mut *gm, &mut *gq, &mut *gs, &mut *go, &mut *gsh] {
            v.clear();
        }
        for p in dg {
            gm.extend_from_slice(&p.mean);
            gq.extend_from_slice(&p.quat);
            gs.extend_from_slice(&p.log_scale);
            go.push(p.opacity);
            // SH DC and the coefficients up to the maximum degree as one row.
            gsh.extend_from_slice(&p.sh.as_flattened()[..sh_w]);
        }
        let g = &mut self.gauss;
        let row = |param, stride, spec: params::ParamSpec, grad| RowTensor {
            param,
            stride,
            offset: 0,
            width: spec.width,
            grad,
            group: spec.lr_group,
            split: None,
        };
        // In `params::NAMES` order, so that the optimiser state follows the table.
        let mut sparse = [
            row(g.mean.as_flattened_mut(), 3, table[0], &gm[..]),
            row(g.quat.as_flattened_mut(), 4, table[1], &gq[..]),
            row(g.log_scale.as_flattened_mut(), 2, table[2], &gs[..]),
            row(g.opacity.as_mut_slice(), 1, table[3], &go[..]),
            RowTensor {
                split: Some((3, params::SH_REST_GROUP)),
                ..row(g.sh.as_flattened_mut().as_flattened_mut(), 48, table[4], &gsh[..])
            },
        ];
        let mut dense: Vec<(&mut [f32], &[f32], usize)> = vec![(self.deform.planes.data.as_mut_slice(), &dgrad.planes, 6)];
        for (p, gr, _) in self.deform.mlp.tensors(&dgrad.mlp) {
            dense.push((p, gr, 7));
        }
        self.adam.update_rows(&mut sparse, idx, &mut dense, 1.0);
        if let Some(cap) = self.cfg.max_opacity_logit {
            idx.iter().for_each(|&i| self.gauss.opacity[i] = self.gauss.opacity[i].min(cap));
        }
    }

    /// One density-control round (`density::densify_and_prune`); the optimiser state and the
    /// lifespans follow the splats, the statistics start again.
    pub fn densify_and_prune(&mut self) {
        let prune_large = self.iter > self.cfg.opacity_reset_every;
        let out = density::densify_and_prune(&self.gauss, &self.stats, &self.cfg, self.extent, prune_large, &mut self.rng);
        density::remap_adam(&mut self.adam, &out.src, &params::table(self.sh_max));
        self.life = out.src.iter().map(|&(i, _)| self.life[i]).collect();
        self.gauss = out.gauss;
        self.stats = Stats::new(self.gauss.len());
        self.rounds.push((self.iter, out.round));
    }

    /// Splats at which the memory guard stopped growth (0 when it never did).
    pub fn capped(&self) -> usize {
        self.rounds.iter().map(|r| r.1.capped).sum()
    }

    /// A checkpoint of another scene is refused (its cameras and frames differ, so its state
    /// would not fit this training); `extent` is this scene's training-camera extent.
    fn check_matches(&self, scene: &Scene, extent: f64, sh_max: usize) -> Result<(), Error> {
        let n = self.gauss.len();
        let sizes_ok =
            self.life.len() == n && self.stats.views.len() == n && self.deform.frames == scene.frames().max(1) && self.sh_max == sh_max;
        let table = params::table(self.sh_max);
        let adam_ok =
            self.adam.m.is_empty() || table.iter().enumerate().all(|(k, s)| self.adam.m.get(k).is_some_and(|m| m.len() == s.width * n));
        if !sizes_ok || !adam_ok || (extent - self.extent).abs() > 1e-9 * extent.max(1.0) {
            return Err(Error::new(scene.root(), "checkpoint was written for another scene (cameras, frames or splat state differ)"));
        }
        Ok(())
    }

    /// Writes the state as a checkpoint of the scene with `Scene::fingerprint` `scene`.
    pub fn save_checkpoint(&self, path: &Path, scene: u32) -> Result<(), Error> {
        uf_io::checkpoint::save(path, uf_io::checkpoint::Kind::Train, scene, self)
    }

    /// Reads a checkpoint of the same scene and configuration.
    pub fn load_checkpoint(path: &Path, cfg: &TrainConfig, scene: u32) -> Result<Trainer, Error> {
        let t: Trainer = uf_io::checkpoint::load(path, uf_io::checkpoint::Kind::Train, scene)?;
        if serde_json::to_string(&t.cfg).ok() != serde_json::to_string(cfg).ok() {
            return Err(Error::new(path, "checkpoint was written with a different training configuration"));
        }
        Ok(t)
    }
}
