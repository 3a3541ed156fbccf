//! DPT head of Depth Anything V2 (official `DPTHead`, `FeatureFusionBlock`, `ResidualConvUnit`
//! with batch norm off, bilinear align-corners upsampling).

use super::Dav2Config;
use crate::interp;
use candle_core::{Module, Result, Tensor};
use candle_nn::{conv2d, conv2d_no_bias, conv_transpose2d, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, VarBuilder};

fn conv3(i: usize, o: usize, vb: VarBuilder) -> Result<Conv2d> {
    conv2d(i, o, 3, Conv2dConfig { padding: 1, ..Default::default() }, vb)
}

/// Bilinear (align_corners=True) resize of a (1, C, H, W) tensor as `Ry · X · Rxᵀ`.
fn resize(x: &Tensor, oh: usize, ow: usize) -> Result<Tensor> {
    let (_, c, h, w) = x.dims4()?;
    if (h, w) == (oh, ow) {
        return Ok(x.clone());
    }
    let dev = x.device();
    let ry = Tensor::from_vec(interp::bilinear_align_corners(h, oh), (oh, h), dev)?;
    let rxt = Tensor::from_vec(interp::bilinear_align_corners(w, ow), (ow, w), dev)?.t()?.contiguous()?;
    let y = ry.broadcast_matmul(&x.reshape((c, h, w))?)?.broadcast_matmul(&rxt)?;
    y.reshape((1, c, oh, ow))
}

struct Rcu {
    conv1: Conv2d,
    conv2: Conv2d,
}

impl Rcu {
    fn new(f: usize, vb: VarBuilder) -> Result<Rcu> {
        Ok(Rcu { conv1: conv3(f, f, vb.pp("conv1"))?, conv2: conv3(f, f, vb.pp("conv2"))? })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv2.forward(&self.conv1.forward(&x.relu()?)?.relu()?)?;
        y + x
    }
}

struct Fusion {
    rcu1: Rcu,
    rcu2: Rcu,
    out_conv: Conv2d,
}

impl Fusion {
    fn new(f: usize, vb: VarBuilder) -> Result<Fusion> {
        Ok(Fusion {
            rcu1: Rcu::new(f, vb.pp("resConfUnit1"))?,
            rcu2: Rcu::new(f, vb.pp("resConfUnit2"))?,
            out_conv: conv2d(f, f, 1, Default::default(), vb.pp("out_conv"))?,
        })
    }
    /// `size` None means the official default `scale_factor=2`.
    fn forward(&self, x: &Tensor, skip: Option<&Tensor>, size: Option<(usize, usize)>) -> Result<Tensor> {
        let mut out = x.clone();
        if let Some(s) = skip {
            out = (out + self.rcu1.forward(s)?)?;
        }
        let out = self.rcu2.forward(&out)?;
        let (_, _, h, w) = out.dims4()?;
        let (oh, ow) = size.unwrap_or((2 * h, 2 * w));
        self.out_conv.forward(&resize(&out, oh, ow)?)
    }
}

enum Resize {
    Up(ConvTranspose2d),
    Same,
    Down(Conv2d),
}

pub struct DptHead {
    projects: Vec<Conv2d>,
    resize: Vec<Resize>,
    layer_rn: Vec<Conv2d>,
    /// refinenet1..4.
    refine: Vec<Fusion>,
    out1: Conv2d,
    out2a: Conv2d,
    out2b: Conv2d,
    patch: usize,
}

impl DptHead {
    pub fn new(cfg: &Dav2Config, vb: VarBuilder) -> Result<DptHead> {
        let (f, oc, c) = (cfg.features, cfg.out_channels, cfg.embed_dim);
        let projects = (0..4).map(|i| conv2d(c, oc[i], 1, Default::default(), vb.pp(format!("projects.{i}")))).collect::<Result<_>>()?;
        let up = |i: usize, k: usize| -> Result<Resize> {
            let cfg = ConvTranspose2dConfig { stride: k, ..Default::default() };
            Ok(Resize::Up(conv_transpose2d(oc[i], oc[i], k, cfg, vb.pp(format!("resize_layers.{i}")))?))
        };
        let down = conv2d(oc[3], oc[3], 3, Conv2dConfig { stride: 2, padding: 1, ..Default::default() }, vb.pp("resize_layers.3"))?;
        let resize = vec![up(0, 4)?, up(1, 2)?, Resize::Same, Resize::Down(down)];
        let s = vb.pp("scratch");
        let layer_rn = (0..4)
            .map(|i| conv2d_no_bias(oc[i], f, 3, Conv2dConfig { padding: 1, ..Default::default() }, s.pp(format!("layer{}_rn", i + 1))))
            .collect::<Result<_>>()?;
        let refine = (1..=4).map(|i| Fusion::new(f, s.pp(format!("refinenet{i}")))).collect::<Result<_>>()?;
        Ok(DptHead {
            projects,
            resize,
            layer_rn,
            refine,
            out1: conv3(f, f / 2, s.pp("output_conv1"))?,
            out2a: conv3(f / 2, 32, s.pp("output_conv2.0"))?,
            out2b: conv2d(32, 1, 1, Default::default(), s.pp("output_conv2.2"))?,
            patch: cfg.patch,
        })
    }

    /// Token features (1, ph*pw, C) x 4 -> disparity (ph*14, pw*14), ReLU'd as the official model.
    pub fn forward(&self, feats: &[Tensor], ph: usize, pw: usize) -> Result<Tensor> {
        let mut rn = Vec::with_capacity(4);
        for (i, x) in feats.iter().enumerate() {
            let c = x.dim(2)?;
            let x = x.transpose(1, 2)?.reshape((1, c, ph, pw))?;
            let x = self.projects[i].forward(&x)?;
            let x = match &self.resize[i] {
                Resize::Up(t) => t.forward(&x)?,
                Resize::Same => x,
                Resize::Down(d) => d.forward(&x)?,
            };
            rn.push(self.layer_rn[i].forward(&x)?);
        }
        let hw = |t: &Tensor| -> Result<(usize, usize)> { Ok((t.dim(2)?, t.dim(3)?)) };
        let p4 = self.refine[3].forward(&rn[3], None, Some(hw(&rn[2])?))?;
        let p3 = self.refine[2].forward(&p4, Some(&rn[2]), Some(hw(&rn[1])?))?;
        let p2 = self.refine[1].forward(&p3, Some(&rn[1]), Some(hw(&rn[0])?))?;
        let p1 = self.refine[0].forward(&p2, Some(&rn[0]), None)?;
        let out = self.out1.forward(&p1)?;
        let out = resize(&out, ph * self.patch, pw * self.patch)?;
        let out = self.out2b.forward(&self.out2a.forward(&out)?.relu()?)?.relu()?;
        out.squeeze(0)?.squeeze(0)
    }
}
