//! Stage 1's regulariser L_reg (the encoding L2 and the depth grid's total variation,
//! `DepthField::regularise` in uf_align) on resident tensors: the gradient stays on the
//! device and only the loss value, one f32 per term, comes back.

use super::{FieldKernels, Tensor};

/// Loss values summed on the device (L_reg's terms here, L_fit in uf_align): `slots` f32
/// words, bound as binding 3 of the kernels that add into them, read back together by
/// `values`.
pub struct LossSlots {
    buf: wgpu::Buffer,
    slots: usize,
}

impl FieldKernels {
    /// A loss accumulator of `slots` words (all zero).
    pub fn loss_slots(&self, slots: usize) -> Result<LossSlots, String> {
        Ok(LossSlots { buf: self.gpu.zeros("regulariser loss", slots.max(1))?, slots })
    }

    /// w_l2 / n sum v^2 over `t`'s values: gradient into `t.grad`, value into `slot`.
    pub fn reg_l2(&self, t: &Tensor, w_l2: f64, loss: &LossSlots, slot: usize) -> Result<(), String> {
        let w = w_l2 / t.len.max(1) as f64;
        self.reg_dispatch(&self.reg_l2, t, [t.len, 1, 1], w, loss, slot)
    }

    /// w_tv / ((bins - 1) c) sum (v[b + 1] - v[b])^2 over a depth grid of `bins` x `c`.
    pub fn reg_tv(&self, t: &Tensor, bins: usize, c: usize, w_tv: f64, loss: &LossSlots, slot: usize) -> Result<(), String> {
        if bins * c != t.len || bins < 2 || c == 0 {
            return Err(format!("a depth grid of {bins} x {c} does not fit a tensor of {}", t.len));
        }
        let w = w_tv / ((bins - 1) * c) as f64;
        self.reg_dispatch(&self.reg_tv, t, [t.len, c, bins], w, loss, slot)
    }

    fn reg_dispatch(&self, k: &uf_gpu::Kernel, t: &Tensor, shape: [usize; 3], w: f64, loss: &LossSlots, slot: usize) -> Result<(), String> {
        if slot >= loss.slots {
            return Err(format!("loss slot {slot} of {}", loss.slots));
        }
        // `groups` refuses lengths beyond 32 bits; c, bins <= len and slot < slots follow.
        let groups = uf_gpu::groups(t.len)?;
        let words = [shape[0] as u32, shape[1] as u32, shape[2] as u32, (w as f32).to_bits(), slot as u32];
        let q = self.gpu.upload("regulariser sizes", &words)?;
        self.gpu.dispatch(k, &[&q, &t.value, &t.grad, &loss.buf], groups);
        Ok(())
    }
}

impl LossSlots {
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buf
    }

    pub fn slots(&self) -> usize {
        self.slots
    }

    /// The summed values (in the order of the slots), read back.
    pub fn values(&self, k: &FieldKernels) -> Result<Vec<f32>, String> {
        k.gpu.read(&self.buf, self.slots)
    }
}
