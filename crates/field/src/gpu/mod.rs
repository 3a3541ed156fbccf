//! Stage 1's feature grids and their Adam step on a GPU (issue 22), in WGSL: a
//! [`DeviceGrid`] keeps a `MultiGrid2D`'s values, gradient and Adam moments in device buffers
//! across iterations; forward reads query coordinates from a device buffer and writes the
//! features into one, backward adds into the resident gradient, and the Adam step updates the
//! values and zeroes the gradient on the device. Only scalars cross to the host per step;
//! `values` reads the grid back (checkpoints, tests). The arithmetic is `grid.rs`'s and
//! `adam.rs`'s in f32 (the CPU keeps Adam's moments in f64), and the gradient's sums are
//! device-ordered, so results agree with the CPU to rounding, not to the bit.

use crate::grid::MultiGrid2D;
use std::sync::Arc;
use uf_gpu::{Gpu, Kernel};

/// Invocations per workgroup of every kernel here (`@workgroup_size(64)`).
const GROUP: usize = 64;

/// The compiled grid and Adam kernels of one device.
pub struct FieldKernels {
    pub gpu: Arc<Gpu>,
    forward: Kernel,
    backward: Kernel,
    adam: Kernel,
}

impl FieldKernels {
    pub fn new(gpu: Arc<Gpu>) -> Result<FieldKernels, String> {
        let common = include_str!("grid.wgsl");
        let forward = gpu.kernel("grid forward", &format!("{common}\n{}", include_str!("grid_forward.wgsl")), "main")?;
        let backward = gpu.kernel("grid backward", &format!("{common}\n{}", include_str!("grid_backward.wgsl")), "main")?;
        let adam = gpu.kernel("adam", include_str!("adam.wgsl"), "main")?;
        Ok(FieldKernels { gpu, forward, backward, adam })
    }
}

/// One Adam step's constants (`AdamConfig` at one step).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// The step number t >= 1 (bias corrections 1 - beta^t).
    pub t: usize,
    pub grad_scale: f64,
}

/// A `MultiGrid2D<f32>` resident on a device, with its gradient and Adam moments.
pub struct DeviceGrid {
    k: Arc<FieldKernels>,
    levels: usize,
    c: usize,
    len: usize,
    /// [levels, c, points, 0] then (w, h, offset, 0) per level; `points` is rewritten per call.
    shape: Vec<u32>,
    pub data: wgpu::Buffer,
    pub grad: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
}

impl DeviceGrid {
    /// Uploads `grid` (zero gradient and moments).
    pub fn new(k: Arc<FieldKernels>, grid: &MultiGrid2D<f32>) -> Result<DeviceGrid, String> {
        let mut shape = vec![grid.levels.len() as u32, grid.c as u32, 0, 0];
        for l in &grid.levels {
            shape.extend([l.w as u32, l.h as u32, l.offset as u32, 0]);
        }
        let gpu = &k.gpu;
        let len = grid.data.len();
        if len > u32::MAX as usize {
            return Err(format!("grid of {len} values is beyond the device kernels' 32-bit indices"));
        }
        Ok(DeviceGrid {
            levels: grid.levels.len(),
            c: grid.c,
            len,
            data: gpu.upload("grid", &grid.data)?,
            grad: gpu.zeros("grid gradient", len)?,
            m: gpu.zeros("grid m", len)?,
            v: gpu.zeros("grid v", len)?,
            shape,
            k,
        })
    }

    pub fn n_out(&self) -> usize {
        self.levels * self.c
    }

    fn shape_for(&self, points: usize) -> Result<(wgpu::Buffer, u32), String> {
        let items = points.checked_mul(self.levels).filter(|&n| n <= u32::MAX as usize - GROUP);
        let items = items.ok_or_else(|| format!("{points} points x {} levels are beyond 32-bit indices", self.levels))?;
        let mut s = self.shape.clone();
        s[2] = points as u32;
        Ok((self.k.gpu.upload("grid shape", &s)?, items.div_ceil(GROUP) as u32))
    }

    /// Features of the `points` coordinates in `uv` (points x 2, in [0, 1]) into `out`
    /// (points x n_out), on the device.
    pub fn forward(&self, uv: &wgpu::Buffer, points: usize, out: &wgpu::Buffer) -> Result<(), String> {
        let (shape, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.forward, &[&shape, &self.data, uv, out], groups);
        Ok(())
    }

    /// Adds dL/d(values) for the output gradient `dout` (points x n_out) into the resident
    /// gradient.
    pub fn backward(&self, uv: &wgpu::Buffer, dout: &wgpu::Buffer, points: usize) -> Result<(), String> {
        let (shape, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.backward, &[&shape, uv, dout, &self.grad], groups);
        Ok(())
    }

    /// One Adam step of the values from the accumulated gradient, which it then zeroes.
    pub fn adam(&self, s: AdamStep) -> Result<(), String> {
        let t = s.t.max(1) as f64;
        let f = |v: f64| (v as f32).to_bits();
        let kv: [u32; 8] = [
            f(s.lr),
            f(s.beta1),
            f(s.beta2),
            f(s.eps),
            f(1.0 - s.beta1.powf(t)),
            f(1.0 - s.beta2.powf(t)),
            f(s.grad_scale),
            self.len as u32,
        ];
        let kb = self.k.gpu.upload("adam constants", &kv)?;
        self.k.gpu.dispatch(&self.k.adam, &[&kb, &self.grad, &self.m, &self.v, &self.data], self.len.div_ceil(GROUP) as u32);
        Ok(())
    }

    /// The grid's values, read back.
    pub fn values(&self) -> Result<Vec<f32>, String> {
        self.k.gpu.read(&self.data, self.len)
    }

    /// The accumulated gradient, read back.
    pub fn gradient(&self) -> Result<Vec<f32>, String> {
        self.k.gpu.read(&self.grad, self.len)
    }
}
