//! The 4D model (paper appendix A.1, 4DGaussians): canonical 2D Gaussians deformed over time
//! by a HexPlane field over normalised (x, y, z, t) and an MLP head giving delta position,
//! delta rotation (quaternion) and delta log-scale; opacity and colour are time-invariant (a
//! lifespan, `temporal`, may limit when a splat is shown).

use rand::Rng;
use serde::{Deserialize, Serialize};
use uf_field::{HexPlane, Mlp, MlpCache, MlpGrad, Real, Scratch};
use uf_splat::{Gaussians, ParamGrad};

/// Trained and stored in f32 (the MLP then runs on the narrow f32 GEMM kernels); the gradient
/// tests use f64.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Deformation<T = f32> {
    pub planes: HexPlane<T>,
    pub mlp: Mlp<T>,
    /// Axis-aligned box that maps positions to [0, 1]^3.
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    pub frames: usize,
}

/// Outputs per splat: delta mean (3), delta quaternion (4), delta log-scale (2).
pub const DOUT: usize = 9;

/// Sizes of the deformation field. `Default` is our small field; `four_dgaussians()` holds
/// 4DGaussians' defaults (`arguments/__init__.py`: kplanes output_coordinate_dim 32,
/// resolution [64, 64, 64, 25], multires [1, 2], net_width 64).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeformSizes {
    /// Features per plane and level (4DGaussians: 32).
    pub features: usize,
    /// Spatial resolution per level (4DGaussians: 64 x multires [1, 2]).
    pub resolutions: Vec<usize>,
    /// Time resolution of every level (0 = the number of frames; 4DGaussians: 25).
    pub time_resolution: usize,
    /// Width of the two hidden layers (4DGaussians: net_width 64).
    pub width: usize,
}

impl Default for DeformSizes {
    fn default() -> Self {
        DeformSizes { features: 8, resolutions: vec![24, 48], time_resolution: 0, width: 64 }
    }
}

impl DeformSizes {
    pub fn four_dgaussians() -> DeformSizes {
        DeformSizes { features: 32, resolutions: vec![64, 128], time_resolution: 25, width: 64 }
    }

    /// Bounds against configs that would allocate without limit.
    pub fn validate(&self) -> Result<(), String> {
        let cells: usize = self.resolutions.iter().map(|&r| 3 * r * r + 3 * r * self.time_resolution.max(2)).sum::<usize>();
        if self.features == 0
            || self.features > 256
            || self.resolutions.is_empty()
            || self.resolutions.len() > 8
            || self.resolutions.iter().any(|&r| !(2..=1024).contains(&r))
            || self.time_resolution > 4096
            || !(1..=1024).contains(&self.width)
        {
            return Err("deform: features 1..=256, 1..=8 resolutions in 2..=1024, time_resolution <= 4096, width 1..=1024".into());
        }
        if cells.saturating_mul(self.features) > 200_000_000 {
            return Err("deform: the planes would hold more than 200 million values".into());
        }
        Ok(())
    }
}

impl<T: Real> Deformation<T> {
    pub fn new(lo: [f64; 3], hi: [f64; 3], frames: usize, sizes: &DeformSizes, rng: &mut impl Rng) -> Deformation<T> {
        let rt = if sizes.time_resolution > 0 { sizes.time_resolution.max(2) } else { frames.max(2) };
        let res: Vec<(usize, usize)> = sizes.resolutions.iter().map(|&r| (r, rt)).collect();
        let planes = HexPlane::new(sizes.features, &res, rng);
        let mut mlp = Mlp::new(&[planes.n_out(), sizes.width, sizes.width, DOUT], None, rng);
        // Start from the identity deformation.
        mlp.w.last_mut().unwrap().iter_mut().for_each(|v| *v = T::ZERO);
        Deformation { planes, mlp, lo, hi, frames }
    }

    fn coords(&self, g: &Gaussians, frame: usize, out: &mut Vec<T>) {
        let t = if self.frames > 1 { frame as f64 / (self.frames - 1) as f64 } else { 0.0 };
        out.clear();
        out.extend(g.mean.iter().flat_map(|m| {
            let c = [0, 1, 2].map(|k| ((m[k] - self.lo[k]) / (self.hi[k] - self.lo[k])).clamp(0.0, 1.0));
            [c[0], c[1], c[2], t].map(T::from_f64)
        }));
    }

    /// Deformed Gaussians at `frame` plus what backward needs.
    pub fn apply(&self, g: &Gaussians, frame: usize, cache: &mut DeformCache<T>) -> Gaussians {
        let mut d = Gaussians::default();
        self.apply_into(g, frame, cache, &mut d);
        d
    }

    /// [`Deformation::apply`] into `d`, reusing its allocations.
    pub fn apply_into(&self, g: &Gaussians, frame: usize, cache: &mut DeformCache<T>, d: &mut Gaussians) {
        let n = g.len();
        self.coords(g, frame, &mut cache.coords);
        cache.feat.resize(n * self.planes.n_out(), T::ZERO);
        self.planes.forward(&cache.coords, &mut cache.feat);
        let out = self.mlp.forward(&cache.feat, n, 0, &mut cache.mlp);
        d.copy_from(g);
        for i in 0..n {
            let o = &out[i * DOUT..(i + 1) * DOUT];
            for k in 0..3 {
                d.mean[i][k] += o[k].to_f64();
            }
            for k in 0..4 {
                d.quat[i][k] += o[3 + k].to_f64();
            }
            for k in 0..2 {
                d.log_scale[i][k] += o[7 + k].to_f64();
            }
        }
    }

    /// Turns the gradients of the deformed splats `dg` into those of the canonical splats `g`
    /// (in place: only the centres change, through the field's input), and adds the field's
    /// own gradients into `grad`. The buffers live in `cache` (no allocation once sized).
    pub fn backward(&self, g: &Gaussians, dg: &mut [ParamGrad], cache: &mut DeformCache<T>, grad: &mut DeformGrad<T>) {
        let n = g.len();
        cache.dout.clear();
        cache.dout.extend(dg.iter().flat_map(|p| {
            let mut o = [0.0; DOUT];
            o[..3].copy_from_slice(&p.mean);
            o[3..7].copy_from_slice(&p.quat);
            o[7..].copy_from_slice(&p.log_scale);
            o.map(T::from_f64)
        }));
        cache.dfeat.clear();
        cache.dfeat.resize(n * self.planes.n_out(), T::ZERO);
        self.mlp.backward(&cache.feat, &cache.dout, &mut cache.mlp, &mut grad.mlp, Some(&mut cache.dfeat));
        cache.dcoords.clear();
        cache.dcoords.resize(4 * n, T::ZERO);
        self.planes.backward_with(&cache.coords, &cache.dfeat, &mut grad.planes, Some(&mut cache.dcoords), &mut cache.planes);
        let (dc, out) = (&cache.dcoords, dg);
        for i in 0..n {
            for k in 0..3 {
                let span = self.hi[k] - self.lo[k];
                let c = (g.mean[i][k] - self.lo[k]) / span;
                if c > 0.0 && c < 1.0 {
                    out[i].mean[k] += dc[4 * i + k].to_f64() / span;
                }
            }
        }
    }

    pub fn zero_grad(&self) -> DeformGrad<T> {
        DeformGrad { planes: vec![T::ZERO; self.planes.data.len()], mlp: self.mlp.zero_grad() }
    }
}

pub struct DeformCache<T = f32> {
    coords: Vec<T>,
    feat: Vec<T>,
    mlp: MlpCache<T>,
    planes: Scratch<T>,
    /// Backward: gradients of the head's output, the features and the coordinates.
    dout: Vec<T>,
    dfeat: Vec<T>,
    dcoords: Vec<T>,
}

impl<T: Real> Default for DeformCache<T> {
    fn default() -> Self {
        DeformCache {
            coords: Vec::new(),
            feat: Vec::new(),
            mlp: MlpCache::default(),
            planes: Scratch::default(),
            dout: Vec::new(),
            dfeat: Vec::new(),
            dcoords: Vec::new(),
        }
    }
}

#[derive(Clone, Debug)]
pub struct DeformGrad<T = f32> {
    pub planes: Vec<T>,
    pub mlp: MlpGrad<T>,
}

impl<T: Real> DeformGrad<T> {
    /// Every gradient back to zero, keeping the buffers.
    pub fn zero(&mut self) {
        self.planes.fill(T::ZERO);
        self.mlp.zero();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn deformation_gradients_match_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let mut d: Deformation<f64> = Deformation::new([-1.0; 3], [1.0; 3], 5, &DeformSizes::default(), &mut rng);
        // A non-trivial field: random last layer and perturbed planes.
        for v in d.mlp.w.last_mut().unwrap().iter_mut() {
            *v = rng.gen_range(-0.5..0.5);
        }
        let mut g = Gaussians { sh_degree: 0, ..Default::default() };
        for _ in 0..6 {
            g.push(
                [rng.gen_range(-0.9..0.9), rng.gen_range(-0.9..0.9), rng.gen_range(-0.9..0.9)],
                [1.0, 0.1, 0.2, 0.0],
                [-1.0, -1.2],
                0.5,
                [0.5; 3],
            );
        }
        // L = sum of weights * deformed parameters.
        let wts: Vec<f64> = (0..6 * DOUT).map(|i| ((i * 31 % 17) as f64 / 17.0) - 0.5).collect();
        let lossf = |d: &Deformation<f64>, g: &Gaussians| {
            let mut c = DeformCache::default();
            let o = d.apply(g, 3, &mut c);
            (0..6)
                .map(|i| {
                    let w = &wts[i * DOUT..];
                    (0..3).map(|k| w[k] * o.mean[i][k]).sum::<f64>()
                        + (0..4).map(|k| w[3 + k] * o.quat[i][k]).sum::<f64>()
                        + (0..2).map(|k| w[7 + k] * o.log_scale[i][k]).sum::<f64>()
                })
                .sum::<f64>()
        };
        let dg: Vec<ParamGrad> = (0..6)
            .map(|i| {
                let w = &wts[i * DOUT..];
                ParamGrad { mean: [w[0], w[1], w[2]], quat: [w[3], w[4], w[5], w[6]], log_scale: [w[7], w[8]], ..Default::default() }
            })
            .collect();
        let mut c = DeformCache::default();
        d.apply(&g, 3, &mut c);
        let mut gr = d.zero_grad();
        let mut canon = dg.clone();
        d.backward(&g, &mut canon, &mut c, &mut gr);
        let h = 1e-6;
        for i in 0..6 {
            for k in 0..3 {
                let mut p = g.clone();
                p.mean[i][k] += h;
                let mut m = g.clone();
                m.mean[i][k] -= h;
                let fd = (lossf(&d, &p) - lossf(&d, &m)) / (2.0 * h);
                assert!((fd - canon[i].mean[k]).abs() < 1e-5 * fd.abs().max(1.0), "mean[{i}][{k}] {fd} vs {}", canon[i].mean[k]);
            }
        }
        for j in (0..d.planes.data.len()).step_by(97) {
            let mut p = d.clone();
            p.planes.data[j] += h;
            let mut m = d.clone();
            m.planes.data[j] -= h;
            let fd = (lossf(&p, &g) - lossf(&m, &g)) / (2.0 * h);
            assert!((fd - gr.planes[j]).abs() < 1e-5 * fd.abs().max(1.0), "plane[{j}] {fd} vs {}", gr.planes[j]);
        }
        for l in 0..d.mlp.w.len() {
            for j in [0, d.mlp.w[l].len() / 3] {
                let mut p = d.clone();
                p.mlp.w[l][j] += h;
                let mut m = d.clone();
                m.mlp.w[l][j] -= h;
                let fd = (lossf(&p, &g) - lossf(&m, &g)) / (2.0 * h);
                assert!((fd - gr.mlp.w[l][j]).abs() < 1e-5 * fd.abs().max(1.0), "w[{l}][{j}]");
            }
        }
    }
}
