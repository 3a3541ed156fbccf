//! Feature grids: multi-resolution 2-D grids (bilinear, border padding, pixel-centre
//! convention of grid_sample with align_corners=False; levels concatenated) and 1-D grids
//! (linear, end points on the first and last cells). Backward scatters into the grid values
//! through per-chunk accumulators reduced in a fixed order, and optionally returns the gradient
//! with respect to the query coordinates.

use crate::scalar::Real;
use crate::scratch::Scratch;
use crate::BLOCK;
use rand::Rng;
use rayon::prelude::*;

/// Points whose taps `BatchTaps` computes together.
const TB: usize = 16;

/// Bilinear taps of up to TB points on one level, computed together so that the arithmetic
/// vectorises across points: four cell indices and weights per point, the fractions (fx, fy),
/// and whether each axis lies inside the cell centres (a clamped axis has no coordinate
/// gradient).
struct BatchTaps {
    idx: [[usize; 4]; TB],
    w: [[f64; 4]; TB],
    f: [(f64, f64); TB],
    live: [(bool, bool); TB],
}

impl Default for BatchTaps {
    fn default() -> Self {
        BatchTaps { idx: [[0; 4]; TB], w: [[0.0; 4]; TB], f: [(0.0, 0.0); TB], live: [(false, false); TB] }
    }
}

impl BatchTaps {
    #[inline(always)]
    fn compute<T: Real>(&mut self, uv: &[T], w: usize, h: usize) {
        let np = uv.len() / 2;
        let (wf, hf, hx, hy) = (w as f64, h as f64, (w - 1) as f64, (h - 1) as f64);
        let (mut xi, mut yi) = ([0i32; TB], [0i32; TB]);
        for p in 0..np {
            // Border padding: clamp to the outer cell centres.
            let (xr, yr) = (uv[2 * p].to_f64() * wf - 0.5, uv[2 * p + 1].to_f64() * hf - 0.5);
            self.live[p] = (xr > 0.0 && xr < hx, yr > 0.0 && yr < hy);
            let (x, y) = (xr.clamp(0.0, hx), yr.clamp(0.0, hy));
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            self.f[p] = (fx, fy);
            self.w[p] = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
            xi[p] = x0 as i32;
            yi[p] = y0 as i32;
        }
        for p in 0..np {
            let (x0, y0) = (xi[p] as usize, yi[p] as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            self.idx[p] = [y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1];
        }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Level {
    pub w: usize,
    pub h: usize,
    pub offset: usize,
}

/// Multi-resolution 2-D grid with `c` channels per level; output n x (levels * c).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MultiGrid2D<T> {
    pub levels: Vec<Level>,
    pub c: usize,
    /// Level by level, each h x w x c.
    pub data: Vec<T>,
}

impl<T: Real> MultiGrid2D<T> {
    /// Levels of the given sizes, values uniform in [-init, init] (MAtCha: 1e-4).
    pub fn new(sizes: &[(usize, usize)], c: usize, init: f64, rng: &mut impl Rng) -> MultiGrid2D<T> {
        let mut levels = Vec::new();
        let mut off = 0;
        for &(w, h) in sizes {
            let (w, h) = (w.max(2), h.max(2));
            levels.push(Level { w, h, offset: off });
            off += w * h * c;
        }
        let data = (0..off).map(|_| T::from_f64(rng.gen_range(-init..=init))).collect();
        MultiGrid2D { levels, c, data }
    }

    pub fn n_out(&self) -> usize {
        self.levels.len() * self.c
    }

    /// uv: n x 2 in [0, 1] (image-normalised); out: n x n_out.
    pub fn forward(&self, uv: &[T], out: &mut [T]) {
        let no = self.n_out();
        out.par_chunks_mut(BLOCK * no).enumerate().for_each(|(bi, o)| {
            let p0 = bi * BLOCK;
            self.encode_points(&uv[2 * p0..2 * (p0 + o.len() / no)], o);
        });
    }

    /// Features of the points `uv` (np x 2) into `out` (np x n_out). The taps of TB points are
    /// computed together (`BatchTaps`, vectorisable), then the c-wide cells blended per point.
    pub(crate) fn encode_points(&self, uv: &[T], out: &mut [T]) {
        let (c, no) = (self.c, self.n_out());
        let mut t = BatchTaps::default();
        for (uvb, ob) in uv.chunks(2 * TB).zip(out.chunks_mut(TB * no)) {
            let np = uvb.len() / 2;
            for (li, lv) in self.levels.iter().enumerate() {
                t.compute(uvb, lv.w, lv.h);
                let data = &self.data[lv.offset..];
                for p in 0..np {
                    // Channels are contiguous: four c-wide rows, blended in T (vectorises).
                    let cell = |k: usize| &data[t.idx[p][k] * c..(t.idx[p][k] + 1) * c];
                    let (d0, d1, d2, d3) = (cell(0), cell(1), cell(2), cell(3));
                    let w = t.w[p].map(T::from_f64);
                    for (ch, o) in ob[p * no + li * c..p * no + (li + 1) * c].iter_mut().enumerate() {
                        *o = w[0] * d0[ch] + w[1] * d1[ch] + w[2] * d2[ch] + w[3] * d3[ch];
                    }
                }
            }
        }
    }

    /// Scatters one point's output gradient `g` (n_out values) into `acc` (data-shaped).
    #[inline]
    pub(crate) fn scatter_point(&self, u: T, v: T, g: &[T], acc: &mut [T]) {
        self.scatter_points(&[u, v], g, acc);
    }

    /// Scatters the output gradients `g` (np x n_out) of the points `uv` into `acc`. Levels own
    /// disjoint parts of `acc`, so going level by level keeps every sum in point order (the
    /// same result as one point at a time).
    pub(crate) fn scatter_points(&self, uv: &[T], g: &[T], acc: &mut [T]) {
        let (c, no) = (self.c, self.n_out());
        let mut t = BatchTaps::default();
        for (uvb, gb) in uv.chunks(2 * TB).zip(g.chunks(TB * no)) {
            for (li, lv) in self.levels.iter().enumerate() {
                t.compute(uvb, lv.w, lv.h);
                let al = &mut acc[lv.offset..];
                for p in 0..uvb.len() / 2 {
                    let gl = &gb[p * no + li * c..p * no + (li + 1) * c];
                    for k in 0..4 {
                        let wk = T::from_f64(t.w[p][k]);
                        let base = t.idx[p][k] * c;
                        for (a, &gc) in al[base..base + c].iter_mut().zip(gl) {
                            *a += wk * gc;
                        }
                    }
                }
            }
        }
    }

    /// Accumulates dL/d(data) into `grad` (same length as data); writes dL/d(uv) when given.
    pub fn backward(&self, uv: &[T], dout: &[T], grad: &mut [T], duv: Option<&mut [T]>) {
        let no = self.n_out();
        let c = self.c;
        Scratch::default().scatter_reduce(self.data.len(), uv.len() / 2, grad, |p, acc| {
            self.scatter_point(uv[2 * p], uv[2 * p + 1], &dout[p * no..(p + 1) * no], acc)
        });
        if let Some(duv) = duv {
            duv.par_chunks_mut(2 * TB).enumerate().for_each(|(bi, d)| {
                let p0 = bi * TB;
                let np = d.len() / 2;
                let mut guv = [(0.0, 0.0); TB];
                let mut t = BatchTaps::default();
                for (li, lv) in self.levels.iter().enumerate() {
                    t.compute(&uv[2 * p0..2 * (p0 + np)], lv.w, lv.h);
                    for (q, (gu, gv)) in guv[..np].iter_mut().enumerate() {
                        let (fx, fy) = t.f[q];
                        for ch in 0..c {
                            let g = dout[(p0 + q) * no + li * c + ch].to_f64();
                            let val = |k: usize| self.data[lv.offset + t.idx[q][k] * c + ch].to_f64();
                            let (a, b, cc, dd) = (val(0), val(1), val(2), val(3));
                            if t.live[q].0 {
                                *gu += g * ((b - a) * (1.0 - fy) + (dd - cc) * fy) * lv.w as f64;
                            }
                            if t.live[q].1 {
                                *gv += g * ((cc - a) * (1.0 - fx) + (dd - b) * fx) * lv.h as f64;
                            }
                        }
                    }
                }
                for (q, &(gu, gv)) in guv[..np].iter().enumerate() {
                    d[2 * q] = T::from_f64(gu);
                    d[2 * q + 1] = T::from_f64(gv);
                }
            });
        }
    }
}

/// 1-D grid of n cells x c channels; u in [0, 1] maps to cell u * (n - 1), clamped.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Grid1D<T> {
    pub n: usize,
    pub c: usize,
    pub data: Vec<T>,
}

/// The two taps of linear interpolation at u in [0, 1] over n samples (align_corners): the
/// indices, the weight of the second, and whether u is inside (clamped ends have no gradient).
pub(crate) fn linear_tap(u: f64, n: usize) -> (usize, usize, f64, bool) {
    let x = u * (n - 1) as f64;
    if x <= 0.0 {
        return (0, 0, 0.0, false);
    }
    if x >= (n - 1) as f64 {
        return (n - 1, n - 1, 0.0, false);
    }
    let i = x.floor() as usize;
    (i, i + 1, x - i as f64, true)
}

impl<T: Real> Grid1D<T> {
    pub fn new(n: usize, c: usize, init: f64, rng: &mut impl Rng) -> Grid1D<T> {
        Grid1D { n: n.max(2), c, data: (0..n.max(2) * c).map(|_| T::from_f64(rng.gen_range(-init..=init))).collect() }
    }

    /// Adds the features at u (n values) into out (n x c), so it can be summed with a 2-D
    /// encoding of the same width.
    pub fn forward_add(&self, u: &[T], out: &mut [T]) {
        let c = self.c;
        out.par_chunks_mut(BLOCK * c).enumerate().for_each(|(bi, o)| {
            for (r, orow) in o.chunks_mut(c).enumerate() {
                self.add_point(u[bi * BLOCK + r], orow);
            }
        });
    }

    /// Adds the features at u into `orow` (c values).
    #[inline]
    pub(crate) fn add_point(&self, u: T, orow: &mut [T]) {
        let c = self.c;
        let (i0, i1, f, _) = linear_tap(u.to_f64(), self.n);
        let (w0, w1) = (T::from_f64(1.0 - f), T::from_f64(f));
        let (d0, d1) = (&self.data[i0 * c..(i0 + 1) * c], &self.data[i1 * c..(i1 + 1) * c]);
        for (ch, o) in orow[..c].iter_mut().enumerate() {
            *o += w0 * d0[ch] + w1 * d1[ch];
        }
    }

    /// Scatters one point's output gradient `g` (c values) into `acc` (data-shaped).
    #[inline]
    pub(crate) fn scatter_point(&self, u: T, g: &[T], acc: &mut [T]) {
        let c = self.c;
        let (i0, i1, f, _) = linear_tap(u.to_f64(), self.n);
        let (w0, w1) = (T::from_f64(1.0 - f), T::from_f64(f));
        let (a0, a1) = (i0 * c, i1 * c);
        for (ch, &gc) in g[..c].iter().enumerate() {
            acc[a0 + ch] += w0 * gc;
            acc[a1 + ch] += w1 * gc;
        }
    }

    /// Accumulates dL/d(data); writes dL/du when given.
    pub fn backward(&self, u: &[T], dout: &[T], grad: &mut [T], du: Option<&mut [T]>) {
        let c = self.c;
        Scratch::default()
            .scatter_reduce(self.data.len(), u.len(), grad, |p, acc| self.scatter_point(u[p], &dout[p * c..(p + 1) * c], acc));
        if let Some(du) = du {
            du.par_iter_mut().enumerate().for_each(|(p, d)| {
                let (i0, i1, _, live) = linear_tap(u[p].to_f64(), self.n);
                let mut s = 0.0;
                if live {
                    for ch in 0..c {
                        s += dout[p * c + ch].to_f64()
                            * (self.data[i1 * c + ch].to_f64() - self.data[i0 * c + ch].to_f64())
                            * (self.n - 1) as f64;
                    }
                }
                *d = T::from_f64(s);
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn grid2d_gradients_match_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let g: MultiGrid2D<f64> = MultiGrid2D::new(&[(3, 2), (7, 5)], 3, 1.0, &mut rng);
        let n = 300;
        // Includes points outside [0, 1] (border padding) and near cell edges.
        // The offset keeps samples off cell boundaries, where the interpolant has kinks.
        let uv: Vec<f64> = (0..2 * n).map(|i| ((i * 7919) % 1200) as f64 / 1000.0 - 0.1 + 1.234e-4).collect();
        let wts: Vec<f64> = (0..n * g.n_out()).map(|i| ((i * 31) % 17) as f64 / 17.0 - 0.5).collect();
        let loss = |g: &MultiGrid2D<f64>, uv: &[f64]| {
            let mut o = vec![0.0; n * g.n_out()];
            g.forward(uv, &mut o);
            o.iter().zip(&wts).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut grad = vec![0.0; g.data.len()];
        let mut duv = vec![0.0; 2 * n];
        g.backward(&uv, &wts, &mut grad, Some(&mut duv));
        let with_data = |d: &[f64]| MultiGrid2D { data: d.to_vec(), ..g.clone() };
        crate::fd::check("data", &g.data, &grad, (0..g.data.len()).step_by(5), |d| loss(&with_data(d), &uv));
        crate::fd::check("uv", &uv, &duv, 0..2 * n, |p| loss(&g, p));
    }

    #[test]
    fn grid2d_interpolates_pixel_centres_exactly() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
        let g: MultiGrid2D<f64> = MultiGrid2D::new(&[(4, 3)], 1, 1.0, &mut rng);
        // Cell (x=2, y=1) has its centre at u = 2.5/4, v = 1.5/3.
        let mut o = [0.0];
        g.forward(&[2.5 / 4.0, 1.5 / 3.0], &mut o);
        assert!((o[0] - g.data[4 + 2]).abs() < 1e-12);
    }

    #[test]
    fn batched_lookups_match_bilinear_interpolation_with_border_padding() {
        // 37 points (three batches of taps, the last partial), some outside [0, 1].
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        let g: MultiGrid2D<f64> = MultiGrid2D::new(&[(5, 4), (9, 7)], 2, 1.0, &mut rng);
        let n = 37;
        let uv: Vec<f64> = (0..2 * n).map(|_| rng.gen_range(-0.2..1.2)).collect();
        let mut out = vec![0.0; n * g.n_out()];
        g.forward(&uv, &mut out);
        for p in 0..n {
            for (li, lv) in g.levels.iter().enumerate() {
                let x = (uv[2 * p] * lv.w as f64 - 0.5).clamp(0.0, (lv.w - 1) as f64);
                let y = (uv[2 * p + 1] * lv.h as f64 - 0.5).clamp(0.0, (lv.h - 1) as f64);
                let at = |xx: usize, yy: usize, ch: usize| g.data[lv.offset + (yy.min(lv.h - 1) * lv.w + xx.min(lv.w - 1)) * g.c + ch];
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                for ch in 0..g.c {
                    let want = (1.0 - fy) * ((1.0 - fx) * at(x0, y0, ch) + fx * at(x0 + 1, y0, ch))
                        + fy * ((1.0 - fx) * at(x0, y0 + 1, ch) + fx * at(x0 + 1, y0 + 1, ch));
                    let got = out[p * g.n_out() + li * g.c + ch];
                    assert!((got - want).abs() < 1e-12, "point {p} level {li} ch {ch}: {got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn grid1d_gradients_match_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
        let g: Grid1D<f64> = Grid1D::new(9, 4, 1.0, &mut rng);
        let n = 100;
        let u: Vec<f64> = (0..n).map(|i| i as f64 / 90.0 - 0.03).collect();
        let wts: Vec<f64> = (0..n * 4).map(|i| ((i * 13) % 7) as f64 - 3.0).collect();
        let loss = |g: &Grid1D<f64>, u: &[f64]| {
            let mut o = vec![0.5; n * 4];
            g.forward_add(u, &mut o);
            o.iter().zip(&wts).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut grad = vec![0.0; g.data.len()];
        let mut du = vec![0.0; n];
        g.backward(&u, &wts, &mut grad, Some(&mut du));
        let with_data = |d: &[f64]| Grid1D { data: d.to_vec(), ..g.clone() };
        crate::fd::check("data", &g.data, &grad, 0..g.data.len(), |d| loss(&with_data(d), &u));
        crate::fd::check("u", &u, &du, 0..n, |p| loss(&g, p));
    }
}
