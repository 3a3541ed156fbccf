//! Stage 1's field operations on a GPU (issue 22), in WGSL, with their data resident on the
//! device across iterations: a [`DeviceGrid`] (a `MultiGrid2D`) and a [`DeviceMlp`] (an `Mlp`
//! with ResField residuals) keep values, gradients and Adam moments in device buffers as
//! [`Tensor`]s; forward reads its inputs from device buffers and writes its outputs into one,
//! backward adds into the resident gradients, and the Adam step updates the values and zeroes
//! the gradients on the device. Only sizes and scalars cross to the host per step; `values` /
//! `read` copy back (checkpoints, tests). The arithmetic is `grid.rs`'s, `mlp.rs`'s and
//! `adam.rs`'s in f32 (the CPU keeps Adam's moments in f64). The MLP's sums run in point order
//! (one invocation per weight); the grid's gradient is scattered by atomic adds in device
//! order, so it agrees with the CPU to rounding, not to the bit. `uf_align::device` runs Stage 1
//! with them; the regulariser's terms are here too (`regularise`).

use crate::grid::{Grid1D, MultiGrid2D};
use std::sync::Arc;
use uf_gpu::{Gpu, Kernel};

mod mlp;
pub use mlp::{Activations, DeviceMlp};

mod step;
pub use step::DeviceField;

mod regularise;
pub use regularise::LossSlots;

mod hexplane;
pub use hexplane::DeviceHexPlane;

/// The compiled grid, MLP and Adam kernels of one device.
pub struct FieldKernels {
    pub gpu: Arc<Gpu>,
    forward: Kernel,
    backward: Kernel,
    zforward: Kernel,
    zbackward: Kernel,
    adam: Kernel,
    effective: Kernel,
    dense: Kernel,
    input_grad: Kernel,
    weight_grad: Kernel,
    res_grad: Kernel,
    reg_l2: Kernel,
    reg_tv: Kernel,
    hex_forward: Kernel,
    hex_backward: Kernel,
}

impl FieldKernels {
    pub fn new(gpu: Arc<Gpu>) -> Result<FieldKernels, String> {
        let common = include_str!("grid.wgsl");
        let forward = gpu.kernel("grid forward", &format!("{common}\n{}", include_str!("grid_forward.wgsl")), "main")?;
        let atomic = uf_gpu::cas_add("grad", 3);
        let backward = gpu.kernel("grid backward", &format!("{common}\n{atomic}\n{}", include_str!("grid_backward.wgsl")), "main")?;
        let tap = include_str!("linear_tap.wgsl");
        let z = format!("{tap}\n{}", include_str!("zgrid.wgsl"));
        let zforward = gpu.kernel("depth grid forward", &format!("{z}\n{}", include_str!("zgrid_forward.wgsl")), "main")?;
        let zbackward = gpu.kernel("depth grid backward", &format!("{z}\n{atomic}\n{}", include_str!("zgrid_backward.wgsl")), "main")?;
        let adam = gpu.kernel("adam", include_str!("adam.wgsl"), "main")?;
        let effective = gpu.kernel("mlp effective weights", include_str!("mlp_effective.wgsl"), "effective")?;
        let dense = gpu.kernel("mlp dense", include_str!("mlp_dense.wgsl"), "main")?;
        let input_grad = gpu.kernel("mlp input gradient", include_str!("mlp_input_grad.wgsl"), "main")?;
        let weight_grad = gpu.kernel("mlp weight gradient", include_str!("mlp_weight_grad.wgsl"), "main")?;
        let res_grad = gpu.kernel("mlp resfield gradient", include_str!("mlp_res_grad.wgsl"), "main")?;
        let reg = format!("{}\n{}", include_str!("regularise.wgsl"), uf_gpu::workgroup_sum("grad", 3));
        let reg_l2 = gpu.kernel("regulariser l2", &reg, "l2")?;
        let reg_tv = gpu.kernel("regulariser tv", &reg, "tv")?;
        let hex = format!("{tap}\n{}", include_str!("hexplane.wgsl"));
        let hex_forward = gpu.kernel("hexplane forward", &format!("{hex}\n{}", include_str!("hexplane_forward.wgsl")), "main")?;
        let hex_backward = gpu.kernel(
            "hexplane backward",
            &format!("{hex}\n{}\n{}", uf_gpu::cas_add("grad", 4), include_str!("hexplane_backward.wgsl")),
            "main",
        )?;
        Ok(FieldKernels {
            gpu,
            forward,
            backward,
            zforward,
            zbackward,
            adam,
            effective,
            dense,
            input_grad,
            weight_grad,
            res_grad,
            reg_l2,
            reg_tv,
            hex_forward,
            hex_backward,
        })
    }

    /// A small buffer of sizes for one dispatch.
    fn sizes(&self, q: &[usize]) -> Result<wgpu::Buffer, String> {
        let q: Vec<u32> =
            q.iter().map(|&v| u32::try_from(v).map_err(|_| format!("size {v} is beyond 32 bits"))).collect::<Result<_, _>>()?;
        self.gpu.upload("sizes", &q)
    }
}

/// A parameter tensor on the device with its gradient accumulator and Adam moments.
pub struct Tensor {
    pub value: wgpu::Buffer,
    pub grad: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    pub len: usize,
}

impl Tensor {
    pub fn new(gpu: &Gpu, label: &str, value: &[f32]) -> Result<Tensor, String> {
        let len = value.len();
        if len > u32::MAX as usize {
            return Err(format!("{label} of {len} values is beyond the device kernels' 32-bit indices"));
        }
        Ok(Tensor {
            value: gpu.upload(label, value)?,
            grad: gpu.zeros(label, len)?,
            m: gpu.zeros(label, len)?,
            v: gpu.zeros(label, len)?,
            len,
        })
    }

    /// Value and Adam moments, read back (checkpoints).
    pub fn state(&self, gpu: &Gpu) -> Result<[Vec<f32>; 3], String> {
        Ok([gpu.read(&self.value, self.len)?, gpu.read(&self.m, self.len)?, gpu.read(&self.v, self.len)?])
    }

    /// Sets the Adam moments (a resumed run's), as f32.
    pub fn set_moments(&self, gpu: &Gpu, m: &[f64], v: &[f64]) -> Result<(), String> {
        if m.len() != self.len || v.len() != self.len {
            return Err(format!("moments of {} / {} values for a tensor of {}", m.len(), v.len(), self.len));
        }
        let f = |x: &[f64]| x.iter().map(|&a| a as f32).collect::<Vec<f32>>();
        gpu.write(&self.m, &f(m));
        gpu.write(&self.v, &f(v));
        Ok(())
    }

    /// One Adam step of the values from the accumulated gradient, which it then zeroes.
    pub fn adam(&self, k: &FieldKernels, s: AdamStep) -> Result<(), String> {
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
        let kb = k.gpu.upload("adam constants", &kv)?;
        k.gpu.dispatch(&k.adam, &[&kb, &self.grad, &self.m, &self.v, &self.value], uf_gpu::groups(self.len)?);
        Ok(())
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
    pub data: Tensor,
}

impl DeviceGrid {
    /// Uploads `grid` (zero gradient and moments).
    pub fn new(k: Arc<FieldKernels>, grid: &MultiGrid2D<f32>) -> Result<DeviceGrid, String> {
        let mut shape = vec![grid.levels.len() as u32, grid.c as u32, 0, 0];
        for l in &grid.levels {
            shape.extend([l.w as u32, l.h as u32, l.offset as u32, 0]);
        }
        Ok(DeviceGrid {
            levels: grid.levels.len(),
            c: grid.c,
            len: grid.data.len(),
            data: Tensor::new(&k.gpu, "grid", &grid.data)?,
            shape,
            k,
        })
    }

    pub fn n_out(&self) -> usize {
        self.levels * self.c
    }

    fn shape_for(&self, points: usize) -> Result<(wgpu::Buffer, u32), String> {
        let groups = uf_gpu::groups(points.saturating_mul(self.levels))?;
        let mut s = self.shape.clone();
        s[2] = points as u32;
        Ok((self.k.gpu.upload("grid shape", &s)?, groups))
    }

    /// Features of the `points` coordinates in `uv` (points x 2, in [0, 1]) into `out`
    /// (points x n_out), on the device.
    pub fn forward(&self, uv: &wgpu::Buffer, points: usize, out: &wgpu::Buffer) -> Result<(), String> {
        let (shape, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.forward, &[&shape, uv, &self.data.value, out], groups);
        Ok(())
    }

    /// Adds dL/d(values) for the output gradient `dout` (points x n_out) into the resident
    /// gradient.
    pub fn backward(&self, uv: &wgpu::Buffer, dout: &wgpu::Buffer, points: usize) -> Result<(), String> {
        let (shape, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.backward, &[&shape, uv, dout, &self.data.grad], groups);
        Ok(())
    }

    /// One Adam step of the values from the accumulated gradient, which it then zeroes.
    pub fn adam(&self, s: AdamStep) -> Result<(), String> {
        self.data.adam(&self.k, s)
    }

    /// The grid's values, read back.
    pub fn values(&self) -> Result<Vec<f32>, String> {
        self.k.gpu.read(&self.data.value, self.len)
    }

    /// The accumulated gradient, read back.
    pub fn gradient(&self) -> Result<Vec<f32>, String> {
        self.k.gpu.read(&self.data.grad, self.len)
    }
}

/// A `Grid1D<f32>` (the depth grid of the view encoding, paper eq. 3) resident on a device.
pub struct DeviceZGrid {
    k: Arc<FieldKernels>,
    n: usize,
    c: usize,
    pub data: Tensor,
}

impl DeviceZGrid {
    pub fn new(k: Arc<FieldKernels>, g: &Grid1D<f32>) -> Result<DeviceZGrid, String> {
        Ok(DeviceZGrid { n: g.n, c: g.c, data: Tensor::new(&k.gpu, "depth grid", &g.data)?, k })
    }

    fn shape_for(&self, points: usize) -> Result<(wgpu::Buffer, u32), String> {
        Ok((self.k.sizes(&[self.n, self.c, points])?, uf_gpu::groups(points)?))
    }

    /// Adds the features at `u` (points values in [0, 1]) into `out` (points x c).
    pub fn forward_add(&self, u: &wgpu::Buffer, points: usize, out: &wgpu::Buffer) -> Result<(), String> {
        let (q, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.zforward, &[&q, u, &self.data.value, out], groups);
        Ok(())
    }

    /// Adds dL/d(values) for `dout` (points x c) into the resident gradient.
    pub fn backward(&self, u: &wgpu::Buffer, dout: &wgpu::Buffer, points: usize) -> Result<(), String> {
        let (q, groups) = self.shape_for(points)?;
        self.k.gpu.dispatch(&self.k.zbackward, &[&q, u, dout, &self.data.grad], groups);
        Ok(())
    }
}
