//! One Stage 1 field training step on the device: the view encoding (2-D grid plus depth
//! grid, paper eq. 3), the MLP with ResField residuals per frame, an L2 loss's gradient, the
//! backward into the resident gradients and Adam — what `bench field` times on the CPU, with
//! no host round trip but the step's sizes and constants.

use super::{AdamStep, DeviceGrid, DeviceMlp, DeviceZGrid, FieldKernels};
use crate::grid::{Grid1D, MultiGrid2D};
use crate::mlp::Mlp;
use std::sync::Arc;

/// The points of one frame, on the device: coordinates (n x 2), depths (n), targets (n), and
/// the step's feature buffers.
pub struct FrameBatch {
    pub n: usize,
    pub frame: usize,
    uv: wgpu::Buffer,
    u: wgpu::Buffer,
    target: wgpu::Buffer,
    feat: wgpu::Buffer,
    dfeat: wgpu::Buffer,
    dy: wgpu::Buffer,
}

pub struct DeviceField {
    k: Arc<FieldKernels>,
    pub grid: DeviceGrid,
    pub zgrid: DeviceZGrid,
    pub mlp: DeviceMlp,
    l2: uf_gpu::Kernel,
    step: usize,
}

impl DeviceField {
    pub fn new(k: Arc<FieldKernels>, grid: &MultiGrid2D<f32>, zgrid: &Grid1D<f32>, mlp: &Mlp<f32>) -> Result<DeviceField, String> {
        if zgrid.c != grid.n_out() || mlp.n_in() != grid.n_out() || mlp.n_out() != 1 {
            return Err("field shapes: the depth grid's and the MLP's input width must be the grid's, the MLP's output 1".into());
        }
        let l2 = k.gpu.kernel("l2 gradient", include_str!("l2_grad.wgsl"), "main")?;
        Ok(DeviceField {
            grid: DeviceGrid::new(k.clone(), grid)?,
            zgrid: DeviceZGrid::new(k.clone(), zgrid)?,
            mlp: DeviceMlp::new(k.clone(), mlp)?,
            l2,
            step: 0,
            k,
        })
    }

    /// Uploads one frame's points.
    pub fn batch(&self, frame: usize, uv: &[f32], u: &[f32], target: &[f32]) -> Result<FrameBatch, String> {
        let n = u.len();
        if uv.len() != 2 * n || target.len() != n {
            return Err(format!(
                "batch: {} coordinates, {} depths and {} targets do not describe the same points",
                uv.len(),
                n,
                target.len()
            ));
        }
        let gpu = &self.k.gpu;
        let w = self.grid.n_out();
        Ok(FrameBatch {
            n,
            frame,
            uv: gpu.upload("uv", uv)?,
            u: gpu.upload("u", u)?,
            target: gpu.upload("target", target)?,
            feat: gpu.zeros("features", n * w)?,
            dfeat: gpu.zeros("feature gradient", n * w)?,
            dy: gpu.zeros("dy", n)?,
        })
    }

    /// One step over `batches` (the loss is the mean over all their points): forward, backward
    /// and Adam with `lr_mlp` for the MLP's weights and biases and `lr_encoding` for the
    /// grids and the ResField factors (as `Mlp::tensors` groups them).
    pub fn step(&mut self, batches: &[FrameBatch], lr_mlp: f64, lr_encoding: f64, beta: (f64, f64), eps: f64) -> Result<(), String> {
        self.accumulate(batches)?;
        self.adam(lr_mlp, lr_encoding, beta, eps)
    }

    /// Forward and backward over `batches`: the gradients of the mean L2 loss are added into
    /// the resident gradients.
    pub fn accumulate(&mut self, batches: &[FrameBatch]) -> Result<(), String> {
        let total: usize = batches.iter().map(|b| b.n).sum();
        let scale = (2.0 / total.max(1) as f64) as f32;
        for b in batches {
            self.grid.forward(&b.uv, b.n, &b.feat)?;
            self.zgrid.forward_add(&b.u, b.n, &b.feat)?;
            let y = self.mlp.forward(&b.feat, b.n, b.frame)?;
            let q = self.k.gpu.upload("l2 sizes", &[b.n as u32, scale.to_bits()])?;
            self.k.gpu.dispatch(&self.l2, &[&q, y, &b.target, &b.dy], uf_gpu::groups(b.n)?);
            self.mlp.backward(&b.feat, &b.dy, Some(&b.dfeat))?;
            self.grid.backward(&b.uv, &b.dfeat, b.n)?;
            self.zgrid.backward(&b.u, &b.dfeat, b.n)?;
        }
        Ok(())
    }

    /// One Adam step of every tensor from the accumulated gradients, which it zeroes.
    pub fn adam(&mut self, lr_mlp: f64, lr_encoding: f64, beta: (f64, f64), eps: f64) -> Result<(), String> {
        self.step += 1;
        let s = AdamStep { lr: lr_mlp, beta1: beta.0, beta2: beta.1, eps, t: self.step, grad_scale: 1.0 };
        self.mlp.adam(s, lr_encoding)?;
        self.grid.data.adam(&self.k, AdamStep { lr: lr_encoding, ..s })?;
        self.zgrid.data.adam(&self.k, AdamStep { lr: lr_encoding, ..s })
    }

    /// The MLP's outputs for a batch at the current parameters (read back; for tests).
    pub fn predict(&mut self, b: &FrameBatch) -> Result<Vec<f32>, String> {
        self.grid.forward(&b.uv, b.n, &b.feat)?;
        self.zgrid.forward_add(&b.u, b.n, &b.feat)?;
        let y = self.mlp.forward(&b.feat, b.n, b.frame)?;
        self.k.gpu.read(y, b.n)
    }
}
