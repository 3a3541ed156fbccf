//! The deformation field (`deformation.rs`: HexPlane + MLP head) resident on the device for
//! the fine stage's steps. Per step: each splat's centre in the field's box (`deform_coords`),
//! the planes' features (`uf_field::gpu::DeviceHexPlane`), the head (`DeviceMlp`), the deltas
//! added into a deformed copy of the packed model (`deform_apply`) that the view renders;
//! backward: the deformed splats' mean / quaternion / log-scale gradients into the head
//! (`deform_gather`), through the MLP and the planes, and the planes' coordinate gradient
//! back into the canonical centres (`deform_chain`). Adam steps the planes at group 6's rate
//! and the MLP at group 7's, as `Trainer::step` does.

use crate::deformation::{Deformation, DOUT};
use crate::train::Trainer;
use std::sync::Arc;
use uf_field::gpu::{Activations, AdamStep, DeviceHexPlane, DeviceMlp, FieldKernels};
use uf_gpu::{bits, groups, word, Gpu, Kernel};
use uf_splat::fast::gpu::resident::{DeviceModel, STRIDE};
use uf_splat::params;

/// What a step's forward leaves for its backward, sized for `n` splats.
struct Buffers {
    n: usize,
    /// This step's `deform_params.wgsl` words.
    params: wgpu::Buffer,
    coords: wgpu::Buffer,
    feat: wgpu::Buffer,
    act: Activations,
    dout: wgpu::Buffer,
    dfeat: wgpu::Buffer,
    dcoords: wgpu::Buffer,
    shown: DeviceModel,
}

pub struct DeviceDeform {
    gpu: Arc<Gpu>,
    planes: DeviceHexPlane,
    mlp: DeviceMlp,
    coords: Kernel,
    apply: Kernel,
    gather: Kernel,
    chain: Kernel,
    lo: [f64; 3],
    span: [f64; 3],
    frames: usize,
    bufs: Option<Buffers>,
}

impl DeviceDeform {
    /// Uploads the trainer's field and, when it has them, the field's Adam moments.
    pub fn start(gpu: Arc<Gpu>, t: &Trainer) -> Result<DeviceDeform, String> {
        let base = params::table(t.sh_max()).len();
        let moments = (!t.adam.m.is_empty()).then(|| (&t.adam.m[base..], &t.adam.v[base..]));
        DeviceDeform::new(gpu, &t.deform, moments)
    }

    /// Uploads `d` and, when given, its tensors' Adam moments (m, v) in `Trainer::step`'s
    /// order: the planes, then the MLP's tensors.
    pub fn new(gpu: Arc<Gpu>, d: &Deformation, moments: Option<(&[Vec<f64>], &[Vec<f64>])>) -> Result<DeviceDeform, String> {
        let fk = Arc::new(FieldKernels::new(gpu.clone())?);
        let planes = DeviceHexPlane::new(fk.clone(), &d.planes)?;
        let mlp = DeviceMlp::new(fk.clone(), &d.mlp)?;
        let head = include_str!("deform_params.wgsl");
        let kernel = |label: &str, src: &str| gpu.kernel(label, &format!("{head}\n{src}"), "main");
        let s = DeviceDeform {
            coords: kernel("deformation input", include_str!("deform_coords.wgsl"))?,
            apply: kernel("deformation apply", include_str!("deform_apply.wgsl"))?,
            gather: kernel("deformation output gradient", include_str!("deform_gather.wgsl"))?,
            chain: kernel("deformation input gradient", include_str!("deform_chain.wgsl"))?,
            lo: d.lo,
            span: std::array::from_fn(|k| d.hi[k] - d.lo[k]),
            frames: d.frames,
            planes,
            mlp,
            gpu,
            bufs: None,
        };
        if let Some((m, v)) = moments {
            for (j, (tensor, _)) in std::iter::once((&s.planes.data, 6)).chain(s.mlp.tensors()).enumerate() {
                tensor.set_moments(&s.gpu, &m[j], &v[j])?;
            }
        }
        Ok(s)
    }

    /// The model deformed to `frame` (a buffer of this field's, valid until the next call).
    pub fn forward(&mut self, model: &DeviceModel, frame: usize) -> Result<&DeviceModel, String> {
        let (g, n) = (&*self.gpu, model.n);
        if self.bufs.as_ref().is_none_or(|b| b.n != n) {
            let no = self.planes.n_out();
            self.bufs = Some(Buffers {
                n,
                params: g.zeros("deformation params", 11)?,
                coords: g.zeros("deformation input", 4 * n)?,
                feat: g.zeros("plane features", n * no)?,
                act: self.mlp.activations(n)?,
                dout: g.zeros("head gradient", n * DOUT)?,
                dfeat: g.zeros("feature gradient", n * no)?,
                dcoords: g.zeros("input gradient", 4 * n)?,
                shown: DeviceModel { n, sh_degree: 0, buf: g.zeros("deformed model", n * STRIDE)? },
            });
        }
        let b = self.bufs.as_mut().expect("sized above");
        let t = if self.frames > 1 { frame as f64 / (self.frames - 1) as f64 } else { 0.0 };
        let mut p = vec![word(n)?, 0, 0, 0];
        p.extend(self.lo.iter().chain(&self.span).chain([&t]).map(|&v| bits(v)));
        // A buffer per step: a write would wait for the steps still recorded to be submitted.
        b.params = g.upload("deformation params", &p)?;
        b.shown.sh_degree = model.sh_degree;
        if n == 0 {
            return Ok(&b.shown);
        }
        g.dispatch(&self.coords, &[&b.params, &model.buf, &b.coords], groups(n)?);
        self.planes.forward(&b.coords, n, &b.feat)?;
        let delta = self.mlp.forward_with(&b.feat, 0, &mut b.act)?;
        g.dispatch(&self.apply, &[&b.params, &model.buf, delta, &b.shown.buf], groups(n * STRIDE)?);
        Ok(&b.shown)
    }

    /// The backward of the last `forward`: `pgrad` holds the deformed splats' gradients (the
    /// packed layout) and leaves with the canonical ones; the field's gradients accumulate.
    pub fn backward(&self, model: &DeviceModel, pgrad: &wgpu::Buffer) -> Result<(), String> {
        let b = self.bufs.as_ref().ok_or("deformation backward before its forward")?;
        let (g, n) = (&*self.gpu, b.n);
        if n == 0 {
            return Ok(());
        }
        g.dispatch(&self.gather, &[&b.params, pgrad, &b.dout], groups(n * DOUT)?);
        self.mlp.backward_with(&b.act, &b.feat, &b.dout, Some(&b.dfeat))?;
        self.planes.backward(&b.coords, &b.dfeat, n, &b.dcoords)?;
        g.dispatch(&self.chain, &[&b.params, &model.buf, &b.dcoords, pgrad], groups(n * 3)?);
        Ok(())
    }

    /// Adam on the planes (`planes`: group 6's step) and the MLP (`mlp`: group 7's).
    pub fn adam(&self, planes: AdamStep, mlp: AdamStep) -> Result<(), String> {
        self.planes.adam(planes)?;
        self.mlp.adam(mlp, mlp.lr)
    }

    /// The field's accumulated gradients in `Trainer::step`'s order (tests).
    #[cfg(test)]
    pub fn gradients(&self) -> Result<Vec<Vec<f32>>, String> {
        let planes = self.gpu.read(&self.planes.data.grad, self.planes.data.len)?;
        let mlp = self.mlp.tensors().into_iter().map(|(x, _)| self.gpu.read(&x.grad, x.len));
        std::iter::once(Ok(planes)).chain(mlp).collect()
    }

    /// The deformed model of the last `forward`.
    pub fn shown(&self) -> Option<&DeviceModel> {
        self.bufs.as_ref().map(|b| &b.shown)
    }

    /// The field's values and Adam moments into the trainer.
    pub fn download(&self, t: &mut Trainer) -> Result<(), String> {
        t.ensure_adam_state();
        let base = params::table(t.sh_max()).len();
        let (d, m, v) = self.read(&t.deform)?;
        t.deform = d;
        for (j, (m, v)) in m.into_iter().zip(v).enumerate() {
            (t.adam.m[base + j], t.adam.v[base + j]) = (m, v);
        }
        Ok(())
    }

    /// The field as on the device (`like`'s shapes), and its tensors' Adam moments in
    /// `Trainer::step`'s order.
    #[allow(clippy::type_complexity)]
    pub fn read(&self, like: &Deformation) -> Result<(Deformation, Vec<Vec<f64>>, Vec<Vec<f64>>), String> {
        let states = std::iter::once(&self.planes.data)
            .chain(self.mlp.tensors().into_iter().map(|(x, _)| x))
            .map(|x| x.state(&self.gpu))
            .collect::<Result<Vec<_>, _>>()?;
        let g = like.zero_grad();
        let mut d = like.clone();
        let (mut ms, mut vs) = (Vec::new(), Vec::new());
        let host = std::iter::once(d.planes.data.as_mut_slice()).chain(d.mlp.tensors(&g.mlp).into_iter().map(|x| x.0));
        for (j, (dst, [value, m, v])) in host.zip(states).enumerate() {
            if dst.len() != value.len() {
                return Err(format!("device deformation tensor {j} holds {} values, the host's {}", value.len(), dst.len()));
            }
            dst.copy_from_slice(&value);
            ms.push(m.iter().map(|&x| x as f64).collect());
            vs.push(v.iter().map(|&x| x as f64).collect());
        }
        Ok((d, ms, vs))
    }
}
