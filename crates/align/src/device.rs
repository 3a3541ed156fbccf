//! Stage 1 on a GPU (`align --device`, issue 22): every view's encodings and MLP, the
//! confidence logits and all their Adam moments stay resident on the device
//! (`uf_field::gpu`), and so does every step's work: each chart's depth is formed from its
//! field output on the device, the structure, SSI, order and matching losses run there
//! (`device_losses`), then L_fit with its confidences (`fit.wgsl`), the backward passes, the
//! regulariser (`FieldKernels::reg_l2` / `reg_tv`) and Adam. Only the loss values come back,
//! as a few f32 scalars per step. The step follows `State::step` operation for operation
//! (same frame draws, same losses, same Adam groups and schedule), in f32 on the device; the
//! host `State` is brought up to date at checkpoints and at the end, so outputs, checkpoints
//! and resume are the CPU's.

use crate::config::Temporal;
use crate::device_losses::{ssi_prior, ChartBuffers, DeviceLosses};
use crate::optimize::{field_of, order_terms, struct_weights, LossParts, State};
use crate::problem::Problem;
use rand::seq::SliceRandom;
use std::sync::Arc;
use uf_field::gpu::{Activations, AdamStep, DeviceGrid, DeviceMlp, DeviceZGrid, FieldKernels, LossSlots, Tensor};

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
    /// Its depth, depth gradient and the losses' per-chart buffers.
    chart: ChartBuffers,
}

pub struct DeviceRun {
    k: Arc<FieldKernels>,
    fields: Vec<Field>,
    /// Confidence logits per chart (Adam group 3).
    theta: Vec<Tensor>,
    /// Per view the pixel coordinates, per chart the depth-encoding coordinates.
    uv: Vec<wgpu::Buffer>,
    zq: Vec<wgpu::Buffer>,
    /// Per chart what L_fit reads per pixel: (D0, 1 / |r|, D_ref, w_ref / sum w_ref).
    geo: Vec<wgpu::Buffer>,
    fit: uf_gpu::Kernel,
    losses: DeviceLosses,
    /// Per chart SSI's constants of its prior (`ssi_prior`).
    prior: Vec<[f64; 2]>,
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
        let geo = p
            .charts
            .iter()
            .enumerate()
            .map(|(ci, c)| {
                let w = &c.wfit;
                // `losses::fit`'s normaliser and pixel set: reference depth and weight > 0.
                let wsum: f64 = c.dref.iter().zip(w.iter()).filter(|(&r, _)| r > 0.0).map(|(_, &w)| w).sum();
                let ir = &p.inv_rnorm[ci / p.frames];
                let g: Vec<f32> = (0..c.d0.len())
                    .flat_map(|i| {
                        let k = if wsum > 0.0 && c.dref[i] > 0.0 && w[i] > 0.0 { w[i] / wsum } else { 0.0 };
                        [c.d0[i] as f32, ir[i] as f32, c.dref[i] as f32, k as f32]
                    })
                    .collect();
                gpu.upload("fit geometry", &g)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let fit = gpu.kernel("fit loss", &format!("{}\n{}", include_str!("fit.wgsl"), uf_gpu::workgroup_sum("grad", 3)), "main")?;
        let losses = DeviceLosses::new(gpu.clone(), &p.views, &p.matches)?;
        let prior = p.charts.iter().map(|c| ssi_prior(p.cfg.ssi, &c.d0)).collect();
        let run = DeviceRun { k, fields, theta, uv, zq, geo, fit, losses, prior, slots: Vec::new() };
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

/// Makes `slots[b]` hold buffers for `n` points of `width` features through `mlp` (every
/// view's MLP has the same layer sizes, so a slot serves whichever field its chart uses).
fn ensure_slot(
    slots: &mut Vec<Slot>,
    gpu: &uf_gpu::Gpu,
    losses: &DeviceLosses,
    b: usize,
    n: usize,
    width: usize,
    mlp: &DeviceMlp,
) -> Result<(), String> {
    if slots.get(b).is_none_or(|s| s.n != n) {
        let s = Slot {
            n,
            feat: gpu.zeros("features", n * width)?,
            dfeat: gpu.zeros("feature gradient", n * width)?,
            dout: gpu.zeros("output gradient", n)?,
            acts: mlp.activations(n)?,
            chart: losses.chart(n)?,
        };
        if b < slots.len() {
            slots[b] = s;
        } else {
            slots.push(s);
        }
    }
    Ok(())
}

impl DeviceRun {
    /// The field forward, depth and the losses between pixels and views of one batch (the
    /// charts of `frames`, each with every view), their values into `sums` from slot `base`
    /// and their depth gradients into the slots' charts; returns (view, field, chart) per
    /// batch entry.
    fn batch(&mut self, p: &Problem, frames: &[usize], sums: &LossSlots, base: usize) -> Result<Vec<(usize, usize, usize)>, String> {
        let cfg = &p.cfg;
        let nv = p.views.len();
        let gpu = self.k.gpu.clone();
        let e = p.extent();
        let (sw, terms) = (struct_weights(cfg), order_terms(cfg));
        let nb = frames.len() * nv;
        // `batch_loss_terms`'s weights: per chart 1 / charts, per time 1 / times.
        let (chart_w, frame_w) = (1.0 / nb as f64, 1.0 / frames.len() as f64);
        // Every chart's field forward and depth, then its own losses.
        let mut charts = Vec::with_capacity(nb);
        for b in 0..nb {
            let (f, v) = (frames[b / nv], b % nv);
            let (fi, ff) = field_of(cfg, p.frames, v, f);
            let ci = v * p.frames + f;
            let n = p.charts[ci].zq.len();
            let width = self.fields[fi].grid.n_out();
            ensure_slot(&mut self.slots, &gpu, &self.losses, b, n, width, &self.fields[fi].mlp)?;
            let (fld, s) = (&self.fields[fi], &mut self.slots[b]);
            fld.grid.forward(&self.uv[v], n, &s.feat)?;
            fld.zgrid.forward_add(&self.zq[ci], n, &s.feat)?;
            fld.mlp.forward_with(&s.feat, ff, &mut s.acts)?;
            let (c, geo) = (&s.chart, &self.geo[ci]);
            self.losses.depth(c, s.acts.output(), geo, e)?;
            if cfg.w_struct > 0.0 {
                self.losses.structure(v, c, geo, &sw, cfg.w_struct * chart_w, sums, base)?;
            }
            if cfg.w_ssi > 0.0 {
                self.losses.ssi(cfg.ssi, self.prior[ci], c, geo, cfg.w_ssi * chart_w, sums, base + 1)?;
            }
            charts.push((v, fi, ci));
        }
        // The losses between the views of each time.
        for (t, &f) in frames.iter().enumerate() {
            let cs: Vec<&ChartBuffers> = self.slots[t * nv..(t + 1) * nv].iter().map(|s| &s.chart).collect();
            if cfg.w_order > 0.0 {
                self.losses.order(&p.views, &cs, &terms, cfg.w_order * frame_w, sums, base + 2)?;
            }
            if cfg.w_match > 0.0 {
                self.losses.matching(f, &cs, e, cfg.w_match * frame_w, sums, base + 3)?;
            }
            if cfg.w_consist > 0.0 {
                self.losses.consistency(&p.views, &cs, cfg.consist_band, cfg.w_consist * frame_w, sums, base + 4)?;
            }
        }
        Ok(charts)
    }

    /// One step of `State::step` on the device; advances `st`'s iteration, random draws and
    /// optimiser step count (its fields are brought up to date by `download`).
    pub fn step(&mut self, st: &mut State, p: &Problem) -> Result<LossParts, String> {
        let cfg = &p.cfg;
        let gpu = self.k.gpu.clone();
        let e = p.extent();
        let all: Vec<usize> = (0..p.frames).collect();
        // Loss values summed on the device: L_fit (slot 0), L_reg's two terms per field, then
        // L_struct, SSI, L_order, L_match and L_consist.
        let base = 1 + 2 * self.fields.len();
        let sums = self.k.loss_slots(base + 5)?;
        for _ in 0..cfg.accumulation {
            let frames: Vec<usize> = all.choose_multiple(&mut st.rng, cfg.frames_per_iter.min(p.frames)).copied().collect();
            let charts = self.batch(p, &frames, &sums, base)?;
            // L_fit's chart weight is batch_loss's (1 / charts in the batch).
            let chart_w = 1.0 / charts.len() as f64;
            for (b, &(v, fi, ci)) in charts.iter().enumerate() {
                let (fld, s) = (&self.fields[fi], &self.slots[b]);
                self.losses.to_output(&s.chart, &self.geo[ci], &s.dout, e)?;
                let f32b = |x: f64| (x as f32).to_bits();
                let q = gpu.upload("fit sizes", &[s.n as u32, 0, f32b(e), f32b(cfg.fit_alpha), f32b(chart_w)])?;
                let th = &self.theta[ci];
                gpu.dispatch(
                    &self.fit,
                    &[&q, s.acts.output(), &self.geo[ci], sums.buffer(), &th.value, &th.grad, &s.dout],
                    uf_gpu::groups(s.n)?,
                );
                fld.mlp.backward_with(&s.acts, &s.feat, &s.dout, Some(&s.dfeat))?;
                fld.grid.backward(&self.uv[v], &s.dfeat, s.n)?;
                fld.zgrid.backward(&self.zq[ci], &s.dfeat, s.n)?;
            }
        }
        let inv = 1.0 / cfg.accumulation as f64;
        // L_reg on the device: its gradients into the resident ones, its values (two per field)
        // back as f32 scalars; weighted as `State::step` weights them.
        let acc = cfg.accumulation as f64;
        for (fi, fld) in self.fields.iter().enumerate() {
            let z = &st.fields[fi].zgrid;
            self.k.reg_l2(&fld.grid.data, cfg.w_enc_l2 * acc, &sums, 1 + 2 * fi)?;
            self.k.reg_tv(&fld.zgrid.data, z.n, z.c, cfg.w_depth_tv * acc, &sums, 2 + 2 * fi)?;
        }
        let values: Vec<f64> = sums.values(&self.k)?.into_iter().map(f64::from).collect();
        let parts = LossParts {
            fit: values[0],
            reg: values[1..base].iter().sum(),
            structure: values[base],
            ssi: values[base + 1],
            order: values[base + 2],
            matching: values[base + 3],
            consist: values[base + 4],
        };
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// One batch of a real problem (the tiny synth scene, two times, every loss on, the
    /// depth-gradient term too) through the device and through `batch_loss_terms`: each
    /// loss's value and every chart's depth gradient agree. The CPU forms its depths from the
    /// same field (`State::depth`). The field is perturbed away from its initialisation: there
    /// the depth equals the prior to a few f32 roundings, so the L1 kinks of L_struct's
    /// curvature and depth-gradient terms and of SSI take their sign from rounding, on the
    /// device (f32 depths and prior) differently from the CPU (f64); measured, up to half a
    /// chart's largest gradient entry at the depth-gradient term. Away from the kinks the
    /// field's own f32 rounding (the MLP's and the grid's sums in another order) moves the
    /// depths by ~1e-6 relative, so the bounds are device_losses' widened 10x: 1e-4 in the
    /// values, 2e-4 of each chart's largest gradient entry.
    #[test]
    fn a_batch_of_a_real_problem_agrees_with_the_cpu() {
        let Some(gpu) = uf_gpu::open(uf_gpu::Choice::Gpu).ok().flatten() else {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            return;
        };
        let d = tempfile::tempdir().unwrap();
        let mut sc = uf_synth::SynthConfig::preset("tiny").unwrap();
        sc.seed = 2;
        uf_synth::generate(&sc, d.path(), &|| {}).unwrap();
        let scene = uf_io::Scene::open(d.path()).unwrap();
        for preset in ["fast", "official"] {
            let mut cfg = crate::AlignConfig::preset(preset).unwrap();
            cfg.w_depth_grad = 0.3;
            // L_consist is off in every preset; on here, with a band wide enough to reach
            // the perturbed field's gaps.
            (cfg.w_consist, cfg.consist_band) = (400.0, 0.2);
            let p = Problem::new(&scene, &cfg).unwrap();
            let mut st = State::new(&p);
            let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
            for f in &mut st.fields {
                f.grid.data.iter_mut().for_each(|v| *v = rng.gen_range(-0.2..0.2));
                f.mlp.w.last_mut().unwrap().iter_mut().for_each(|v| *v *= 4.0);
            }
            let frames = [1usize, 3];
            let mut wss: Vec<crate::model::Workspace> = (0..frames.len() * p.views.len()).map(|_| Default::default()).collect();
            let depths: Vec<Vec<f64>> =
                (0..wss.len()).map(|b| st.depth(&p, b % p.views.len(), frames[b / p.views.len()], &mut wss[b])).collect();
            let (lp, gds, _) = crate::optimize::batch_loss_terms(&p, &frames, &depths, None);
            let k = Arc::new(FieldKernels::new(gpu.clone()).unwrap());
            let mut run = DeviceRun::new(k.clone(), &p, &st).unwrap();
            let sums = k.loss_slots(5).unwrap();
            run.batch(&p, &frames, &sums, 0).unwrap();
            let v = sums.values(&k).unwrap();
            for (name, dev, cpu) in [
                ("structure", v[0], lp.structure),
                ("ssi", v[1], lp.ssi),
                ("order", v[2], lp.order),
                ("matching", v[3], lp.matching),
                ("consist", v[4], lp.consist),
            ] {
                assert!(cpu > 0.0 && (dev as f64 - cpu).abs() <= 1e-4 * cpu, "{preset} {name}: device {dev} vs cpu {cpu}");
            }
            for (b, g) in gds.iter().enumerate() {
                let c = &run.slots[b].chart;
                let dev: Vec<f32> = gpu.read(&c.gd, g.len()).unwrap();
                let scale = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                for (i, (&a, &c)) in dev.iter().zip(g).enumerate() {
                    assert!((a as f64 - c).abs() <= 2e-4 * scale, "{preset} chart {b} pixel {i}: device {a} vs cpu {c} (scale {scale})");
                }
            }
        }
    }

    /// `fit.wgsl` against `losses::fit` on random charts. Tolerances: the depth is formed in
    /// f32 (D0 + E out / |r|, a few eps of D), and c, |r| and the products carry a few f32
    /// roundings each, so every gradient term agrees to ~1e-5 of its size scale (the largest
    /// term); the loss is an f32 sum of n terms: a few eps per term (D's rounding inside |r|)
    /// and (6 + n / 64) eps of the sum for the summation, so (16 + n / 64) eps of the terms'
    /// sizes bounds it.
    #[test]
    fn device_fit_agrees_with_the_cpu() {
        let Some(gpu) = uf_gpu::open(uf_gpu::Choice::Gpu).ok().flatten() else {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            return;
        };
        let k = FieldKernels::new(gpu.clone()).unwrap();
        let kernel =
            gpu.kernel("fit loss", &format!("{}\n{}", include_str!("fit.wgsl"), uf_gpu::workgroup_sum("grad", 3)), "main").unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let n = 300;
        let (e, alpha, weight) = (0.8, 0.2, 0.25);
        let d0: Vec<f64> = (0..n).map(|_| rng.gen_range(1.0..4.0)).collect();
        let ir: Vec<f64> = (0..n).map(|_| rng.gen_range(0.7..1.0)).collect();
        let out: Vec<f32> = (0..n).map(|i| if i == 7 { -100.0 } else { rng.gen_range(-0.2..0.2) }).collect();
        let dref: Vec<f64> = (0..n).map(|i| if i % 3 == 0 { 0.0 } else { rng.gen_range(1.0..4.0) }).collect();
        let wref: Vec<f64> = (0..n).map(|i| if i % 5 == 0 { 0.0 } else { rng.gen_range(0.1..1.0) }).collect();
        let theta: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        // The host's depth (State::depth) and fit, dL/dout through the clamp.
        let d: Vec<f64> = (0..n).map(|i| (d0[i] + e * out[i] as f64 * ir[i]).max(1e-3)).collect();
        let th: Vec<f64> = theta.iter().map(|&t| t as f64).collect();
        let (mut gd, mut gt) = (vec![0.0; n], vec![0.0; n]);
        let cpu = crate::losses::fit::fit(&d, &dref, &wref, &th, alpha, weight, &mut gd, &mut gt);
        let gout: Vec<f64> = (0..n).map(|i| if d[i] > 1e-3 { gd[i] * e * ir[i] } else { 0.0 }).collect();
        assert!(gout[7] == 0.0 && gd.iter().any(|&g| g != 0.0));

        let wsum: f64 = (0..n).filter(|&i| dref[i] > 0.0).map(|i| wref[i]).sum();
        let geo: Vec<f32> = (0..n)
            .flat_map(|i| {
                let kk = if dref[i] > 0.0 && wref[i] > 0.0 { wref[i] / wsum } else { 0.0 };
                [d0[i] as f32, ir[i] as f32, dref[i] as f32, kk as f32]
            })
            .collect();
        let f32b = |x: f64| (x as f32).to_bits();
        let q = gpu.upload("q", &[n as u32, 1, f32b(e), f32b(alpha), f32b(weight)]).unwrap();
        let sums = k.loss_slots(2).unwrap();
        let (tv, tg) = (gpu.upload("theta", &theta).unwrap(), gpu.zeros("theta grad", n).unwrap());
        // The output gradient holds the host's other terms; the kernel adds its own.
        let other: Vec<f32> = (0..n).map(|i| 0.01 * i as f32).collect();
        let dout = gpu.upload("dout", &other).unwrap();
        let bo = gpu.upload("out", &out).unwrap();
        let bg = gpu.upload("geo", &geo).unwrap();
        gpu.dispatch(&kernel, &[&q, &bo, &bg, sums.buffer(), &tv, &tg, &dout], uf_gpu::groups(n).unwrap());
        let [dev_gt, dev_dout] = [&tg, &dout].map(|b| gpu.read::<f32>(b, n).unwrap());
        let loss = sums.values(&k).unwrap();
        let eps = f32::EPSILON as f64;
        assert_eq!(loss[0], 0.0, "slot 0 untouched");
        // Each term's size, with the depth's own f32 rounding (eps D) inside |r|.
        let size: f64 = (0..n)
            .map(|i| {
                let c = 1.0 + th[i].exp();
                weight * geo[4 * i + 3] as f64 * (c * ((d[i] - dref[i]).abs() + d[i]) + alpha * c.ln())
            })
            .sum();
        assert!((loss[1] as f64 - cpu).abs() <= (16.0 + n as f64 / 64.0) * eps * size, "loss {} cpu {cpu}", loss[1]);
        let scale = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let (sg, so) = (scale(&gt), scale(&gout));
        for i in 0..n {
            assert!((dev_gt[i] as f64 - gt[i]).abs() <= 1e-5 * sg, "dtheta {i}: {} vs {}", dev_gt[i], gt[i]);
            let want = other[i] as f64 + gout[i];
            assert!((dev_dout[i] as f64 - want).abs() <= 1e-5 * so + 4.0 * eps * want.abs(), "dout {i}: {} vs {want}", dev_dout[i]);
        }
    }
}
