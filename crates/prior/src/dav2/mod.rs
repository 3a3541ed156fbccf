//! Depth Anything V2 (Yang et al. 2024) on candle: DINOv2 ViT encoder + DPT head, following the
//! official code (`depth_anything_v2/dpt.py`, `dinov2.py`) where candle-transformers' port
//! departs from it (nearest instead of bilinear / bicubic resampling, LayerNorm eps 1e-5, square
//! inputs only). Weights: a local safetensors file with the official checkpoint names
//! (`pretrained.*`, `depth_head.*`); nothing is downloaded. Output: relative disparity.

mod dpt;
mod vit;

use crate::interp;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use ndarray::Array2;
use std::collections::HashMap;
use std::path::Path;
use uf_io::{Error, RgbImage};

/// ImageNet statistics used by the official `NormalizeImage`.
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The official `infer_image` default input size (shorter side, pixels).
pub const INPUT_SIZE: usize = 518;

/// Encoders with released Depth Anything V2 checkpoints that share the MLP block (ViT-g uses a
/// SwiGLU feed-forward and is not supported).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoder {
    Vits,
    Vitb,
    Vitl,
}

impl std::str::FromStr for Encoder {
    type Err = String;
    fn from_str(s: &str) -> Result<Encoder, String> {
        match s {
            "vits" => Ok(Encoder::Vits),
            "vitb" => Ok(Encoder::Vitb),
            "vitl" => Ok(Encoder::Vitl),
            _ => Err(format!("unknown encoder '{s}' (expected vits, vitb or vitl)")),
        }
    }
}

impl Encoder {
    /// Official `model_configs` (run.py) and `intermediate_layer_idx` (dpt.py).
    pub fn config(self) -> Dav2Config {
        let (embed_dim, depth, num_heads, features, out_channels, layers) = match self {
            Encoder::Vits => (384, 12, 6, 64, [48, 96, 192, 384], [2, 5, 8, 11]),
            Encoder::Vitb => (768, 12, 12, 128, [96, 192, 384, 768], [2, 5, 8, 11]),
            Encoder::Vitl => (1024, 24, 16, 256, [256, 512, 1024, 1024], [4, 11, 17, 23]),
        };
        Dav2Config { embed_dim, depth, num_heads, features, out_channels, layers, patch: 14 }
    }
}

/// Architecture sizes. Released checkpoints use [`Encoder::config`]; other sizes (the test
/// model) are read from the weights' shapes plus the safetensors metadata keys `num_heads` and
/// `layers` (comma-separated block indices).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dav2Config {
    pub embed_dim: usize,
    pub depth: usize,
    pub num_heads: usize,
    /// DPT fusion width (`features`).
    pub features: usize,
    /// DPT projection widths (`out_channels`).
    pub out_channels: [usize; 4],
    /// Blocks whose (normed) tokens feed the head (`intermediate_layer_idx`).
    pub layers: [usize; 4],
    pub patch: usize,
}

/// A loaded Depth Anything V2 network (CPU, f32).
pub struct DepthAnything {
    cfg: Dav2Config,
    vit: vit::Vit,
    head: dpt::DptHead,
    device: Device,
}

fn shape_of(t: &HashMap<String, Tensor>, name: &str) -> Option<Vec<usize>> {
    t.get(name).map(|x| x.dims().to_vec())
}

/// Reads the architecture from tensor shapes and metadata.
fn infer_config(path: &Path, t: &HashMap<String, Tensor>, meta: &HashMap<String, String>) -> uf_io::Result<Dav2Config> {
    let missing = |n: &str| {
        Error::new(
            path,
            format!("not a Depth Anything V2 checkpoint: no tensor '{n}' (expected the official names pretrained.* / depth_head.*)"),
        )
    };
    let cls = shape_of(t, "pretrained.cls_token").ok_or_else(|| missing("pretrained.cls_token"))?;
    let embed_dim = *cls.last().unwrap_or(&0);
    let depth = (0..).take_while(|i| t.contains_key(&format!("pretrained.blocks.{i}.attn.qkv.weight"))).count();
    let features = shape_of(t, "depth_head.scratch.layer1_rn.weight").ok_or_else(|| missing("depth_head.scratch.layer1_rn.weight"))?[0];
    let mut out_channels = [0; 4];
    for (i, o) in out_channels.iter_mut().enumerate() {
        let n = format!("depth_head.projects.{i}.weight");
        *o = shape_of(t, &n).ok_or_else(|| missing(&n))?[0];
    }
    let bad_meta = |k: &str| Error::new(path, format!("metadata '{k}' is not valid"));
    let num_heads = match meta.get("num_heads") {
        Some(v) => v.parse().map_err(|_| bad_meta("num_heads"))?,
        None => embed_dim / 64, // every released DINOv2 uses 64-wide heads
    };
    let layers = match meta.get("layers") {
        Some(v) => {
            let l: Vec<usize> = v.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>().map_err(|_| bad_meta("layers"))?;
            <[usize; 4]>::try_from(l).map_err(|_| bad_meta("layers"))?
        }
        None if depth == 12 => [2, 5, 8, 11],
        None if depth == 24 => [4, 11, 17, 23],
        None => return Err(Error::new(path, format!("{depth} transformer blocks: not a released encoder; add metadata 'layers'"))),
    };
    if embed_dim == 0 || num_heads == 0 || embed_dim % num_heads != 0 || layers.iter().any(|&l| l >= depth) {
        return Err(Error::new(
            path,
            format!("inconsistent architecture: embed {embed_dim}, {num_heads} heads, {depth} blocks, layers {layers:?}"),
        ));
    }
    Ok(Dav2Config { embed_dim, depth, num_heads, features, out_channels, layers, patch: 14 })
}

fn candle_err(path: &Path) -> impl Fn(candle_core::Error) -> Error + '_ {
    move |e| Error::new(path, e.to_string().lines().next().unwrap_or("candle error").to_string())
}

impl DepthAnything {
    /// Loads weights; `encoder`, when given, must agree with what the file holds.
    pub fn load(path: &Path, encoder: Option<Encoder>) -> uf_io::Result<DepthAnything> {
        let bytes = std::fs::read(path).map_err(|e| {
            Error::new(path, format!("cannot read weights: {e} (official checkpoints: {CHECKPOINTS}; convert with tools/convert_dav2.py)"))
        })?;
        let (_, header) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| Error::new(path, format!("not a safetensors file: {e}")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let device = Device::Cpu;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &device).map_err(candle_err(path))?;
        let cfg = infer_config(path, &tensors, &meta)?;
        if let Some(e) = encoder {
            let want = e.config();
            if (want.embed_dim, want.depth, want.features) != (cfg.embed_dim, cfg.depth, cfg.features) {
                return Err(Error::new(
                    path,
                    format!(
                        "--encoder {e:?} expects embed {} / {} blocks, the weights have embed {} / {} blocks",
                        want.embed_dim, want.depth, cfg.embed_dim, cfg.depth
                    ),
                ));
            }
        }
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &device);
        let vit = vit::Vit::new(&cfg, vb.pp("pretrained")).map_err(candle_err(path))?;
        let head = dpt::DptHead::new(&cfg, vb.pp("depth_head")).map_err(candle_err(path))?;
        Ok(DepthAnything { cfg, vit, head, device })
    }

    pub fn config(&self) -> &Dav2Config {
        &self.cfg
    }

    /// The network on a normalised CHW input whose sides are multiples of the patch size;
    /// returns the (h, w) relative disparity at the input resolution (the official `forward`).
    pub fn forward_chw(&self, x: &[f32], h: usize, w: usize) -> candle_core::Result<Vec<f32>> {
        let p = self.cfg.patch;
        if !h.is_multiple_of(p) || !w.is_multiple_of(p) || x.len() != 3 * h * w {
            candle_core::bail!("input {h}x{w} is not a multiple of the {p}-pixel patch");
        }
        let t = Tensor::from_slice(x, (1, 3, h, w), &self.device)?;
        let feats = self.vit.intermediate(&t, &self.cfg.layers)?;
        let d = self.head.forward(&feats, h / p, w / p)?;
        d.flatten_all()?.to_vec1::<f32>()
    }

    /// The official `infer_image`: resize (shorter side >= `input_size`, multiple of 14, cubic),
    /// normalise, run, and resize the disparity back to the image (bilinear, align corners).
    pub fn infer(&self, img: &RgbImage, input_size: usize) -> candle_core::Result<Array2<f32>> {
        let (x, nh, nw) = preprocess(img, input_size, self.cfg.patch);
        let d = self.forward_chw(&x, nh, nw)?;
        let (h, w) = (img.height, img.width);
        let ry = interp::bilinear_align_corners(nh, h);
        let rx = interp::bilinear_align_corners(nw, w);
        let out = interp::resize_chw(&d, 1, nh, nw, &ry, h, &rx, w);
        Ok(Array2::from_shape_vec((h, w), out).expect("shape"))
    }
}

/// The official `Resize(keep_aspect_ratio=True, resize_method="lower_bound",
/// ensure_multiple_of=14)` size rule; numpy rounds half to even. Returns (width, height).
pub fn network_size(w: usize, h: usize, input_size: usize, multiple: usize) -> (usize, usize) {
    let s = (input_size as f64 / w as f64).max(input_size as f64 / h as f64);
    let m = multiple as f64;
    let constrain = |x: f64| {
        let y = (x / m).round_ties_even() * m;
        let y = if y < input_size as f64 { (x / m).ceil() * m } else { y };
        y as usize
    };
    (constrain(s * w as f64), constrain(s * h as f64))
}

/// Resized, normalised CHW network input and its (height, width).
pub fn preprocess(img: &RgbImage, input_size: usize, multiple: usize) -> (Vec<f32>, usize, usize) {
    let (nw, nh) = network_size(img.width, img.height, input_size, multiple);
    let (h, w) = (img.height, img.width);
    let mut chw = vec![0f32; 3 * h * w];
    for (i, px) in img.data.chunks_exact(3).enumerate() {
        for c in 0..3 {
            chw[c * h * w + i] = px[c];
        }
    }
    let ry = interp::opencv_cubic(h, nh);
    let rx = interp::opencv_cubic(w, nw);
    let mut x = interp::resize_chw(&chw, 3, h, w, &ry, nh, &rx, nw);
    for (c, plane) in x.chunks_exact_mut(nh * nw).enumerate() {
        plane.iter_mut().for_each(|v| *v = (*v - MEAN[c]) / STD[c]);
    }
    (x, nh, nw)
}

/// Where the official checkpoints are published (for error messages and the README).
pub const CHECKPOINTS: &str =
    "https://huggingface.co/depth-anything (Depth-Anything-V2-Small/Base/Large, depth_anything_v2_vit{s,b,l}.pth)";
