//! Stage 2's step resident on a GPU (issue 22): the model, its Adam moments and the density
//! statistics stay on the device across iterations; per step the view is set up, rendered,
//! scored and differentiated there (`uf_splat::fast::gpu::resident`), the photometric loss
//! ((1 - lambda) L1 + lambda D-SSIM, `loss::photometric_into`), the aligned depth's L1 and
//! the normal terms (2DGS consistency, the aligned depth's normal priors) run as WGSL kernels
//! (`losses`, with 2DGS's depth distortion), and Adam updates the packed model in place.
//! Only the pair count (a scalar the pair buffers are sized by) and, every `LOSS_RING` steps,
//! the loss values come back. Density control, opacity resets and checkpoints run on the
//! host between steps: the state comes down (`Session::download`), the CPU code does what it
//! does, and goes back up.
//!
//! What runs here: a model static or deformed by the deformation field (`deform`: the fine
//! stage of a video), with per-splat lifespans (`life*.wgsl`: the per-frame surfels' temporal
//! opacity, selective Adam over the splats of the step's frame), trained on those losses over
//! a fixed or a random background (`recomposite.wgsl`, the colours drawn on the host as the
//! CPU step draws them). A run with the f64 rasteriser stays on the CPU path (`supports`); a
//! device error hands the run back to it from the host's last state (`Runner`).

use crate::config::TrainConfig;
use crate::normals::NormalWeights;
use crate::train::Trainer;
use deform::DeviceDeform;
use losses::Losses;
use std::sync::Arc;
use uf_field::gpu::AdamStep;
use uf_field::Schedule;
use uf_gpu::{bits, groups, word, Gpu, Kernel};
use uf_splat::fast::gpu::resident::{DeviceModel, DeviceRender, DeviceView, Resident, STRIDE};
use uf_splat::params;

mod deform;
mod losses;
#[cfg(test)]
mod tests;

/// Steps whose loss values the device keeps before they are read back together.
pub const LOSS_RING: usize = 10;
/// Words per loss slot: the L1 sum, the SSIM sum, the normal terms, the depth and distortion
/// terms.
pub(crate) const SLOT: usize = 4;

/// Whether the device step computes what a CPU step would: the device's rasteriser is the f32
/// one.
pub fn supports(cfg: &TrainConfig) -> bool {
    cfg.rasteriser == uf_splat::Precision::F32
}

/// What a training target brings to the device: its image (rgb), and with aligned depth the
/// depth, its confidence and its prior normals.
pub struct TargetData<'a> {
    pub image: &'a [f32],
    /// The image's alpha, for random backgrounds.
    pub alpha: Option<&'a [f32]>,
    pub depth: Option<(&'a [f32], &'a [f32])>,
    pub normals: Option<&'a [Option<uf_geom::DVec3>]>,
}

/// A target's aligned depth on the device: depth, confidence, prior normals (4 words per
/// pixel: the normal, 1 where it has one).
struct DepthTarget {
    depth: wgpu::Buffer,
    conf: wgpu::Buffer,
    normals: Option<wgpu::Buffer>,
}

/// A training run's state on the device: the kernels and the training images for the whole
/// run, the model and its optimiser state until the host changes them (`reload`).
pub struct Session {
    res: Arc<Resident>,
    losses: Losses,
    adam: Kernel,
    model: DeviceModel,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    grad: wgpu::Buffer,
    stats: wgpu::Buffer,
    /// The deformation field, from the first deformed step on.
    deform: Option<DeviceDeform>,
    /// Lifespans (2 words per splat), when any splat has one; each step's factors (1 without
    /// lifespans), the faded model the step renders, and the kernels (`life.wgsl`).
    life: Option<wgpu::Buffer>,
    fac: wgpu::Buffer,
    faded: Option<DeviceModel>,
    life_kernels: [Kernel; 3],
    /// Each training target's image (rgb f32), in `Data::targets` order.
    targets: Vec<wgpu::Buffer>,
    /// Each target's aligned depth, when training with it.
    depth: Vec<Option<DepthTarget>>,
    /// Each target's alpha (random backgrounds), and the kernel that recomposites it.
    alphas: Vec<Option<wgpu::Buffer>>,
    recomposite: Kernel,
    /// Camera-space pixel rays (z = 1) per camera index, uploaded at its first step.
    rays: std::collections::HashMap<usize, wgpu::Buffer>,
    slots: wgpu::Buffer,
    /// Steps since the slots were last read back.
    pending: usize,
}

impl Session {
    /// Puts the trainer's model, optimiser state and statistics on the device, with the
    /// training images.
    pub fn start(res: Arc<Resident>, t: &Trainer, data: &[TargetData]) -> Result<Session, String> {
        let gpu = res.raster.gpu.clone();
        let losses = Losses::new(&gpu)?;
        let adam = gpu.kernel("splat adam", include_str!("adam.wgsl"), "main")?;
        let targets = data.iter().map(|d| gpu.upload("target", d.image)).collect::<Result<Vec<_>, _>>()?;
        let depth = data
            .iter()
            .map(|d| {
                let Some((z, c)) = d.depth else { return Ok(None) };
                let normals = d.normals.map(|ns| gpu.upload("prior normals", &losses::prior_words(ns))).transpose()?;
                Ok::<_, String>(Some(DepthTarget {
                    depth: gpu.upload("aligned depth", z)?,
                    conf: gpu.upload("depth confidence", c)?,
                    normals,
                }))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let alphas = data.iter().map(|d| d.alpha.map(|a| gpu.upload("target alpha", a)).transpose()).collect::<Result<Vec<_>, _>>()?;
        let recomposite = gpu.kernel("random background", include_str!("recomposite.wgsl"), "main")?;
        let slots = gpu.zeros("loss slots", LOSS_RING * SLOT)?;
        let placeholder = || gpu.zeros("empty", 1);
        let model = DeviceModel { n: 0, sh_degree: 0, buf: placeholder()? };
        let (m, v, grad, stats) = (placeholder()?, placeholder()?, placeholder()?, placeholder()?);
        let head = include_str!("life.wgsl");
        let kernel = |label: &str, src: &str| gpu.kernel(label, &format!("{head}\n{src}"), "main");
        let life_kernels = [
            kernel("lifespan factors", include_str!("life_factor.wgsl"))?,
            kernel("lifespan fade", include_str!("life_fade.wgsl"))?,
            kernel("lifespan fade backward", include_str!("life_fade_back.wgsl"))?,
        ];
        let mut s = Session {
            res,
            losses,
            adam,
            model,
            m,
            v,
            grad,
            stats,
            deform: None,
            life: None,
            fac: placeholder()?,
            faded: None,
            life_kernels,
            targets,
            depth,
            alphas,
            recomposite,
            rays: Default::default(),
            slots,
            pending: 0,
        };
        s.reload(t)?;
        Ok(s)
    }

    /// Replaces the device's model, moments and statistics by the trainer's (after density
    /// control or an opacity reset on the host).
    pub fn reload(&mut self, t: &Trainer) -> Result<(), String> {
        let gpu = self.res.raster.gpu.clone();
        let n = t.gauss.len();
        self.model = DeviceModel::upload(&gpu, &t.gauss)?;
        self.m = gpu.upload("adam m", &packed_moments(t, 0))?;
        self.v = gpu.upload("adam v", &packed_moments(t, 1))?;
        self.grad = gpu.zeros("splat grads", n * STRIDE)?;
        let st: Vec<f32> = (0..n).flat_map(|i| [t.stats.grad_sum[i], t.stats.views[i], t.stats.max_radius[i]].map(|v| v as f32)).collect();
        self.stats = gpu.upload("density stats", &st)?;
        if t.life.iter().any(|l| l[1] != 0.0) {
            let words: Vec<f32> = t.life.iter().flat_map(|l| l.map(|v| v as f32)).collect();
            self.life = Some(gpu.upload("lifespans", &words)?);
            self.fac = gpu.zeros("lifespan factors", n)?;
            self.faded = Some(DeviceModel { n, sh_degree: 0, buf: gpu.zeros("faded model", n * STRIDE)? });
        } else {
            (self.life, self.faded) = (None, None);
            self.fac = gpu.upload("lifespan factors", &vec![1.0f32; n])?;
        }
        Ok(())
    }

    fn gpu(&self) -> &Gpu {
        &self.res.raster.gpu
    }

    /// Brings the model, the optimiser's moments and the statistics back into `t` (the
    /// optimiser's step count is kept on the host throughout).
    pub fn download(&self, t: &mut Trainer) -> Result<(), String> {
        let g = self.gpu();
        let n = self.model.n;
        let words: Vec<Vec<f32>> =
            g.read_many(&[(&self.model.buf, n * STRIDE), (&self.m, n * STRIDE), (&self.v, n * STRIDE), (&self.stats, 3 * n)])?;
        let sh_degree = t.gauss.sh_degree;
        t.gauss = uf_splat::fast::gpu::resident::unpack(&words[0], sh_degree);
        t.ensure_adam_state();
        let table = params::table(t.sh_max());
        let mut col = 0;
        for (k, spec) in table.iter().enumerate() {
            for (dst, src) in [(&mut t.adam.m[k], &words[1]), (&mut t.adam.v[k], &words[2])] {
                for (i, row) in dst.chunks_exact_mut(spec.width).enumerate() {
                    row.iter_mut().zip(&src[i * STRIDE + col..]).for_each(|(d, &s)| *d = s as f64);
                }
            }
            col += params_width_in_stride(k, spec.width);
        }
        for (i, s) in words[3].chunks_exact(3).enumerate() {
            (t.stats.grad_sum[i], t.stats.views[i], t.stats.max_radius[i]) = (s[0] as f64, s[1] as f64, s[2] as f64);
        }
        match &self.deform {
            Some(d) => d.download(t),
            None => Ok(()),
        }
    }

    /// One training step on target `ti` (camera `cam`): render, loss, backward, Adam. Its loss
    /// stays on the device until `losses` (at most `LOSS_RING` steps later).
    /// `view` is the camera's index and its pixel rays, for the normal terms; `frame` the
    /// target's frame and whether the deformation field deforms the model to it (the fine
    /// stage).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        t: &mut Trainer,
        cfg: &TrainConfig,
        cam: &uf_geom::Camera,
        (ci, rays): (usize, &[uf_geom::DVec3]),
        ti: usize,
        (frame, deformed): (usize, bool),
    ) -> Result<(), String> {
        if self.pending >= LOSS_RING {
            return Err("device loss slots are full: read them back every LOSS_RING steps".into());
        }
        let sh_degree = (t.iter / cfg.steps(cfg.sh_interval)).min(t.sh_max());
        t.gauss.sh_degree = sh_degree;
        self.model.sh_degree = sh_degree;
        if deformed && self.deform.is_none() {
            self.deform = Some(DeviceDeform::start(self.res.raster.gpu.clone(), t)?);
        }
        if let std::collections::hash_map::Entry::Vacant(e) = self.rays.entry(ci) {
            let flat: Vec<f32> = rays.iter().flat_map(|r| r.to_array().map(|x| x as f32)).collect();
            e.insert(self.res.raster.gpu.upload("pixel rays", &flat)?);
        }
        let lp = self.shown_at(frame, deformed)?;
        let shown = self.shown(deformed);
        let v = self.res.view(shown, cam, cfg.densify_absgrad)?;
        let (recomposited, bg) = self.target(t, cfg, ti, v.w * v.h)?;
        let target = recomposited.as_ref().unwrap_or(&self.targets[ti]);
        let r = self.res.forward(&v, bg, cfg.densify_absgrad, cfg.unclamped_colour)?;
        let dmaps = self.image_losses(t, cfg, (cam, ci), ti, (&v, &r), target)?;
        self.res.backward(shown, &v, &r, &dmaps, &self.grad, &self.stats)?;
        let g = self.gpu();
        let n = self.model.n;
        if let Some(lp) = &lp {
            g.dispatch(&self.life_kernels[2], &[lp, &self.fac, &self.model.buf, &self.grad], groups(n)?);
        }
        let field = match (deformed, &self.deform) {
            (true, Some(d)) => {
                d.backward(&self.model, &self.grad)?;
                Some(d)
            }
            _ => None,
        };
        Self::adam(g, &self.adam, &self.model, (&self.grad, &self.m, &self.v, &self.fac), field, t, cfg)?;
        self.pending += 1;
        Ok(())
    }

    /// The model as the step at `frame` renders it: the lifespans' factors at that frame, the
    /// deformation field's output when `deformed`, the faded copy when there are lifespans.
    /// Returns the lifespan kernels' parameters (for the fade's backward) when there are.
    fn shown_at(&mut self, frame: usize, deformed: bool) -> Result<Option<wgpu::Buffer>, String> {
        let gpu = self.res.raster.gpu.clone();
        let n = self.model.n;
        let [factor, fade, _] = &self.life_kernels;
        let lp = match &self.life {
            Some(life) => {
                let lp = gpu.upload("lifespan params", &[word(n)?, bits(frame as f64)])?;
                gpu.dispatch(factor, &[&lp, life, &self.fac], groups(n)?);
                Some(lp)
            }
            None => None,
        };
        let src = match (deformed, self.deform.as_mut()) {
            (true, Some(d)) => d.forward(&self.model, frame)?,
            _ => &self.model,
        };
        if let (Some(f), Some(lp)) = (self.faded.as_mut(), &lp) {
            f.sh_degree = self.model.sh_degree;
            gpu.dispatch(fade, &[lp, &self.fac, &src.buf, &f.buf], groups(n * STRIDE)?);
        }
        Ok(lp)
    }

    /// What `shown_at` left for the view to render.
    fn shown(&self, deformed: bool) -> &DeviceModel {
        match (&self.faded, deformed, &self.deform) {
            (Some(f), _, _) => f,
            (None, true, Some(d)) => d.shown().unwrap_or(&self.model),
            _ => &self.model,
        }
    }

    /// Target `ti` over the step's background: with alpha (random backgrounds) recomposited
    /// on the device onto a colour drawn as the CPU step draws it; else the stored image over
    /// the fixed background (`None`).
    fn target(&self, t: &mut Trainer, cfg: &TrainConfig, ti: usize, np: usize) -> Result<(Option<wgpu::Buffer>, [f64; 3]), String> {
        let Some(alpha) = &self.alphas[ti] else { return Ok((None, cfg.background)) };
        use rand::Rng;
        let g = self.gpu();
        let to: [f32; 3] = [t.rng.gen(), t.rng.gen(), t.rng.gen()];
        let mut words = vec![word(np)?];
        words.extend(cfg.background.iter().map(|&c| bits(c)).chain(to.map(|c| c.to_bits())));
        let p = g.upload("background params", &words)?;
        let out = g.zeros("target on the background", 3 * np)?;
        g.dispatch(&self.recomposite, &[&p, &self.targets[ti], alpha, &out], groups(3 * np)?);
        Ok((Some(out), to.map(f64::from)))
    }

    /// The step's losses on the render's maps, into loss slot `pending`, as
    /// `Trainer::view_step_with` forms them: photometric, the aligned depth's L1 (its weight
    /// decaying exponentially, the normal priors with it), distortion, the normal terms.
    /// Returns the maps' gradient.
    fn image_losses(
        &self,
        t: &Trainer,
        cfg: &TrainConfig,
        (cam, ci): (&uf_geom::Camera, usize),
        ti: usize,
        (v, r): (&DeviceView, &DeviceRender),
        target: &wgpu::Buffer,
    ) -> Result<wgpu::Buffer, String> {
        let g = self.gpu();
        let wh = (v.w, v.h);
        let slot = (&self.slots, word(self.pending)?);
        let dmaps = self.losses.photometric(g, wh, &r.maps, target, cfg.lambda_dssim, slot)?;
        let wgt = Schedule::Exponential { final_lr: cfg.depth_weight_final, steps: cfg.iterations }.lr(cfg.depth_weight, t.iter);
        let depth = self.depth[ti].as_ref();
        if let Some(d) = depth {
            self.losses.depth_l1(g, wh, &r.maps, &dmaps, (&d.depth, &d.conf), wgt / t.extent, slot)?;
        }
        if cfg.distortion_weight > 0.0 {
            self.losses.distortion(g, wh, &r.maps, &dmaps, cfg.distortion_weight, slot)?;
        }
        let decay = if cfg.depth_weight > 0.0 { wgt / cfg.depth_weight } else { 1.0 };
        let consistency = if t.iter >= cfg.steps(cfg.normal_from) { cfg.normal_weight } else { 0.0 };
        let wt = NormalWeights {
            consistency,
            rendered_prior: decay * cfg.normal_prior_weight,
            depth_prior: decay * cfg.depth_normal_prior_weight,
        };
        let prior = depth.and_then(|d| d.normals.as_ref().map(|n| (n, &d.conf)));
        if consistency > 0.0 || (prior.is_some() && wt.rendered_prior + wt.depth_prior > 0.0) {
            let rays = self.rays.get(&ci).ok_or("the camera's pixel rays are not on the device")?;
            self.losses.normal_terms(g, wh, &r.maps, &dmaps, rays, cam.rotation(), wt, prior, slot)?;
        }
        Ok(dmaps)
    }

    /// The losses of the steps since the last read-back (and the slots cleared); `pixels[s]` is
    /// the pixel count of the s-th of those steps' views.
    pub fn losses(&mut self, cfg: &TrainConfig, pixels: &[usize]) -> Result<Vec<f64>, String> {
        let g = self.gpu();
        if self.pending == 0 {
            return Ok(Vec::new());
        }
        let words: Vec<f32> = g.read(&self.slots, LOSS_RING * SLOT)?;
        let lambda = cfg.lambda_dssim;
        let out = (0..self.pending)
            .map(|s| {
                let n3 = 3.0 * pixels[s] as f64;
                let w = &words[s * SLOT..];
                (1.0 - lambda) * w[0] as f64 / n3 + lambda * (1.0 - w[1] as f64 / n3) + w[2] as f64 + w[3] as f64
            })
            .collect();
        g.write(&self.slots, &[0u32; LOSS_RING * SLOT]);
        self.pending = 0;
        Ok(out)
    }

    /// One Adam step over the packed model with the host's step count and schedules, and over
    /// the deformation field when the step deformed the model (`Trainer::step`'s dense
    /// tensors: they get no gradient, so no update, in the coarse stage).
    fn adam(
        g: &Gpu,
        kernel: &Kernel,
        model: &DeviceModel,
        (grad, m, v, fac): (&wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer),
        field: Option<&DeviceDeform>,
        t: &mut Trainer,
        cfg: &TrainConfig,
    ) -> Result<(), String> {
        let cols = 10 + params::table(t.sh_max())[params::index("sh")].width;
        let a = &mut t.adam;
        let acfg = a.cfg.as_ref().ok_or("the optimiser has no configuration")?;
        a.step += 1;
        let step = a.step;
        let lr = |group: usize| acfg.schedule[group].lr(acfg.lr[group], step - 1);
        let tt = step as f64;
        let (bc1, bc2) = (1.0 - acfg.beta1.powf(tt), 1.0 - acfg.beta2.powf(tt));
        let cap = cfg.max_opacity_logit.unwrap_or(f64::MAX);
        let mut words = vec![word(model.n * STRIDE)?, word(cols)?];
        words.extend((0..6).map(|k| bits(lr(k))));
        words.extend([acfg.beta1, acfg.beta2, acfg.eps, bc1, bc2].map(bits));
        words.push(if cap.is_finite() && cap < f32::MAX as f64 { bits(cap) } else { f32::MAX.to_bits() });
        let p = g.upload("adam params", &words)?;
        g.dispatch(kernel, &[&p, grad, m, v, &model.buf, fac], groups(model.n * STRIDE)?);
        if let Some(d) = field {
            let at =
                |group: usize| AdamStep { lr: lr(group), beta1: acfg.beta1, beta2: acfg.beta2, eps: acfg.eps, t: step, grad_scale: 1.0 };
            d.adam(at(6), at(7))?;
        }
        Ok(())
    }
}

/// Columns a table parameter takes in the packed stride: its optimised width, except the SH
/// row, which always spans all 48 (unused ones zero).
fn params_width_in_stride(k: usize, width: usize) -> usize {
    if k == params::index("sh") {
        48
    } else {
        width
    }
}

/// The trainer's Adam moment `which` (0: m, 1: v) in the packed layout (zeros before the
/// first step).
fn packed_moments(t: &Trainer, which: usize) -> Vec<f32> {
    let n = t.gauss.len();
    let mut out = vec![0.0f32; n * STRIDE];
    let src = if which == 0 { &t.adam.m } else { &t.adam.v };
    if src.is_empty() {
        return out;
    }
    let table = params::table(t.sh_max());
    let mut col = 0;
    for (k, spec) in table.iter().enumerate() {
        for (i, row) in src[k].chunks_exact(spec.width).enumerate() {
            out[i * STRIDE + col..i * STRIDE + col + spec.width].iter_mut().zip(row).for_each(|(d, &s)| *d = s as f32);
        }
        col += params_width_in_stride(k, spec.width);
    }
    out
}

/// The device side of a training run (`train`): the resident kernels when the process has a
/// GPU, the session while steps run there, the pixel counts of the steps whose losses are
/// still on the device. A device error is said once and the run goes on on the CPU path from
/// the host's state (the last one brought down: at most 100 steps back).
pub struct Runner {
    resident: Option<Arc<Resident>>,
    /// A device error injected at this iteration (`UNIFUSION_GPU_FAULT_AT`): the tests' way to
    /// take the fallback on a device that does not fail.
    fault_at: Option<usize>,
    session: Option<Session>,
    pending: Vec<usize>,
}

impl Runner {
    /// `fits`: the training images are large enough for the device's SSIM filter (6 pixels).
    pub fn new(fits: bool) -> Runner {
        let resident = uf_splat::fast::gpu::current().filter(|_| fits).and_then(|r| match Resident::new(r) {
            Ok(r) => Some(Arc::new(r)),
            Err(e) => {
                eprintln!("warning: GPU: {e}; Stage 2 steps run on the CPU path");
                None
            }
        });
        let fault_at = std::env::var("UNIFUSION_GPU_FAULT_AT").ok().and_then(|v| v.parse().ok());
        Runner { resident, fault_at, session: None, pending: Vec::new() }
    }

    fn give_up(&mut self, t: &Trainer, e: String) {
        eprintln!("warning: GPU: {e}; training goes on on the CPU path from the state of a step at most 100 before iteration {}", t.iter);
        (self.resident, self.session) = (None, None);
        self.pending.clear();
    }

    /// Takes the step on target `ti` on the device when `can` (`supports`) and a device is
    /// open; returns whether it did. A step it does not take finds the state on the host
    /// (an open session is read back and closed first; a loss read back then that is no
    /// longer finite is the error, and the run stops as on the CPU). `view`: the camera, its
    /// index and its pixel rays; `frame`: the target's frame, and whether the step deforms the
    /// model (the fine stage); `images`: every
    /// target's image, for a session's start.
    pub fn step<'a>(
        &mut self,
        t: &mut Trainer,
        cfg: &TrainConfig,
        can: bool,
        (cam, ci, rays): (&uf_geom::Camera, usize, &[uf_geom::DVec3]),
        ti: usize,
        frame: (usize, bool),
        images: impl FnOnce() -> Vec<TargetData<'a>>,
    ) -> Result<bool, f64> {
        let Some(res) = self.resident.clone() else { return Ok(false) };
        if !can {
            if let Some(mut s) = self.session.take() {
                // Before the host takes over: the pending losses (a non-finite one stops the
                // run at the next check, as on the CPU) and the state.
                let r = s.losses(cfg, &self.pending).and_then(|ls| s.download(t).map(|()| ls));
                self.pending.clear();
                match r {
                    Ok(ls) => {
                        if let Some(&bad) = ls.iter().find(|l| !l.is_finite()) {
                            return Err(bad);
                        }
                    }
                    Err(e) => self.give_up(t, e),
                }
            }
            return Ok(false);
        }
        if self.session.is_none() {
            match Session::start(res, t, &images()) {
                Ok(s) => self.session = Some(s),
                Err(e) => {
                    self.give_up(t, e);
                    return Ok(false);
                }
            }
        }
        if self.fault_at == Some(t.iter) {
            self.give_up(t, "a device error injected by UNIFUSION_GPU_FAULT_AT".into());
            return Ok(false);
        }
        let s = self.session.as_mut().expect("opened above");
        match s.step(t, cfg, cam, (ci, rays), ti, frame) {
            Ok(()) => {
                self.pending.push(cam.width * cam.height);
                t.device_steps += 1;
                Ok(true)
            }
            Err(e) => {
                self.give_up(t, e);
                Ok(false)
            }
        }
    }

    /// After a step (`t.iter` counts it): the losses every 10 steps and at `sync`, and at
    /// `sync` (the host reads or changes the state next) the state; the latest loss read.
    pub fn after_step(&mut self, t: &mut Trainer, cfg: &TrainConfig, sync: bool) -> Option<f64> {
        let s = self.session.as_mut()?;
        if !(t.iter.is_multiple_of(10) || sync) {
            return None;
        }
        let r = s.losses(cfg, &self.pending);
        self.pending.clear();
        let ls = match r {
            Ok(ls) => ls,
            Err(e) => {
                self.give_up(t, e);
                return None;
            }
        };
        let loss = ls.iter().copied().find(|l| !l.is_finite()).or(ls.last().copied());
        if sync && loss.is_none_or(f64::is_finite) {
            if let Err(e) = s.download(t) {
                self.give_up(t, e);
            }
        }
        loss
    }

    /// The host changed the state (density control, an opacity reset): up to the device.
    pub fn reload(&mut self, t: &mut Trainer) {
        if let Some(s) = self.session.as_mut() {
            t.ensure_adam_state();
            if let Err(e) = s.reload(t) {
                self.give_up(t, e);
            }
        }
    }
}
