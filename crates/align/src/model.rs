//! The per-view depth fields (paper eq. 2-7): spatial encoding E_k (multi-resolution 2-D
//! grid over normalised pixel coordinates) plus depth encoding z_k (1-D grid over the
//! quantile-normalised initial depth), fed to a deformation MLP whose hidden weights carry
//! ResField residuals; the output is an offset along the unit camera ray, scaled by the
//! extent E: z-depth D = D0 + E * out / |r| (r has z = 1).

use crate::config::{AlignConfig, Temporal};
use rand::Rng;
use serde::{Deserialize, Serialize};
use uf_field::encoding::EncodingScratch;
use uf_field::{Grid1D, Mlp, MlpCache, MlpGrad, MultiGrid2D, ResFieldConfig};

/// Dimensions of the Fourier time embedding of ablation (b).
pub const TIME_EMBED: usize = 8;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthField {
    pub grid: MultiGrid2D<f32>,
    pub zgrid: Grid1D<f32>,
    pub mlp: Mlp<f32>,
    pub time_embed: bool,
}

/// Gradients of one field.
#[derive(Clone, Debug)]
pub struct FieldGrad {
    pub mlp: MlpGrad<f32>,
    pub grid: Vec<f32>,
    pub zgrid: Vec<f32>,
}

/// Reusable buffers for one (view, frame) evaluation.
#[derive(Default)]
pub struct Workspace {
    pub feat: Vec<f32>,
    pub dfeat: Vec<f32>,
    pub out: Vec<f32>,
    pub dout: Vec<f32>,
    pub cache: MlpCache<f32>,
    /// The encoding backward's accumulators.
    pub enc_scratch: EncodingScratch<f32>,
}

fn time_features(t: f64) -> [f32; TIME_EMBED] {
    let mut f = [0.0; TIME_EMBED];
    for k in 0..TIME_EMBED / 2 {
        let a = std::f64::consts::PI * (1 << k) as f64 * t;
        f[2 * k] = a.sin() as f32;
        f[2 * k + 1] = a.cos() as f32;
    }
    f
}

impl DepthField {
    /// A field for a w x h view; `frames` is the number of ResField frames (1 = static).
    pub fn new(cfg: &AlignConfig, w: usize, h: usize, frames: usize, rng: &mut impl Rng) -> DepthField {
        let sizes: Vec<(usize, usize)> =
            cfg.grid_levels.iter().map(|s| (((s * w as f64).round() as usize).max(2), ((s * h as f64).round() as usize).max(2))).collect();
        let grid = MultiGrid2D::new(&sizes, cfg.grid_channels, 1e-4, rng);
        let c = grid.n_out();
        let zgrid = Grid1D::new(cfg.depth_bins, c, 1e-4, rng);
        let time_embed = cfg.temporal == Temporal::TimeEmbedding;
        let mut dims = vec![c + if time_embed { TIME_EMBED } else { 0 }];
        dims.extend(&cfg.hidden);
        dims.push(1);
        let nl = dims.len() - 1;
        // Residuals on the hidden layers' weights (eq. 5), optionally also the output layer.
        let layers: Vec<usize> = (0..nl).filter(|&l| l + 1 < nl || cfg.resfield_on_output).collect();
        let res =
            (cfg.temporal == Temporal::ResField && frames > 1 && cfg.rank > 0).then_some(ResFieldConfig { rank: cfg.rank, frames, layers });
        DepthField { grid, zgrid, mlp: Mlp::new(&dims, res.as_ref(), rng), time_embed }
    }

    pub fn zero_grad(&self) -> FieldGrad {
        FieldGrad { mlp: self.mlp.zero_grad(), grid: vec![0.0; self.grid.data.len()], zgrid: vec![0.0; self.zgrid.data.len()] }
    }

    /// Evaluates the MLP output (before scaling) at every pixel: uv n x 2, zq n.
    pub fn forward(&self, uv: &[f32], zq: &[f32], frame: usize, t: f64, ws: &mut Workspace) {
        let n = zq.len();
        let c = self.grid.n_out();
        let din = self.mlp.n_in();
        ws.feat.resize(n * c, 0.0);
        uf_field::encoding::forward(&self.grid, &self.zgrid, uv, zq, &mut ws.feat);
        if self.time_embed {
            let tf = time_features(t);
            let mut x = vec![0.0f32; n * din];
            for i in 0..n {
                x[i * din..i * din + c].copy_from_slice(&ws.feat[i * c..(i + 1) * c]);
                x[i * din + c..(i + 1) * din].copy_from_slice(&tf);
            }
            ws.feat = x;
        }
        let f = if self.mlp.res.iter().any(|r| r.is_some()) { frame } else { 0 };
        let y = self.mlp.forward(&ws.feat, n, f, &mut ws.cache);
        ws.out.clear();
        ws.out.extend_from_slice(y);
    }

    /// Backward of the last `forward` given dL/d(out) in `ws.dout`; accumulates into `g`.
    pub fn backward(&self, uv: &[f32], zq: &[f32], ws: &mut Workspace, g: &mut FieldGrad) {
        let n = zq.len();
        let c = self.grid.n_out();
        let din = self.mlp.n_in();
        ws.dfeat.resize(n * din, 0.0);
        self.mlp.backward(&ws.feat, &ws.dout, &mut ws.cache, &mut g.mlp, Some(&mut ws.dfeat));
        let df: std::borrow::Cow<[f32]> = if din != c {
            (0..n).flat_map(|i| ws.dfeat[i * din..i * din + c].to_vec()).collect::<Vec<f32>>().into()
        } else {
            (&ws.dfeat[..]).into()
        };
        uf_field::encoding::backward(&self.grid, &self.zgrid, uv, zq, &df, &mut g.grid, &mut g.zgrid, &mut ws.enc_scratch);
    }

    /// L_reg: w_l2 * mean(E^2) + w_tv * mean over bins of |z_{i+1} - z_i|^2; adds gradients.
    pub fn regularise(&self, w_l2: f64, w_tv: f64, g: &mut FieldGrad) -> f64 {
        let mut loss = 0.0;
        let n = self.grid.data.len() as f64;
        for (gv, &v) in g.grid.iter_mut().zip(&self.grid.data) {
            loss += w_l2 * (v as f64).powi(2) / n;
            *gv += (2.0 * w_l2 * v as f64 / n) as f32;
        }
        let c = self.zgrid.c;
        let nb = self.zgrid.n;
        let norm = ((nb - 1) * c) as f64;
        for i in 0..nb - 1 {
            for ch in 0..c {
                let (a, b) = (i * c + ch, (i + 1) * c + ch);
                let d = (self.zgrid.data[b] - self.zgrid.data[a]) as f64;
                loss += w_tv * d * d / norm;
                let gd = (2.0 * w_tv * d / norm) as f32;
                g.zgrid[b] += gd;
                g.zgrid[a] -= gd;
            }
        }
        loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn regulariser_gradient_matches_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let cfg = AlignConfig { depth_bins: 6, grid_levels: vec![0.2], grid_channels: 2, hidden: vec![4], ..Default::default() };
        let mut f = DepthField::new(&cfg, 20, 10, 3, &mut rng);
        for (i, v) in f.zgrid.data.iter_mut().enumerate() {
            *v = (i as f32 * 0.7).sin();
        }
        let mut g = f.zero_grad();
        f.regularise(0.3, 0.5, &mut g);
        let h = 1e-3f32;
        for i in 0..f.zgrid.data.len() {
            let mut p = f.clone();
            p.zgrid.data[i] += h;
            let mut m = f.clone();
            m.zgrid.data[i] -= h;
            let fd = (p.regularise(0.3, 0.5, &mut p.zero_grad()) - m.regularise(0.3, 0.5, &mut m.zero_grad())) / (2.0 * h as f64);
            assert!((fd - g.zgrid[i] as f64).abs() < 1e-3, "{i}: {fd} vs {}", g.zgrid[i]);
        }
    }
}
