//! DINOv2 ViT encoder (official `dinov2.py` with `init_values=1.0`, LayerNorm eps 1e-6, exact
//! GELU, bicubic position-embedding interpolation with the 0.1 offset).

use super::Dav2Config;
use crate::interp;
use candle_core::{IndexOp, Module, Result, Tensor};
use candle_nn::{conv2d, layer_norm, linear, Conv2d, Conv2dConfig, LayerNorm, LayerNormConfig, Linear, VarBuilder};

struct Block {
    norm1: LayerNorm,
    qkv: Linear,
    proj: Linear,
    ls1: Tensor,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    ls2: Tensor,
    heads: usize,
}

fn ln(dim: usize, vb: VarBuilder) -> Result<LayerNorm> {
    layer_norm(dim, LayerNormConfig { eps: 1e-6, ..Default::default() }, vb)
}

impl Block {
    fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Block> {
        Ok(Block {
            norm1: ln(dim, vb.pp("norm1"))?,
            qkv: linear(dim, 3 * dim, vb.pp("attn.qkv"))?,
            proj: linear(dim, dim, vb.pp("attn.proj"))?,
            ls1: vb.get(dim, "ls1.gamma")?,
            norm2: ln(dim, vb.pp("norm2"))?,
            fc1: linear(dim, 4 * dim, vb.pp("mlp.fc1"))?,
            fc2: linear(4 * dim, dim, vb.pp("mlp.fc2"))?,
            ls2: vb.get(dim, "ls2.gamma")?,
            heads,
        })
    }

    fn attention(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, c) = x.dims3()?;
        let hd = c / self.heads;
        let qkv = self.qkv.forward(x)?.reshape((b, n, 3, self.heads, hd))?.permute((2, 0, 3, 1, 4))?;
        let q = (qkv.i(0)?.contiguous()? * (hd as f64).powf(-0.5))?;
        let k = qkv.i(1)?.contiguous()?;
        let v = qkv.i(2)?.contiguous()?;
        let a = candle_nn::ops::softmax_last_dim(&q.matmul(&k.t()?)?)?;
        let o = a.matmul(&v)?.transpose(1, 2)?.reshape((b, n, c))?;
        self.proj.forward(&o)
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = (x + self.attention(&self.norm1.forward(x)?)?.broadcast_mul(&self.ls1)?)?;
        let m = self.fc2.forward(&self.fc1.forward(&self.norm2.forward(&x)?)?.gelu_erf()?)?;
        x + m.broadcast_mul(&self.ls2)?
    }
}

pub struct Vit {
    patch_embed: Conv2d,
    cls_token: Tensor,
    /// (1 + s*s, C) with s the trained grid side.
    pos_embed: Vec<f32>,
    grid: usize,
    blocks: Vec<Block>,
    norm: LayerNorm,
    dim: usize,
}

impl Vit {
    pub fn new(cfg: &Dav2Config, vb: VarBuilder) -> Result<Vit> {
        let dim = cfg.embed_dim;
        let patch_embed = conv2d(3, dim, cfg.patch, Conv2dConfig { stride: cfg.patch, ..Default::default() }, vb.pp("patch_embed.proj"))?;
        let cls_token = vb.get((1, 1, dim), "cls_token")?;
        let pos = vb.get_unchecked("pos_embed")?;
        let n = pos.dim(1)? - 1;
        let grid = (n as f64).sqrt().round() as usize;
        if grid * grid != n || pos.dims() != [1, n + 1, dim] {
            candle_core::bail!("pos_embed has shape {:?}: expected (1, 1 + s*s, {dim})", pos.dims());
        }
        let pos_embed = pos.flatten_all()?.to_vec1::<f32>()?;
        let blocks = (0..cfg.depth).map(|i| Block::new(dim, cfg.num_heads, vb.pp(format!("blocks.{i}")))).collect::<Result<_>>()?;
        Ok(Vit { patch_embed, cls_token, pos_embed, grid, blocks, norm: ln(dim, vb.pp("norm"))?, dim })
    }

    /// Position embeddings for a (ph, pw) patch grid: official `interpolate_pos_encoding`
    /// (bicubic, scale factor (p + 0.1) / s, skipped for the trained square grid).
    fn positions(&self, ph: usize, pw: usize, dev: &candle_core::Device) -> Result<Tensor> {
        let (s, c) = (self.grid, self.dim);
        if ph * pw == s * s && ph == pw {
            return Tensor::from_slice(&self.pos_embed, (1, 1 + s * s, c), dev);
        }
        let (oh, ry) = interp::torch_bicubic_scale(s, (ph as f64 + 0.1) / s as f64);
        let (ow, rx) = interp::torch_bicubic_scale(s, (pw as f64 + 0.1) / s as f64);
        if (oh, ow) != (ph, pw) {
            candle_core::bail!("position interpolation gave {oh}x{ow} for a {ph}x{pw} grid");
        }
        // Grid values as CHW planes, resampled, back to token-major.
        let grid = &self.pos_embed[c..];
        let mut chw = vec![0f32; c * s * s];
        for (t, tok) in grid.chunks_exact(c).enumerate() {
            for k in 0..c {
                chw[k * s * s + t] = tok[k];
            }
        }
        let r = interp::resize_chw(&chw, c, s, s, &ry, ph, &rx, pw);
        let mut out = Vec::with_capacity((1 + ph * pw) * c);
        out.extend_from_slice(&self.pos_embed[..c]);
        for t in 0..ph * pw {
            out.extend((0..c).map(|k| r[k * ph * pw + t]));
        }
        Tensor::from_vec(out, (1, 1 + ph * pw, c), dev)
    }

    /// Normed patch tokens (class token dropped) after each block in `layers`: official
    /// `get_intermediate_layers(x, layers, return_class_token=True)` with the class token unused
    /// (`use_clstoken=False` in every released model).
    pub fn intermediate(&self, x: &Tensor, layers: &[usize]) -> Result<Vec<Tensor>> {
        let e = self.patch_embed.forward(x)?; // (1, C, ph, pw)
        let (ph, pw) = (e.dim(2)?, e.dim(3)?);
        let tokens = e.flatten_from(2)?.transpose(1, 2)?;
        let mut t = (Tensor::cat(&[&self.cls_token, &tokens], 1)? + self.positions(ph, pw, x.device())?)?;
        let mut out = Vec::new();
        for (i, b) in self.blocks.iter().enumerate() {
            t = b.forward(&t)?;
            if layers.contains(&i) {
                let n = self.norm.forward(&t)?;
                out.push(n.i((.., 1..))?.contiguous()?);
            }
        }
        Ok(out)
    }
}
