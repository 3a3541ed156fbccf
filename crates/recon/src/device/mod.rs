//! Stage 2's step resident on a GPU (issue 22): the model, its Adam moments and the density
//! statistics stay on the device across iterations; per step the view is set up, rendered,
//! scored and differentiated there (`uf_splat::fast::gpu::resident`), the photometric loss
//! ((1 - lambda) L1 + lambda D-SSIM, `loss::photometric_into`) and 2DGS normal consistency
//! run as WGSL kernels (`losses`), and Adam updates the packed model in place. Only the pair count (a scalar the pair buffers are
//! sized by) and, every `LOSS_RING` steps, the loss values come back. Density control,
//! opacity resets and checkpoints run on the host between steps: the state comes down
//! (`Session::download`), the CPU code does what it does, and goes back up.
//!
//! What runs here: a static model (one frame, or every splat alive and undeformed) trained
//! on those two losses over a fixed background. Anything else in a step (the deformation
//! stage, depth supervision and its normal priors, distortion, random backgrounds) hands the
//! run back to the CPU path from that step on (`supports`); so does a device error (`Runner`).

use crate::config::TrainConfig;
use crate::train::Trainer;
use losses::Losses;
use std::sync::Arc;
use uf_gpu::{bits, groups, word, Gpu, Kernel};
use uf_splat::fast::gpu::resident::{DeviceModel, Resident, STRIDE};
use uf_splat::params;

mod losses;
#[cfg(test)]
mod tests;

/// Steps whose loss values the device keeps before they are read back together.
pub const LOSS_RING: usize = 10;
/// Words per loss slot: the L1 sum, the SSIM sum, the normal term (one spare).
pub(crate) const SLOT: usize = 4;

/// Whether the device step computes everything a CPU step would: a static model, no depth
/// supervision (nor its normal priors), the fixed background.
pub fn supports(t: &Trainer, cfg: &TrainConfig, deformed: bool, depth: bool, frames: usize) -> bool {
    let static_model = frames == 1 || t.life.iter().all(|l| l[1] == 0.0);
    !deformed
        && !depth
        && static_model
        && cfg.distortion_weight == 0.0
        && !cfg.random_background
        && cfg.rasteriser == uf_splat::Precision::F32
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
    /// Each training target's image (rgb f32), in `Data::targets` order.
    targets: Vec<wgpu::Buffer>,
    /// Camera-space pixel rays (z = 1) per camera index, uploaded at its first normal term.
    rays: std::collections::HashMap<usize, wgpu::Buffer>,
    slots: wgpu::Buffer,
    /// Steps since the slots were last read back.
    pending: usize,
}

impl Session {
    /// Puts the trainer's model, optimiser state and statistics on the device, with the
    /// training images.
    pub fn start(res: Arc<Resident>, t: &Trainer, images: &[&[f32]]) -> Result<Session, String> {
        let gpu = res.raster.gpu.clone();
        let losses = Losses::new(&gpu)?;
        let adam = gpu.kernel("splat adam", include_str!("adam.wgsl"), "main")?;
        let targets = images.iter().map(|im| gpu.upload("target", im)).collect::<Result<Vec<_>, _>>()?;
        let slots = gpu.zeros("loss slots", LOSS_RING * SLOT)?;
        let placeholder = || gpu.zeros("empty", 1);
        let model = DeviceModel { n: 0, sh_degree: 0, buf: placeholder()? };
        let (m, v, grad, stats) = (placeholder()?, placeholder()?, placeholder()?, placeholder()?);
        let mut s = Session { res, losses, adam, model, m, v, grad, stats, targets, rays: Default::default(), slots, pending: 0 };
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
        Ok(())
    }

    /// One training step on target `ti` (camera `cam`): render, loss, backward, Adam. Its loss
    /// stays on the device until `losses` (at most `LOSS_RING` steps later).
    /// `view` is the camera's index and its pixel rays, for the normal term.
    pub fn step(
        &mut self,
        t: &mut Trainer,
        cfg: &TrainConfig,
        cam: &uf_geom::Camera,
        view: (usize, &[uf_geom::DVec3]),
        ti: usize,
    ) -> Result<(), String> {
        if self.pending >= LOSS_RING {
            return Err("device loss slots are full: read them back every LOSS_RING steps".into());
        }
        let sh_degree = (t.iter / cfg.steps(cfg.sh_interval)).min(t.sh_max());
        t.gauss.sh_degree = sh_degree;
        self.model.sh_degree = sh_degree;
        let v = self.res.view(&self.model, cam, cfg.densify_absgrad)?;
        let r = self.res.forward(&v, cfg.background, cfg.densify_absgrad, cfg.unclamped_colour)?;
        let g = self.res.raster.gpu.clone();
        let slot = word(self.pending)?;
        let dmaps = self.losses.photometric(&g, (v.w, v.h), &r.maps, &self.targets[ti], cfg.lambda_dssim, (&self.slots, slot))?;
        let consistency = if t.iter >= cfg.steps(cfg.normal_from) { cfg.normal_weight } else { 0.0 };
        if consistency > 0.0 {
            let (ci, rays) = view;
            let rb = match self.rays.entry(ci) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => {
                    let flat: Vec<f32> = rays.iter().flat_map(|r| r.to_array().map(|x| x as f32)).collect();
                    e.insert(g.upload("pixel rays", &flat)?)
                }
            };
            self.losses.normal_consistency(&g, (v.w, v.h), &r.maps, &dmaps, rb, cam.rotation(), consistency, (&self.slots, slot))?;
        }
        self.res.backward(&self.model, &v, &r, &dmaps, &self.grad, &self.stats)?;
        self.adam(t, cfg)?;
        self.pending += 1;
        Ok(())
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
                (1.0 - lambda) * w[0] as f64 / n3 + lambda * (1.0 - w[1] as f64 / n3) + w[2] as f64
            })
            .collect();
        g.write(&self.slots, &[0u32; LOSS_RING * SLOT]);
        self.pending = 0;
        Ok(out)
    }

    /// One Adam step over the packed model with the host's step count and schedules.
    fn adam(&self, t: &mut Trainer, cfg: &TrainConfig) -> Result<(), String> {
        let g = self.gpu();
        let cols = 10 + params::table(t.sh_max())[params::index("sh")].width;
        let a = &mut t.adam;
        let acfg = a.cfg.as_ref().ok_or("the optimiser has no configuration")?;
        a.step += 1;
        let step = a.step;
        let lr = |group: usize| acfg.schedule[group].lr(acfg.lr[group], step - 1);
        let tt = step as f64;
        let (bc1, bc2) = (1.0 - acfg.beta1.powf(tt), 1.0 - acfg.beta2.powf(tt));
        let cap = cfg.max_opacity_logit.unwrap_or(f64::MAX);
        let mut words = vec![word(self.model.n * STRIDE)?, word(cols)?];
        words.extend((0..6).map(|k| bits(lr(k))));
        words.extend([acfg.beta1, acfg.beta2, acfg.eps, bc1, bc2].map(bits));
        words.push(if cap.is_finite() && cap < f32::MAX as f64 { bits(cap) } else { f32::MAX.to_bits() });
        let p = g.upload("adam params", &words)?;
        g.dispatch(&self.adam, &[&p, &self.grad, &self.m, &self.v, &self.model.buf], groups(self.model.n * STRIDE)?);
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
        Runner { resident, session: None, pending: Vec::new() }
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
    /// index and its pixel rays; `images`: every target's image, for a session's start.
    pub fn step<'a>(
        &mut self,
        t: &mut Trainer,
        cfg: &TrainConfig,
        can: bool,
        (cam, ci, rays): (&uf_geom::Camera, usize, &[uf_geom::DVec3]),
        ti: usize,
        images: impl FnOnce() -> Vec<&'a [f32]>,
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
        let s = self.session.as_mut().expect("opened above");
        match s.step(t, cfg, cam, (ci, rays), ti) {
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
