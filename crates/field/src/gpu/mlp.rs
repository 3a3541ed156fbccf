//! An `Mlp<f32>` resident on the device: per layer its weights, biases and ResField factors as
//! [`Tensor`]s (value, gradient, Adam moments), the frame's effective weights, and the
//! activations of the last forward (kept for the backward, as `MlpCache` does).

use super::{AdamStep, FieldKernels, Tensor};
use crate::mlp::Mlp;
use std::sync::Arc;

struct Layer {
    fi: usize,
    fo: usize,
    w: Tensor,
    b: Tensor,
    /// ResField (rank, c: frames x rank, m: rank x fo x fi).
    res: Option<(usize, Tensor, Tensor)>,
    /// Effective weights at the last forward's frame.
    wt: wgpu::Buffer,
    /// This backward's weight gradient (before the ResField chain rule).
    dwt: wgpu::Buffer,
}

/// What a forward keeps for its backward (`MlpCache`): the points, the frame, and per layer
/// its output (post-ReLU below the last); and two n x max-width buffers the backward's
/// deltas alternate between. One per batch of points in flight.
pub struct Activations {
    n: usize,
    frame: usize,
    acts: Vec<wgpu::Buffer>,
    delta: [wgpu::Buffer; 2],
}

impl Activations {
    /// The last forward's output (n x out).
    pub fn output(&self) -> &wgpu::Buffer {
        &self.acts[self.acts.len() - 1]
    }
}

pub struct DeviceMlp {
    k: Arc<FieldKernels>,
    dims: Vec<usize>,
    layers: Vec<Layer>,
    /// The activations of `forward` (callers with several batches in flight keep their own).
    own: Option<Activations>,
}

impl DeviceMlp {
    /// Uploads `mlp` (zero gradients and moments).
    pub fn new(k: Arc<FieldKernels>, mlp: &Mlp<f32>) -> Result<DeviceMlp, String> {
        let gpu = &k.gpu;
        let mut layers = Vec::new();
        for l in 0..mlp.w.len() {
            let (fi, fo) = (mlp.dims[l], mlp.dims[l + 1]);
            let res = match &mlp.res[l] {
                Some(r) => Some((r.rank, Tensor::new(gpu, "resfield c", &r.c)?, Tensor::new(gpu, "resfield m", &r.m)?)),
                None => None,
            };
            layers.push(Layer {
                fi,
                fo,
                w: Tensor::new(gpu, "mlp w", &mlp.w[l])?,
                b: Tensor::new(gpu, "mlp b", &mlp.b[l])?,
                res,
                wt: gpu.zeros("mlp effective w", fi * fo)?,
                dwt: gpu.zeros("mlp dw", fi * fo)?,
            });
        }
        Ok(DeviceMlp { dims: mlp.dims.clone(), layers, own: None, k })
    }

    /// Buffers for a forward of `n` points.
    pub fn activations(&self, n: usize) -> Result<Activations, String> {
        let gpu = &self.k.gpu;
        let acts = self.dims[1..].iter().map(|&d| gpu.zeros("mlp activations", n * d)).collect::<Result<_, _>>()?;
        let maxw = *self.dims.iter().max().unwrap_or(&1);
        Ok(Activations { n, frame: 0, acts, delta: [gpu.zeros("mlp delta", n * maxw)?, gpu.zeros("mlp delta", n * maxw)?] })
    }

    /// Forward of `n` points (`x`: n x in on the device) at `frame`; the output (n x out) stays
    /// on the device until the next forward.
    pub fn forward(&mut self, x: &wgpu::Buffer, n: usize, frame: usize) -> Result<&wgpu::Buffer, String> {
        let mut a = match self.own.take() {
            Some(a) if a.n == n => a,
            _ => self.activations(n)?,
        };
        self.forward_with(x, frame, &mut a)?;
        Ok(&self.own.insert(a).acts[self.layers.len() - 1])
    }

    /// Backward of the last `forward` (see `backward_with`).
    pub fn backward(&mut self, x: &wgpu::Buffer, dy: &wgpu::Buffer, dx: Option<&wgpu::Buffer>) -> Result<(), String> {
        let a = self.own.take().ok_or("backward before any forward")?;
        let r = self.backward_with(&a, x, dy, dx);
        self.own = Some(a);
        r
    }

    /// The frame's effective weights into every layer's `wt`.
    fn effective(&self, frame: usize) -> Result<(), String> {
        let (k, gpu) = (&self.k, &self.k.gpu);
        for ly in &self.layers {
            let sz = ly.fi * ly.fo;
            match &ly.res {
                Some((rank, c, m)) => {
                    if frame >= c.len / rank {
                        return Err(format!("frame {frame} out of the ResField's {} frames", c.len / rank));
                    }
                    let q = k.sizes(&[sz, *rank, frame])?;
                    gpu.dispatch(&k.effective, &[&q, &ly.w.value, &c.value, &m.value, &ly.wt], uf_gpu::groups(sz)?);
                }
                None => {
                    let q = k.sizes(&[sz, 0, 0])?;
                    gpu.dispatch(&k.effective, &[&q, &ly.w.value, &ly.w.value, &ly.w.value, &ly.wt], uf_gpu::groups(sz)?);
                }
            }
        }
        Ok(())
    }

    /// Forward of the `a.n` points in `x` (n x in) at `frame` into `a`; returns the output
    /// buffer (n x out, inside `a`).
    pub fn forward_with<'a>(&self, x: &wgpu::Buffer, frame: usize, a: &'a mut Activations) -> Result<&'a wgpu::Buffer, String> {
        let (k, gpu, n) = (&self.k, &self.k.gpu, a.n);
        a.frame = frame;
        self.effective(frame)?;
        let nl = self.layers.len();
        for (l, ly) in self.layers.iter().enumerate() {
            let q = k.sizes(&[n, ly.fi, ly.fo, (l + 1 < nl) as usize])?;
            let inp = if l == 0 { x } else { &a.acts[l - 1] };
            gpu.dispatch(&k.dense, &[&q, inp, &ly.wt, &ly.b.value, &a.acts[l]], uf_gpu::groups(n * ly.fo)?);
        }
        Ok(&a.acts[nl - 1])
    }

    /// Backward of the forward that filled `a` (`x` its input, `dy` dL/d(output), n x out):
    /// adds into the resident gradients; writes dL/dx into `dx` (n x in) when given.
    pub fn backward_with(&self, a: &Activations, x: &wgpu::Buffer, dy: &wgpu::Buffer, dx: Option<&wgpu::Buffer>) -> Result<(), String> {
        let (k, n) = (&self.k, a.n);
        let gpu = &k.gpu;
        let nl = self.layers.len();
        // Another batch's forward may have left another frame's weights.
        self.effective(a.frame)?;
        for l in (0..nl).rev() {
            let ly = &self.layers[l];
            // The delta of layer l: dy for the last, else the buffer the layer above wrote.
            let d = if l + 1 == nl { dy } else { &a.delta[(nl - 2 - l) % 2] };
            let inp = if l == 0 { x } else { &a.acts[l - 1] };
            let q = k.sizes(&[n, ly.fi, ly.fo])?;
            gpu.dispatch(&k.weight_grad, &[&q, d, inp, &ly.dwt, &ly.w.grad, &ly.b.grad], uf_gpu::groups(ly.fo * (ly.fi + 1))?);
            if let Some((rank, c, m)) = &ly.res {
                let sz = ly.fi * ly.fo;
                let q = k.sizes(&[sz, *rank, a.frame])?;
                gpu.dispatch(&k.res_grad, &[&q, &ly.dwt, &c.value, &m.value, &c.grad, &m.grad], uf_gpu::groups(sz + rank)?);
            }
            let out = match (l, dx) {
                (0, None) => break,
                (0, Some(dx)) => dx,
                _ => &a.delta[(nl - 1 - l) % 2],
            };
            // Below the first layer the input is a ReLU output: the gradient passes where it
            // was positive.
            let q = k.sizes(&[n, ly.fi, ly.fo, (l > 0) as usize])?;
            gpu.dispatch(&k.input_grad, &[&q, d, &ly.wt, inp, out], uf_gpu::groups(n * ly.fi)?);
        }
        Ok(())
    }

    /// One Adam step of every tensor (the learning rate per tensor: weights and biases at
    /// `s.lr`, ResField factors at `res_lr`), zeroing the gradients.
    pub fn adam(&self, s: AdamStep, res_lr: f64) -> Result<(), String> {
        for ly in &self.layers {
            ly.w.adam(&self.k, s)?;
            ly.b.adam(&self.k, s)?;
            if let Some((_, c, m)) = &ly.res {
                c.adam(&self.k, AdamStep { lr: res_lr, ..s })?;
                m.adam(&self.k, AdamStep { lr: res_lr, ..s })?;
            }
        }
        Ok(())
    }

    /// The parameter tensors in `Mlp::tensors`' order (w per layer, b per layer, then c, m per
    /// layer with a residual), with its group tags (0 weights and biases, 1 ResField).
    pub fn tensors(&self) -> Vec<(&Tensor, usize)> {
        let mut out: Vec<(&Tensor, usize)> = self.layers.iter().map(|l| (&l.w, 0)).collect();
        out.extend(self.layers.iter().map(|l| (&l.b, 0)));
        for l in &self.layers {
            if let Some((_, c, m)) = &l.res {
                out.extend([(c, 1), (m, 1)]);
            }
        }
        out
    }

    /// The parameters and gradients read back, in `Mlp`'s shapes: (w, b, c, m) per layer
    /// (c and m empty without a residual).
    pub fn read(&self, grads: bool) -> Result<[Vec<Vec<f32>>; 4], String> {
        let gpu = &self.k.gpu;
        let get = |t: &Tensor| gpu.read(if grads { &t.grad } else { &t.value }, t.len);
        let mut out: [Vec<Vec<f32>>; 4] = Default::default();
        for ly in &self.layers {
            out[0].push(get(&ly.w)?);
            out[1].push(get(&ly.b)?);
            let (c, m) = match &ly.res {
                Some((_, c, m)) => (get(c)?, get(m)?),
                None => (Vec::new(), Vec::new()),
            };
            out[2].push(c);
            out[3].push(m);
        }
        Ok(out)
    }
}
