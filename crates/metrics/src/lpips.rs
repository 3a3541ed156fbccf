//! LPIPS (Zhang et al. 2018, v0.1 linear layers) with AlexNet or VGG16 features, loaded from
//! the npz files of shared/data/lpips (conv kernels laid out (kh, kw, in, out)). Inputs are
//! RGB in [0, 1], scaled to [-1, 1] and through LPIPS's ScalingLayer; per tap, features are
//! unit-normalised over channels, squared differences weighted by the linear layer, averaged
//! over space and summed over taps. Convolutions run as im2col + sgemm.

use ndarray::{Array1, Array4};
use ndarray_npy::NpzReader;
use rayon::prelude::*;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Net {
    Alex,
    Vgg,
}

enum Op {
    Conv { w: Vec<f32>, b: Vec<f32>, k: usize, cout: usize, stride: usize, pad: usize },
    Relu,
    MaxPool { k: usize, s: usize },
    Tap(Vec<f32>),
}

pub struct Lpips {
    ops: Vec<Op>,
}

/// A feature map: channels x h x w.
struct Map {
    c: usize,
    h: usize,
    w: usize,
    d: Vec<f32>,
}

fn conv(x: &Map, w: &[f32], b: &[f32], k: usize, cout: usize, stride: usize, pad: usize) -> Map {
    let oh = (x.h + 2 * pad - k) / stride + 1;
    let ow = (x.w + 2 * pad - k) / stride + 1;
    let kk = k * k * x.c;
    // im2col: rows = output pixels, cols = (ky, kx, cin) to match the (kh, kw, in, out) kernels.
    let mut col = vec![0.0f32; oh * ow * kk];
    col.par_chunks_mut(kk).enumerate().for_each(|(o, row)| {
        let (oy, ox) = (o / ow, o % ow);
        for ky in 0..k {
            for kx in 0..k {
                let iy = (oy * stride + ky) as isize - pad as isize;
                let ix = (ox * stride + kx) as isize - pad as isize;
                if iy < 0 || ix < 0 || iy >= x.h as isize || ix >= x.w as isize {
                    continue;
                }
                for c in 0..x.c {
                    row[(ky * k + kx) * x.c + c] = x.d[c * x.h * x.w + iy as usize * x.w + ix as usize];
                }
            }
        }
    });
    let mut out = vec![0.0f32; oh * ow * cout];
    let rows = oh * ow;
    let block = 256;
    out.par_chunks_mut(block * cout).zip(col.par_chunks(block * kk)).for_each(|(o, c)| {
        let m = o.len() / cout;
        // SAFETY: all slices have the extents given (m x kk, kk x cout, m x cout).
        unsafe {
            matrixmultiply::sgemm(
                m,
                kk,
                cout,
                1.0,
                c.as_ptr(),
                kk as isize,
                1,
                w.as_ptr(),
                cout as isize,
                1,
                0.0,
                o.as_mut_ptr(),
                cout as isize,
                1,
            )
        };
    });
    let mut d = vec![0.0f32; cout * rows];
    for p in 0..rows {
        for c in 0..cout {
            d[c * rows + p] = out[p * cout + c] + b[c];
        }
    }
    Map { c: cout, h: oh, w: ow, d }
}

fn maxpool(x: &Map, k: usize, s: usize) -> Map {
    let (oh, ow) = ((x.h - k) / s + 1, (x.w - k) / s + 1);
    let mut d = vec![f32::NEG_INFINITY; x.c * oh * ow];
    for c in 0..x.c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut m = f32::NEG_INFINITY;
                for ky in 0..k {
                    for kx in 0..k {
                        m = m.max(x.d[c * x.h * x.w + (oy * s + ky) * x.w + ox * s + kx]);
                    }
                }
                d[c * oh * ow + oy * ow + ox] = m;
            }
        }
    }
    Map { c: x.c, h: oh, w: ow, d }
}

impl Lpips {
    /// Loads the network from its npz file.
    pub fn load(path: &Path, net: Net) -> Result<Lpips, String> {
        let e = |m: String| format!("{}: {m}", path.display());
        let f = std::fs::File::open(path).map_err(|x| e(format!("cannot open LPIPS weights: {x}")))?;
        let mut z = NpzReader::new(f).map_err(|x| e(format!("not an npz file: {x}")))?;
        let prefix = if net == Net::Alex { "AlexNet_0" } else { "VGG16_0" };
        let mut conv_op = |i: usize, stride: usize, pad: usize| -> Result<Op, String> {
            let w: Array4<f32> = z
                .by_name(&format!("{prefix}.Conv_{i}.kernel.npy"))
                .or_else(|_| z.by_name(&format!("{prefix}.Conv_{i}.kernel")))
                .map_err(|x| e(format!("conv {i} kernel: {x}")))?;
            let b: Array1<f32> = z
                .by_name(&format!("{prefix}.Conv_{i}.bias.npy"))
                .or_else(|_| z.by_name(&format!("{prefix}.Conv_{i}.bias")))
                .map_err(|x| e(format!("conv {i} bias: {x}")))?;
            let (k, _, _cin, cout) = w.dim();
            Ok(Op::Conv { w: w.as_standard_layout().iter().copied().collect(), b: b.to_vec(), k, cout, stride, pad })
        };
        let mut ops = Vec::new();
        let mut taps = 0;
        if net == Net::Alex {
            for (i, (s, p, pool)) in [(4, 2, false), (1, 2, true), (1, 1, true), (1, 1, false), (1, 1, false)].iter().enumerate() {
                if *pool {
                    ops.push(Op::MaxPool { k: 3, s: 2 });
                }
                ops.push(conv_op(i, *s, *p)?);
                ops.push(Op::Relu);
                ops.push(Op::Tap(Vec::new()));
                taps += 1;
            }
        } else {
            let blocks: [&[usize]; 5] = [&[0, 1], &[2, 3], &[4, 5, 6], &[7, 8, 9], &[10, 11, 12]];
            for (bi, convs) in blocks.iter().enumerate() {
                if bi > 0 {
                    ops.push(Op::MaxPool { k: 2, s: 2 });
                }
                for &c in convs.iter() {
                    ops.push(conv_op(c, 1, 1)?);
                    ops.push(Op::Relu);
                }
                ops.push(Op::Tap(Vec::new()));
                taps += 1;
            }
        }
        let mut t = 0;
        for op in ops.iter_mut() {
            if let Op::Tap(w) = op {
                let lin: Array4<f32> = z
                    .by_name(&format!("NetLinLayer_{t}.Conv_0.kernel.npy"))
                    .or_else(|_| z.by_name(&format!("NetLinLayer_{t}.Conv_0.kernel")))
                    .map_err(|x| e(format!("linear layer {t}: {x}")))?;
                *w = lin.iter().copied().collect();
                t += 1;
            }
        }
        debug_assert_eq!(t, taps);
        Ok(Lpips { ops })
    }

    fn features(&self, img: &[f32], w: usize, h: usize) -> Vec<Map> {
        // ScalingLayer of LPIPS on inputs in [-1, 1].
        const SHIFT: [f32; 3] = [-0.030, -0.088, -0.188];
        const SCALE: [f32; 3] = [0.458, 0.448, 0.450];
        let mut d = vec![0.0f32; 3 * w * h];
        for i in 0..w * h {
            for c in 0..3 {
                d[c * w * h + i] = ((img[3 * i + c] * 2.0 - 1.0) - SHIFT[c]) / SCALE[c];
            }
        }
        let mut x = Map { c: 3, h, w, d };
        let mut taps = Vec::new();
        for op in &self.ops {
            match op {
                Op::Conv { w, b, k, cout, stride, pad } => x = conv(&x, w, b, *k, *cout, *stride, *pad),
                Op::Relu => x.d.iter_mut().for_each(|v| *v = v.max(0.0)),
                Op::MaxPool { k, s } => x = maxpool(&x, *k, *s),
                Op::Tap(_) => taps.push(Map { c: x.c, h: x.h, w: x.w, d: x.d.clone() }),
            }
        }
        taps
    }

    /// LPIPS distance between two h x w x 3 images in [0, 1].
    pub fn distance(&self, a: &[f32], b: &[f32], w: usize, h: usize) -> f64 {
        let (fa, fb) = (self.features(a, w, h), self.features(b, w, h));
        let lins: Vec<&Vec<f32>> = self.ops.iter().filter_map(|o| if let Op::Tap(l) = o { Some(l) } else { None }).collect();
        let mut total = 0.0f64;
        for ((x, y), lin) in fa.iter().zip(&fb).zip(lins) {
            let n = x.h * x.w;
            let mut s = 0.0f64;
            for p in 0..n {
                let (mut nx, mut ny) = (0.0f64, 0.0f64);
                for c in 0..x.c {
                    nx += (x.d[c * n + p] as f64).powi(2);
                    ny += (y.d[c * n + p] as f64).powi(2);
                }
                let (nx, ny) = (nx.sqrt() + 1e-10, ny.sqrt() + 1e-10);
                for c in 0..x.c {
                    let d = x.d[c * n + p] as f64 / nx - y.d[c * n + p] as f64 / ny;
                    s += lin[c] as f64 * d * d;
                }
            }
            total += s / n as f64;
        }
        total
    }
}

/// The LPIPS network named by a weights path: from `explicit`, else the UNIFUSION_LPIPS
/// environment variable; the net is VGG when the file name contains "vgg", else AlexNet.
/// None when neither is set (evaluation then reports LPIPS as skipped).
pub fn from_env(explicit: Option<&Path>) -> Result<Option<Lpips>, String> {
    let p = match explicit {
        Some(p) => p.to_path_buf(),
        None => match std::env::var_os("UNIFUSION_LPIPS") {
            Some(v) => v.into(),
            None => return Ok(None),
        },
    };
    let net = if p.file_name().map(|n| n.to_string_lossy().to_lowercase().contains("vgg")).unwrap_or(false) { Net::Vgg } else { Net::Alex };
    Lpips::load(&p, net).map(Some)
}
