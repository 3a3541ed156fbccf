//! Stage 1 with its fields on a GPU (`align --device`, issue 22): every view's encodings and
//! MLP, the confidence logits and all their Adam moments stay resident on the device
//! (`uf_field::gpu`); per step the host reads each chart's field output and confidence back,
//! evaluates the losses (`optimize::batch_loss`, shared with the CPU path) and uploads their
//! gradients. The step follows `State::step` operation for operation (same frame draws, same
//! loss, same Adam groups and schedule), in f32 on the device; the host `State` is brought up
//! to date at checkpoints and at the end, so outputs, checkpoints and resume are the CPU's.
//! The regulariser runs on the device too (`FieldKernels::reg_l2` / `reg_tv`); not yet
//! resident: the losses.

use crate::config::Temporal;
use crate::optimize::{batch_loss, field_of, LossParts, State};
use crate::problem::Problem;
use rand::seq::SliceRandom;
use std::sync::Arc;
use uf_field::gpu::{Activations, AdamStep, DeviceGrid, DeviceMlp, DeviceZGrid, FieldKernels, Tensor};

struct Field {
    grid: DeviceGrid,
    zgrid: DeviceZGrid,
    mlp: DeviceMlp,
}

impl Field {
    /// Every tensor with its Adam group, in `State::step`'s order: grid and depth grid (0),
    /// MLP weights and biases (1), ResField factors (2).
    fn tensors(&self) -> Vec<(&Tensor, usize)> {
        let mut v = vec![(&self.grid.data, 0), (&self.zgrid.data, 0)];
        v.extend(self.mlp.tensors().into_iter().map(|(t, g)| (t, 1 + g)));
        v
    }
}

/// The buffers of one chart of a step's batch.
struct Slot {
    n: usize,
    feat: wgpu::Buffer,
    dfeat: wgpu::Buffer,
    dout: wgpu::Buffer,
    acts: Activations,
}

pub struct DeviceRun {
    k: Arc<FieldKernels>,
    fields: Vec<Field>,
    /// Confidence logits per chart (Adam group 3).
    theta: Vec<Tensor>,
    /// Per view the pixel coordinates, per chart the depth-encoding coordinates.
    uv: Vec<wgpu::Buffer>,
    zq: Vec<wgpu::Buffer>,
    slots: Vec<Slot>,
}

impl DeviceRun {
    /// Uploads `st` (values and, for a resumed state, its Adam moments).
    pub fn new(k: Arc<FieldKernels>, p: &Problem, st: &State) -> Result<DeviceRun, String> {
        if p.cfg.temporal == Temporal::TimeEmbedding {
            return Err("the time-embedding ablation (b) has no device path; run it with --device cpu".into());
        }
        let gpu = k.gpu.clone();
        let fields = st
            .fields
            .iter()
            .map(|f| {
                Ok(Field {
                    grid: DeviceGrid::new(k.clone(), &f.grid)?,
                    zgrid: DeviceZGrid::new(k.clone(), &f.zgrid)?,
                    mlp: DeviceMlp::new(k.clone(), &f.mlp)?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let theta = st.theta.iter().map(|t| Tensor::new(&gpu, "confidence", t)).collect::<Result<Vec<_>, _>>()?;
        let uv = p.uv.iter().map(|u| gpu.upload("uv", u)).collect::<Result<Vec<_>, _>>()?;
        let zq = p.charts.iter().map(|c| gpu.upload("zq", &c.zq)).collect::<Result<Vec<_>, _>>()?;
        let run = DeviceRun { k, fields, theta, uv, zq, slots: Vec::new() };
        if !st.adam.m.is_empty() {
            let all = run.tensors();
            if all.len() != st.adam.m.len() {
                return Err(format!("the state's optimiser holds {} tensors, the device {}", st.adam.m.len(), all.len()));
            }
            for ((t, _), (m, v)) in all.iter().zip(st.adam.m.iter().zip(&st.adam.v)) {
                t.set_moments(&gpu, m, v)?;
            }
        }
        Ok(run)
    }

    fn tensors(&self) -> Vec<(&Tensor, usize)> {
        let mut v: Vec<(&Tensor, usize)> = self.fields.iter().flat_map(|f| f.tensors()).collect();
        v.extend(self.theta.iter().map(|t| (t, 3)));
        v
    }
}

/// Makes `slots[b]` hold buffers for `n` points of `width` features through `mlp`.
fn ensure_slot(slots: &mut Vec<Slot>, gpu: &uf_gpu::Gpu, b: usize, n: usize, width: usize, mlp: &DeviceMlp) -> Result<(), String> {
    {
        if slots.get(b).is_none_or(|s| s.n != n) {
            let s = Slot {
                n,
                feat: gpu.zeros("features", n * width)?,
                dfeat: gpu.zeros("feature gradient", n * width)?,
                dout: gpu.zeros("output gradient", n)?,
                acts: mlp.activations(n)?,
            };
            if b < slots.len() {
                slots[b] = s;
            } else {
                slots.push(s);
            }
        }
        Ok(())
    }
}

impl DeviceRun {
    /// One step of `State::step` on the device; advances `st`'s iteration, random draws and
    /// optimiser step count (its fields are brought up to date by `download`).
    pub fn step(&mut self, st: &mut State, p: &Problem) -> Result<LossParts, String> {
        let cfg = &p.cfg;
        let nv = p.views.len();
        let gpu = self.k.gpu.clone();
        let e = p.extent();
        let mut parts = LossParts::default();
        let all: Vec<usize> = (0..p.frames).collect();
        for _ in 0..cfg.accumulation {
            let frames: Vec<usize> = all.choose_multiple(&mut st.rng, cfg.frames_per_iter.min(p.frames)).copied().collect();
            let nb = frames.len() * nv;
            // Every chart's field forward, then their outputs and confidences in one read-back.
            let mut charts = Vec::with_capacity(nb);
            for b in 0..nb {
                let (f, v) = (frames[b / nv], b % nv);
                let (fi, ff) = field_of(cfg, p.frames, v, f);
                let ci = v * p.frames + f;
                let n = p.charts[ci].zq.len();
                let width = self.fields[fi].grid.n_out();
                ensure_slot(&mut self.slots, &gpu, b, n, width, &self.fields[fi].mlp)?;
                let (fld, s) = (&self.fields[fi], &mut self.slots[b]);
                fld.grid.forward(&self.uv[v], n, &s.feat)?;
                fld.zgrid.forward_add(&self.zq[ci], n, &s.feat)?;
                fld.mlp.forward_with(&s.feat, ff, &mut s.acts)?;
                charts.push((v, ci, n));
            }
            let mut reads: Vec<(&wgpu::Buffer, usize)> = Vec::with_capacity(2 * nb);
            for (b, &(_, ci, n)) in charts.iter().enumerate() {
                reads.push((self.slots[b].acts.output(), n));
                reads.push((&self.theta[ci].value, n));
            }
            let mut back = gpu.read_many::<f32>(&reads)?.into_iter();
            let (mut depths, mut thetas) = (Vec::with_capacity(nb), Vec::with_capacity(nb));
            for &(v, ci, _) in &charts {
                let (out, theta) = (back.next().unwrap_or_default(), back.next().unwrap_or_default());
                let c = &p.charts[ci];
                // D = D0 + E out / |r|, clamped below at 1e-3 (`State::depth`).
                depths.push(
                    c.d0.iter()
                        .zip(&out)
                        .zip(&p.inv_rnorm[v])
                        .map(|((&d0, &o), &ir)| (d0 + e * o as f64 * ir).max(1e-3))
                        .collect::<Vec<f64>>(),
                );
                thetas.push(theta.into_iter().map(|x| x as f64).collect::<Vec<f64>>());
            }
            let (lp, gds, gts) = batch_loss(p, &frames, &depths, &thetas);
            parts.add(&lp);
            for b in 0..nb {
                let (f, v) = (frames[b / nv], b % nv);
                let (fi, _) = field_of(cfg, p.frames, v, f);
                let ci = v * p.frames + f;
                let dout: Vec<f32> = gds[b]
                    .iter()
                    .zip(&p.inv_rnorm[v])
                    .zip(&depths[b])
                    .map(|((&g, &ir), &d)| if d > 1e-3 { (g * e * ir) as f32 } else { 0.0 })
                    .collect();
                let (fld, s) = (&self.fields[fi], &self.slots[b]);
                gpu.queue.write_buffer(&s.dout, 0, bytemuck::cast_slice(&dout));
                fld.mlp.backward_with(&s.acts, &s.feat, &s.dout, Some(&s.dfeat))?;
                fld.grid.backward(&self.uv[v], &s.dfeat, s.n)?;
                fld.zgrid.backward(&self.zq[ci], &s.dfeat, s.n)?;
                let gt: Vec<f32> = gts[b].iter().map(|&g| g as f32).collect();
                self.k.add_host(1.0, &gt, &self.theta[ci].grad)?;
            }
        }
        let inv = 1.0 / cfg.accumulation as f64;
        // L_reg on the device: its gradients into the resident ones, its values (two per field)
        // back as f32 scalars; weighted as `State::step` weights them.
        let acc = cfg.accumulation as f64;
        let reg = self.k.reg_loss(2 * self.fields.len())?;
        for (fi, fld) in self.fields.iter().enumerate() {
            let z = &st.fields[fi].zgrid;
            self.k.reg_l2(&fld.grid.data, cfg.w_enc_l2 * acc, &reg, 2 * fi)?;
            self.k.reg_tv(&fld.zgrid.data, z.n, z.c, cfg.w_depth_tv * acc, &reg, 2 * fi + 1)?;
        }
        parts.reg += reg.values(&self.k)?.iter().map(|&x| x as f64).sum::<f64>();
        // Adam as `Adam::update_rows`: step t, each group's rate at t - 1, gradients x inv.
        let ac = st.adam.cfg.clone().ok_or("the optimiser has no configuration")?;
        st.adam.step += 1;
        let t = st.adam.step;
        for (tensor, group) in self.tensors() {
            let lr = ac.schedule[group].lr(ac.lr[group], t - 1);
            tensor.adam(&self.k, AdamStep { lr, beta1: ac.beta1, beta2: ac.beta2, eps: ac.eps, t, grad_scale: inv })?;
        }
        st.iter += 1;
        Ok(parts.scaled(inv))
    }

    /// Brings `st` up to date: every field's values, the confidences and the Adam moments.
    pub fn download(&self, st: &mut State) -> Result<(), String> {
        let gpu = &self.k.gpu;
        let mut host: Vec<&mut Vec<f32>> = Vec::new();
        for f in st.fields.iter_mut() {
            host.push(&mut f.grid.data);
            host.push(&mut f.zgrid.data);
            host.extend(f.mlp.w.iter_mut());
            host.extend(f.mlp.b.iter_mut());
            for r in f.mlp.res.iter_mut().flatten() {
                host.push(&mut r.c);
                host.push(&mut r.m);
            }
        }
        host.extend(st.theta.iter_mut());
        let dev = self.tensors();
        if host.len() != dev.len() {
            return Err(format!("{} host tensors against {} on the device", host.len(), dev.len()));
        }
        let mut moments = (Vec::new(), Vec::new());
        for (h, (t, _)) in host.into_iter().zip(dev) {
            let [value, m, v] = t.state(gpu)?;
            *h = value;
            moments.0.push(m.into_iter().map(f64::from).collect());
            moments.1.push(v.into_iter().map(f64::from).collect());
        }
        (st.adam.m, st.adam.v) = moments;
        Ok(())
    }

    /// `State::run` on the device: `on_step` after every step (the state's fields are not
    /// current there), `on_checkpoint` every `checkpoint_every` steps with the state brought up
    /// to date, and the state up to date at the end.
    pub fn run(
        &mut self,
        st: &mut State,
        p: &Problem,
        on_step: &mut dyn FnMut(&State, &LossParts),
        on_checkpoint: &mut dyn FnMut(&State),
    ) -> Result<(), String> {
        while st.iter < p.cfg.iterations {
            let lp = self.step(st, p)?;
            if !lp.total().is_finite() {
                return Err(format!("alignment stopped at iteration {}: the loss is not finite", st.iter));
            }
            st.log(&lp, p);
            on_step(st, &lp);
            if p.cfg.checkpoint_every > 0 && st.iter.is_multiple_of(p.cfg.checkpoint_every) && st.iter < p.cfg.iterations {
                self.download(st)?;
                on_checkpoint(st);
            }
        }
        self.download(st)
    }
}
