//! HexPlane / K-Planes encoding of (x, y, z, t) (4DGaussians, docs/METHOD.md §2): six 2-D planes
//! (xy, xz, yz, xt, yt, zt) per scale, bilinear with align_corners=True, features multiplied
//! across the planes within a scale and concatenated across scales. Coordinates are given
//! normalised to [0, 1]; outside values are clamped (border).

use crate::grid::linear_tap;
use crate::scalar::Real;
use crate::scratch::{Scratch, CHUNKS};
use crate::BLOCK;
use rand::Rng;
use rayon::prelude::*;

/// Axis pairs of the six planes: (first axis along the plane's width, second along height).
pub const PLANES: [(usize, usize); 6] = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)];

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HexPlane<T> {
    pub c: usize,
    /// Per scale: (spatial resolution, temporal resolution).
    pub res: Vec<(usize, usize)>,
    /// Scale by scale, plane by plane, each h x w x c.
    pub data: Vec<T>,
    /// Per scale and plane: (offset into `data`, width, height).
    pub(crate) offsets: Vec<[(usize, usize, usize); 6]>,
}

impl<T: Real> HexPlane<T> {
    /// Spatial planes uniform in [0.1, 0.5], time planes 1 (K-Planes init: the product is
    /// initially independent of time).
    pub fn new(c: usize, res: &[(usize, usize)], rng: &mut impl Rng) -> HexPlane<T> {
        let mut data = Vec::new();
        let mut offsets = Vec::new();
        for &(rs, rt) in res {
            let mut o = [(0, 0, 0); 6];
            for (p, &(a, b)) in PLANES.iter().enumerate() {
                let w = if a == 3 { rt } else { rs };
                let h = if b == 3 { rt } else { rs };
                o[p] = (data.len(), w, h);
                for _ in 0..w * h * c {
                    data.push(T::from_f64(if b == 3 { 1.0 } else { rng.gen_range(0.1..0.5) }));
                }
            }
            offsets.push(o);
        }
        HexPlane { c, res: res.to_vec(), data, offsets }
    }

    pub fn n_out(&self) -> usize {
        self.res.len() * self.c
    }

    /// Per-plane bilinear values at one point for one scale: 6 x c, plus the taps.
    fn sample(
        &self,
        s: usize,
        q: [f64; 4],
        vals: &mut [[f64; 64]; 6],
    ) -> [([usize; 4], [f64; 4], (f64, f64), (bool, bool), usize, usize); 6] {
        let c = self.c;
        let mut taps = [([0; 4], [0.0; 4], (0.0, 0.0), (false, false), 0, 0); 6];
        for (p, &(a, b)) in PLANES.iter().enumerate() {
            let (off, w, h) = self.offsets[s][p];
            let (x0, x1, fx, lx) = linear_tap(q[a], w);
            let (y0, y1, fy, ly) = linear_tap(q[b], h);
            let idx = [off + (y0 * w + x0) * c, off + (y0 * w + x1) * c, off + (y1 * w + x0) * c, off + (y1 * w + x1) * c];
            let wt = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
            for ch in 0..c {
                vals[p][ch] = (0..4).map(|k| wt[k] * self.data[idx[k] + ch].to_f64()).sum();
            }
            taps[p] = (idx, wt, (fx, fy), (lx, ly), w, h);
        }
        taps
    }

    /// coords: n x 4 in [0, 1]; out: n x n_out.
    pub fn forward(&self, coords: &[T], out: &mut [T]) {
        assert!(self.c <= 64, "at most 64 channels per plane");
        let (no, c) = (self.n_out(), self.c);
        out.par_chunks_mut(BLOCK * no).enumerate().for_each(|(bi, o)| {
            let mut vals = [[0.0; 64]; 6];
            for (r, orow) in o.chunks_mut(no).enumerate() {
                let p = bi * BLOCK + r;
                let q = [0, 1, 2, 3].map(|k| coords[4 * p + k].to_f64());
                for s in 0..self.res.len() {
                    self.sample(s, q, &mut vals);
                    for ch in 0..c {
                        orow[s * c + ch] = T::from_f64((0..6).map(|pl| vals[pl][ch]).product());
                    }
                }
            }
        });
    }

    /// Accumulates dL/d(data) into grad; writes dL/d(coords) (n x 4) when given.
    pub fn backward(&self, coords: &[T], dout: &[T], grad: &mut [T], dcoords: Option<&mut [T]>) {
        self.backward_with(coords, dout, grad, dcoords, &mut Scratch::default());
    }

    /// `backward` with the per-chunk accumulators kept in `scratch` between calls (no
    /// allocation in the steady state).
    pub fn backward_with(&self, coords: &[T], dout: &[T], grad: &mut [T], dcoords: Option<&mut [T]>, scratch: &mut Scratch<T>) {
        let (no, c) = (self.n_out(), self.c);
        let n = coords.len() / 4;
        let per = n.div_ceil(CHUNKS).max(1);
        let accs = scratch.reset(self.data.len());
        let mut dcs: Vec<Option<&mut [T]>> = match dcoords {
            Some(d) => {
                let mut v: Vec<Option<&mut [T]>> = d.chunks_mut(per * 4).map(Some).collect();
                v.resize_with(CHUNKS, || None);
                v
            }
            None => (0..CHUNKS).map(|_| None).collect(),
        };
        accs.par_iter_mut().zip(dcs.par_iter_mut()).enumerate().for_each(|(ci, (acc, dc))| {
            let mut vals = [[0.0; 64]; 6];
            for p in ci * per..((ci + 1) * per).min(n) {
                let q = [0, 1, 2, 3].map(|k| coords[4 * p + k].to_f64());
                let mut dq = [0.0f64; 4];
                for s in 0..self.res.len() {
                    let taps = self.sample(s, q, &mut vals);
                    for ch in 0..c {
                        let g = dout[p * no + s * c + ch].to_f64();
                        for pl in 0..6 {
                            // d(product)/d(plane value) = product of the other five.
                            let others: f64 = (0..6).filter(|&o| o != pl).map(|o| vals[o][ch]).product();
                            let gp = g * others;
                            let (idx, wt, (fx, fy), (lx, ly), w, h) = taps[pl];
                            for k in 0..4 {
                                acc[idx[k] + ch] += T::from_f64(wt[k] * gp);
                            }
                            if dc.is_some() {
                                let v = |k: usize| self.data[idx[k] + ch].to_f64();
                                let (a, b) = PLANES[pl];
                                if lx {
                                    dq[a] += gp * ((v(1) - v(0)) * (1.0 - fy) + (v(3) - v(2)) * fy) * (w - 1) as f64;
                                }
                                if ly {
                                    dq[b] += gp * ((v(2) - v(0)) * (1.0 - fx) + (v(3) - v(1)) * fx) * (h - 1) as f64;
                                }
                            }
                        }
                    }
                }
                if let Some(d) = dc.as_deref_mut() {
                    let o = (p - ci * per) * 4;
                    for k in 0..4 {
                        d[o + k] = T::from_f64(dq[k]);
                    }
                }
            }
        });
        scratch.reduce_into(grad);
    }

    /// Total variation (squared neighbour differences, summed over planes) and its gradient,
    /// the smoothness regulariser of K-Planes / 4DGaussians.
    pub fn tv(&self, grad: &mut [T], weight: f64) -> f64 {
        let c = self.c;
        let mut total = 0.0;
        for s in 0..self.res.len() {
            for p in 0..6 {
                let (off, w, h) = self.offsets[s][p];
                let norm = 1.0 / ((w * h * c) as f64);
                for y in 0..h {
                    for x in 0..w {
                        for ch in 0..c {
                            let i = off + (y * w + x) * c + ch;
                            for (nx, ny) in [(x + 1, y), (x, y + 1)] {
                                if nx < w && ny < h {
                                    let j = off + (ny * w + nx) * c + ch;
                                    let d = self.data[i].to_f64() - self.data[j].to_f64();
                                    total += weight * norm * d * d;
                                    grad[i] += T::from_f64(2.0 * weight * norm * d);
                                    grad[j] -= T::from_f64(2.0 * weight * norm * d);
                                }
                            }
                        }
                    }
                }
            }
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn hexplane_gradients_match_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let mut hp: HexPlane<f64> = HexPlane::new(3, &[(4, 3), (6, 5)], &mut rng);
        // Make the time planes non-trivial too.
        for v in hp.data.iter_mut() {
            *v += rng.gen_range(-0.2..0.2);
        }
        let n = 120;
        let coords: Vec<f64> = (0..4 * n).map(|i| ((i * 7919) % 1000) as f64 / 1000.0 + 1.234e-4).collect();
        let wts: Vec<f64> = (0..n * hp.n_out()).map(|i| ((i * 31) % 17) as f64 / 17.0 - 0.5).collect();
        let loss = |hp: &HexPlane<f64>, c: &[f64]| {
            let mut o = vec![0.0; n * hp.n_out()];
            hp.forward(c, &mut o);
            o.iter().zip(&wts).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut grad = vec![0.0; hp.data.len()];
        let mut dc = vec![0.0; 4 * n];
        hp.backward(&coords, &wts, &mut grad, Some(&mut dc));
        let with_data = |d: &[f64]| HexPlane { data: d.to_vec(), ..hp.clone() };
        crate::fd::check("data", &hp.data, &grad, (0..hp.data.len()).step_by(7), |d| loss(&with_data(d), &coords));
        crate::fd::check("coord", &coords, &dc, 0..4 * n, |p| loss(&hp, p));
        // TV gradient (its own, tighter absolute tolerance).
        let h = 1e-6;
        let mut g = vec![0.0; hp.data.len()];
        hp.tv(&mut g, 0.7);
        for i in (0..hp.data.len()).step_by(11) {
            let mut p = hp.clone();
            p.data[i] += h;
            let mut q = hp.clone();
            q.data[i] -= h;
            let mut dummy = vec![0.0; hp.data.len()];
            let fd = (p.tv(&mut dummy, 0.7) - q.tv(&mut dummy.clone(), 0.7)) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-6, "tv[{i}]");
        }
    }

    #[test]
    fn initial_encoding_is_time_invariant() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(6);
        let hp: HexPlane<f64> = HexPlane::new(4, &[(8, 5)], &mut rng);
        let mut a = vec![0.0; 4];
        let mut b = vec![0.0; 4];
        hp.forward(&[0.3, 0.6, 0.2, 0.1], &mut a);
        hp.forward(&[0.3, 0.6, 0.2, 0.9], &mut b);
        assert_eq!(a, b);
    }
}
