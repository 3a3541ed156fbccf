//! A `HexPlane<f32>` (the deformation field's encoding, 4DGaussians) resident on the device:
//! its values, gradient and Adam moments as a [`Tensor`]. The forward runs one invocation per
//! (point, scale), the backward one per point, scattering into the gradient by atomic adds
//! (device order: equal to the CPU's sums to rounding) and writing dL/d(coords).

use super::{AdamStep, FieldKernels, Tensor};
use crate::hexplane::{HexPlane, PLANES};
use std::sync::Arc;

pub struct DeviceHexPlane {
    k: Arc<FieldKernels>,
    scales: usize,
    c: usize,
    /// [points, c, scales, 0] then (offset, w, h, axes) per (scale, plane); `points` is
    /// rewritten per call.
    shape: Vec<u32>,
    pub data: Tensor,
}

impl DeviceHexPlane {
    /// Uploads `hp` (zero gradient and moments).
    pub fn new(k: Arc<FieldKernels>, hp: &HexPlane<f32>) -> Result<DeviceHexPlane, String> {
        let mut shape = vec![0, uf_gpu::word(hp.c)?, uf_gpu::word(hp.res.len())?, 0];
        for o in &hp.offsets {
            for (&(off, w, h), &(a, b)) in o.iter().zip(&PLANES) {
                shape.extend([uf_gpu::word(off)?, uf_gpu::word(w)?, uf_gpu::word(h)?, (a | b << 4) as u32]);
            }
        }
        Ok(DeviceHexPlane { scales: hp.res.len(), c: hp.c, shape, data: Tensor::new(&k.gpu, "hexplane", &hp.data)?, k })
    }

    pub fn n_out(&self) -> usize {
        self.scales * self.c
    }

    fn shape_for(&self, points: usize) -> Result<wgpu::Buffer, String> {
        let mut s = self.shape.clone();
        s[0] = uf_gpu::word(points)?;
        self.k.gpu.upload("hexplane shape", &s)
    }

    /// Features of the `points` coordinates in `coords` (points x 4, in [0, 1]) into `out`
    /// (points x n_out).
    pub fn forward(&self, coords: &wgpu::Buffer, points: usize, out: &wgpu::Buffer) -> Result<(), String> {
        if points == 0 {
            return Ok(());
        }
        let shape = self.shape_for(points)?;
        let groups = uf_gpu::groups(points.saturating_mul(self.scales))?;
        self.k.gpu.dispatch(&self.k.hex_forward, &[&shape, coords, &self.data.value, out], groups);
        Ok(())
    }

    /// Adds dL/d(values) for the output gradient `dout` (points x n_out) into the resident
    /// gradient and writes dL/d(coords) (points x 4) into `dcoords`.
    pub fn backward(&self, coords: &wgpu::Buffer, dout: &wgpu::Buffer, points: usize, dcoords: &wgpu::Buffer) -> Result<(), String> {
        if points == 0 {
            return Ok(());
        }
        let shape = self.shape_for(points)?;
        let d = &self.data;
        self.k.gpu.dispatch(&self.k.hex_backward, &[&shape, coords, &d.value, dout, &d.grad, dcoords], uf_gpu::groups(points)?);
        Ok(())
    }

    /// One Adam step of the values from the accumulated gradient, which it then zeroes.
    pub fn adam(&self, s: AdamStep) -> Result<(), String> {
        self.data.adam(&self.k, s)
    }
}
