//! MLP with ReLU hidden layers and optional ResField residual weights per layer
//! (paper eq. 5-7: W_t = W + sum_r c_t[r] M[r], c: frames x R, M: R x (out*in), looked up by
//! frame). Forward for a batch of points that share one frame; backward takes dL/d(output)
//! and accumulates gradients for W, b, c, M and optionally returns dL/d(input).

use crate::gemm_thin as thin;
use crate::scalar::{Epilogue, Real};
use crate::BLOCK;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Which layers carry ResField residuals and with what rank.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ResFieldConfig {
    /// Rank R of the factorisation (paper: 8; public code: 4).
    pub rank: usize,
    /// Number of frames T (one coefficient vector c_t per frame).
    pub frames: usize,
    /// Indices of the weight matrices that get residuals (paper: the hidden layers).
    pub layers: Vec<usize>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Res<T> {
    pub rank: usize,
    pub frames: usize,
    /// frames x rank.
    pub c: Vec<T>,
    /// rank x (out * in), each slice row-major like W.
    pub m: Vec<T>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mlp<T> {
    /// [in, hidden..., out].
    pub dims: Vec<usize>,
    /// Layer l: dims[l+1] x dims[l], row-major.
    pub w: Vec<Vec<T>>,
    pub b: Vec<Vec<T>>,
    pub res: Vec<Option<Res<T>>>,
}

/// Gradients with the parameters' shapes (c and m zero-sized where a layer has no residual).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MlpGrad<T> {
    pub w: Vec<Vec<T>>,
    pub b: Vec<Vec<T>>,
    pub c: Vec<Vec<T>>,
    pub m: Vec<Vec<T>>,
}

impl<T: Real> MlpGrad<T> {
    pub fn zero(&mut self) {
        for v in self.w.iter_mut().chain(&mut self.b).chain(&mut self.c).chain(&mut self.m) {
            v.iter_mut().for_each(|x| *x = T::ZERO);
        }
    }
}

/// Reusable buffers: effective weights and activations of the last forward.
#[derive(Clone, Debug, Default)]
pub struct MlpCache<T> {
    n: usize,
    frame: usize,
    wt: Vec<Vec<T>>,
    /// The effective weights transposed (fi x fo): the forward product's B, read in place.
    wtt: Vec<Vec<T>>,
    /// acts[l] = output of layer l-1 (post-ReLU for hidden layers); acts[0] unused.
    acts: Vec<Vec<T>>,
    /// Per super-chunk weight/bias gradient accumulators, reduced in a fixed order.
    acc_w: Vec<Vec<Vec<T>>>,
    acc_b: Vec<Vec<Vec<T>>>,
    delta: Vec<(Vec<T>, Vec<T>)>,
}

/// Number of super-chunks the backward reduction is split into (fixed for determinism).
const CHUNKS: usize = 16;

impl<T: Real> Mlp<T> {
    /// Xavier-normal weights with gain sqrt(2) (MAtCha), zero biases, ResField c and M drawn
    /// from 0.01 * N(0, 1) (ResFields).
    pub fn new(dims: &[usize], res: Option<&ResFieldConfig>, rng: &mut impl Rng) -> Mlp<T> {
        let nl = dims.len() - 1;
        let mut w = Vec::new();
        let mut b = Vec::new();
        let mut rs = Vec::new();
        for l in 0..nl {
            let (fi, fo) = (dims[l], dims[l + 1]);
            let std = 2f64.sqrt() * (2.0 / (fi + fo) as f64).sqrt();
            w.push(
                (0..fi * fo)
                    .map(|_| T::from_f64(std * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng)))
                    .collect::<Vec<_>>(),
            );
            b.push(vec![T::ZERO; fo]);
            rs.push(res.filter(|r| r.layers.contains(&l) && r.rank > 0).map(|r| {
                let mut g = || T::from_f64(0.01 * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng));
                Res {
                    rank: r.rank,
                    frames: r.frames,
                    c: (0..r.frames * r.rank).map(|_| g()).collect(),
                    m: (0..r.rank * fi * fo).map(|_| g()).collect(),
                }
            }));
        }
        Mlp { dims: dims.to_vec(), w, b, res: rs }
    }

    pub fn n_in(&self) -> usize {
        self.dims[0]
    }

    pub fn n_out(&self) -> usize {
        *self.dims.last().unwrap()
    }

    pub fn zero_grad(&self) -> MlpGrad<T> {
        MlpGrad {
            w: self.w.iter().map(|v| vec![T::ZERO; v.len()]).collect(),
            b: self.b.iter().map(|v| vec![T::ZERO; v.len()]).collect(),
            c: self.res.iter().map(|r| vec![T::ZERO; r.as_ref().map_or(0, |r| r.c.len())]).collect(),
            m: self.res.iter().map(|r| vec![T::ZERO; r.as_ref().map_or(0, |r| r.m.len())]).collect(),
        }
    }

    /// Multiply-adds of one forward + backward per point (for GFLOP/s reports).
    pub fn flops_per_point(&self) -> f64 {
        let macs: usize = (0..self.dims.len() - 1).map(|l| self.dims[l] * self.dims[l + 1]).sum();
        // forward 1 GEMM, backward 2 GEMMs (dX and dW), 2 flops per MAC
        6.0 * macs as f64
    }

    fn effective_weights(&self, frame: usize, out: &mut Vec<Vec<T>>) {
        out.resize(self.w.len(), Vec::new());
        for (l, wt) in out.iter_mut().enumerate() {
            wt.clear();
            wt.extend_from_slice(&self.w[l]);
            if let Some(r) = &self.res[l] {
                assert!(frame < r.frames, "frame {frame} out of the ResField's {} frames", r.frames);
                let sz = wt.len();
                for k in 0..r.rank {
                    let ck = r.c[frame * r.rank + k];
                    for (a, &m) in wt.iter_mut().zip(&r.m[k * sz..(k + 1) * sz]) {
                        *a += ck * m;
                    }
                }
            }
        }
    }

    /// Forward for `n` points (inputs row-major n x in) at `frame`; returns n x out.
    pub fn forward<'c>(&self, x: &[T], n: usize, frame: usize, cache: &'c mut MlpCache<T>) -> &'c [T] {
        let nl = self.w.len();
        assert_eq!(x.len(), n * self.dims[0]);
        self.effective_weights(frame, &mut cache.wt);
        cache.wtt.resize(nl, Vec::new());
        for (l, t) in cache.wtt.iter_mut().enumerate() {
            let (fi, fo) = (self.dims[l], self.dims[l + 1]);
            t.resize(fi * fo, T::ZERO);
            for o in 0..fo {
                for i in 0..fi {
                    t[i * fo + o] = cache.wt[l][o * fi + i];
                }
            }
        }
        cache.n = n;
        cache.frame = frame;
        cache.acts.resize(nl + 1, Vec::new());
        for l in 1..=nl {
            cache.acts[l].resize(n * self.dims[l], T::ZERO);
        }
        let dims = &self.dims;
        let wt = &cache.wt;
        let wtt = &cache.wtt;
        let b = &self.b;
        // Split every activation buffer into per-block row ranges.
        let mut iters: Vec<_> = cache.acts[1..].iter_mut().zip(&dims[1..]).map(|(a, &d)| a.chunks_mut(BLOCK * d)).collect();
        let nb = n.div_ceil(BLOCK);
        let blocks: Vec<Vec<&mut [T]>> = (0..nb).map(|_| iters.iter_mut().map(|it| it.next().unwrap()).collect()).collect();
        blocks.into_par_iter().enumerate().for_each(|(bi, mut bufs)| {
            let r0 = bi * BLOCK;
            let rows = (n - r0).min(BLOCK);
            for l in 0..nl {
                let (fi, fo) = (dims[l], dims[l + 1]);
                let (prev, rest) = bufs.split_at_mut(l);
                let out = &mut rest[0][..rows * fo];
                let inp: &[T] = if l == 0 { &x[r0 * fi..(r0 + rows) * fi] } else { &prev[l - 1][..rows * fi] };
                // out = relu(inp W^T + b) (no ReLU on the output layer)
                if fo < thin::MAX_WIDTH {
                    thin::forward(inp, rows, fi, &wt[l], &b[l], fo, l + 1 < nl, out);
                } else {
                    T::gemm_fused(
                        rows,
                        fi,
                        fo,
                        inp,
                        fi as isize,
                        1,
                        &wtt[l],
                        fo as isize,
                        1,
                        Epilogue::BiasRelu { bias: &b[l], relu: l + 1 < nl },
                        out,
                        fo,
                    );
                }
            }
        });
        &cache.acts[nl]
    }

    /// Backward of the last forward. `x` must be the same input; `dy` is dL/d(output), n x out.
    /// Accumulates into `grad`; writes dL/dx into `dx` when given.
    pub fn backward(&self, x: &[T], dy: &[T], cache: &mut MlpCache<T>, grad: &mut MlpGrad<T>, dx: Option<&mut [T]>) {
        let n = cache.n;
        let nl = self.w.len();
        let dims = &self.dims;
        assert_eq!(dy.len(), n * dims[nl]);
        let maxw = *dims.iter().max().unwrap();
        cache.acc_w.resize(CHUNKS, Vec::new());
        cache.acc_b.resize(CHUNKS, Vec::new());
        cache.delta.resize(CHUNKS, (Vec::new(), Vec::new()));
        for c in 0..CHUNKS {
            cache.acc_w[c].resize(nl, Vec::new());
            cache.acc_b[c].resize(nl, Vec::new());
            for l in 0..nl {
                cache.acc_w[c][l].clear();
                cache.acc_w[c][l].resize(dims[l] * dims[l + 1], T::ZERO);
                cache.acc_b[c][l].clear();
                cache.acc_b[c][l].resize(dims[l + 1], T::ZERO);
            }
            cache.delta[c].0.resize(BLOCK * maxw, T::ZERO);
            cache.delta[c].1.resize(BLOCK * maxw, T::ZERO);
        }
        // Super-chunk c covers blocks [c*bpc, (c+1)*bpc).
        let nb = n.div_ceil(BLOCK);
        let bpc = nb.div_ceil(CHUNKS).max(1);
        let fi0 = dims[0];
        let dx_chunks: Vec<Option<&mut [T]>> = match dx {
            Some(d) => {
                assert_eq!(d.len(), n * fi0);
                let mut v: Vec<Option<&mut [T]>> = d.chunks_mut(bpc * BLOCK * fi0).map(Some).collect();
                v.resize_with(CHUNKS, || None);
                v
            }
            None => (0..CHUNKS).map(|_| None).collect(),
        };
        let wt = &cache.wt;
        let acts = &cache.acts;
        cache
            .acc_w
            .par_iter_mut()
            .zip(cache.acc_b.par_iter_mut())
            .zip(cache.delta.par_iter_mut())
            .zip(dx_chunks.into_par_iter())
            .enumerate()
            .for_each(|(c, (((aw, ab), (da, db)), mut dxc))| {
                for bi in c * bpc..((c + 1) * bpc).min(nb) {
                    let r0 = bi * BLOCK;
                    let rows = (n - r0).min(BLOCK);
                    let (mut cur, mut nxt) = (&mut *da, &mut *db);
                    let fo_last = dims[nl];
                    cur[..rows * fo_last].copy_from_slice(&dy[r0 * fo_last..(r0 + rows) * fo_last]);
                    for l in (0..nl).rev() {
                        let (fi, fo) = (dims[l], dims[l + 1]);
                        let inp: &[T] = if l == 0 { &x[r0 * fi..(r0 + rows) * fi] } else { &acts[l][r0 * fi..(r0 + rows) * fi] };
                        let d = &cur[..rows * fo];
                        // dW += d^T inp   (fo x rows) (rows x fi)
                        if fo < thin::MAX_WIDTH {
                            thin::weight_grad(d, rows, fo, inp, fi, &mut aw[l]);
                        } else {
                            T::gemm(fo, rows, fi, T::ONE, d, 1, fo as isize, inp, fi as isize, 1, T::ONE, &mut aw[l], fi as isize, 1);
                        }
                        for r in 0..rows {
                            for (a, &v) in ab[l].iter_mut().zip(&d[r * fo..(r + 1) * fo]) {
                                *a += v;
                            }
                        }
                        if l == 0 && dxc.is_none() {
                            break;
                        }
                        // d_prev = d W   (rows x fo)(fo x fi)
                        let dp = &mut nxt[..rows * fi];
                        // ReLU below the output: gradient passes where the activation was positive.
                        let act = (l > 0).then(|| &acts[l][r0 * fi..(r0 + rows) * fi]);
                        if fo < thin::MAX_WIDTH {
                            thin::input_grad(d, rows, fo, &wt[l], fi, act, dp);
                        } else if let Some(act) = act {
                            T::gemm_fused(rows, fo, fi, d, fo as isize, 1, &wt[l], fi as isize, 1, Epilogue::ReluMask { act }, dp, fi);
                        } else {
                            T::gemm(rows, fo, fi, T::ONE, d, fo as isize, 1, &wt[l], fi as isize, 1, T::ZERO, dp, fi as isize, 1);
                        }
                        if let (0, Some(dxs)) = (l, dxc.as_deref_mut()) {
                            let off = (r0 - c * bpc * BLOCK) * fi;
                            dxs[off..off + rows * fi].copy_from_slice(dp);
                        }
                        std::mem::swap(&mut cur, &mut nxt);
                    }
                }
            });
        // Ordered reduction, then the ResField chain rule.
        let frame = cache.frame;
        for l in 0..nl {
            let sz = dims[l] * dims[l + 1];
            let mut dwt = vec![T::ZERO; sz];
            for c in 0..CHUNKS {
                for (a, &v) in dwt.iter_mut().zip(&cache.acc_w[c][l]) {
                    *a += v;
                }
                for (a, &v) in grad.b[l].iter_mut().zip(&cache.acc_b[c][l]) {
                    *a += v;
                }
            }
            for (a, &v) in grad.w[l].iter_mut().zip(&dwt) {
                *a += v;
            }
            if let Some(r) = &self.res[l] {
                for k in 0..r.rank {
                    let mk = &r.m[k * sz..(k + 1) * sz];
                    let dot: T = mk.iter().zip(&dwt).map(|(&a, &b)| a * b).sum();
                    grad.c[l][frame * r.rank + k] += dot;
                    let ck = r.c[frame * r.rank + k];
                    for (g, &v) in grad.m[l][k * sz..(k + 1) * sz].iter_mut().zip(&dwt) {
                        *g += ck * v;
                    }
                }
            }
        }
    }

    /// Parameter tensors and their gradients in a fixed order (w, b, then c, m per layer),
    /// with a group tag: 0 = weights/biases, 1 = ResField.
    pub fn tensors<'a>(&'a mut self, g: &'a MlpGrad<T>) -> Vec<(&'a mut [T], &'a [T], usize)> {
        let mut out: Vec<(&'a mut [T], &'a [T], usize)> = Vec::new();
        for (w, gw) in self.w.iter_mut().zip(&g.w) {
            out.push((w.as_mut_slice(), gw.as_slice(), 0));
        }
        for (b, gb) in self.b.iter_mut().zip(&g.b) {
            out.push((b.as_mut_slice(), gb.as_slice(), 0));
        }
        for ((r, gc), gm) in self.res.iter_mut().zip(&g.c).zip(&g.m) {
            if let Some(r) = r {
                out.push((r.c.as_mut_slice(), gc.as_slice(), 1));
                out.push((r.m.as_mut_slice(), gm.as_slice(), 1));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn loss(m: &Mlp<f64>, x: &[f64], n: usize, frame: usize, wts: &[f64]) -> f64 {
        let mut c = MlpCache::default();
        m.forward(x, n, frame, &mut c).iter().zip(wts).map(|(a, b)| a * b).sum()
    }

    fn rel_err(a: f64, b: f64) -> f64 {
        (a - b).abs() / (a.abs().max(b.abs()).max(1e-6))
    }

    #[test]
    fn gradients_match_finite_differences() {
        // Narrow layers (the `gemm_thin` loops) and layers of 16 or more (GEMM) with a thin output.
        check_mlp_gradients(&[5, 7, 6, 6, 2]);
        check_mlp_gradients(&[5, 20, 17, 18, 2]);
    }

    fn check_mlp_gradients(dims: &[usize]) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let cfg = ResFieldConfig { rank: 3, frames: 4, layers: vec![1, 2] };
        let mut m: Mlp<f64> = Mlp::new(dims, Some(&cfg), &mut rng);
        // ResField init is tiny; enlarge so its gradients are well conditioned.
        for r in m.res.iter_mut().flatten() {
            r.c.iter_mut().for_each(|v| *v *= 30.0);
            r.m.iter_mut().for_each(|v| *v *= 30.0);
        }
        m.b.iter_mut().flatten().enumerate().for_each(|(i, v)| *v = 0.05 * (i as f64).sin());
        // Enough points to span several blocks and super-chunks.
        let n = 2 * BLOCK + 37;
        let (ni, no) = (dims[0], dims[dims.len() - 1]);
        let x: Vec<f64> = (0..n * ni).map(|i| ((i * 7919 % 1000) as f64 / 500.0) - 1.0).collect();
        let wts: Vec<f64> = (0..n * no).map(|i| ((i * 104729 % 997) as f64 / 997.0) - 0.5).collect();
        let frame = 2;
        let mut cache = MlpCache::default();
        m.forward(&x, n, frame, &mut cache);
        let mut g = m.zero_grad();
        let mut dx = vec![0.0; n * ni];
        m.backward(&x, &wts, &mut cache, &mut g, Some(&mut dx));
        // h = 1e-5: the loss sums ~4,000 outputs of order 1, so its rounding (~1e-14) over 2h stays
        // near 1e-9, below 1e-4 of the smallest gradients checked; the O(h^2) truncation is smaller.
        let h = 1e-5;
        let check = |name: &str, analytic: f64, plus: f64, minus: f64| {
            let fd = (plus - minus) / (2.0 * h);
            assert!(rel_err(analytic, fd) < 1e-4, "{name}: analytic {analytic} vs fd {fd}");
        };
        for l in 0..m.w.len() {
            for &i in &[0, m.w[l].len() / 2, m.w[l].len() - 1] {
                let mut p = m.clone();
                p.w[l][i] += h;
                let mut q = m.clone();
                q.w[l][i] -= h;
                check(&format!("w[{l}][{i}]"), g.w[l][i], loss(&p, &x, n, frame, &wts), loss(&q, &x, n, frame, &wts));
            }
            for i in 0..m.b[l].len().min(3) {
                let mut p = m.clone();
                p.b[l][i] += h;
                let mut q = m.clone();
                q.b[l][i] -= h;
                check(&format!("b[{l}][{i}]"), g.b[l][i], loss(&p, &x, n, frame, &wts), loss(&q, &x, n, frame, &wts));
            }
            if m.res[l].is_some() {
                for &i in &[frame * 3, frame * 3 + 2] {
                    let mut p = m.clone();
                    p.res[l].as_mut().unwrap().c[i] += h;
                    let mut q = m.clone();
                    q.res[l].as_mut().unwrap().c[i] -= h;
                    check(&format!("c[{l}][{i}]"), g.c[l][i], loss(&p, &x, n, frame, &wts), loss(&q, &x, n, frame, &wts));
                }
                // Coefficients of other frames get no gradient.
                assert_eq!(g.c[l][0], 0.0);
                let len = m.res[l].as_ref().unwrap().m.len();
                for &i in &[1, len / 2, len - 2] {
                    let mut p = m.clone();
                    p.res[l].as_mut().unwrap().m[i] += h;
                    let mut q = m.clone();
                    q.res[l].as_mut().unwrap().m[i] -= h;
                    check(&format!("m[{l}][{i}]"), g.m[l][i], loss(&p, &x, n, frame, &wts), loss(&q, &x, n, frame, &wts));
                }
            }
        }
        for &i in &[0, 3, n * ni / 2, n * ni - 1] {
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            check(&format!("x[{i}]"), dx[i], loss(&m, &xp, n, frame, &wts), loss(&m, &xm, n, frame, &wts));
        }
    }

    #[test]
    fn results_do_not_depend_on_thread_count() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let cfg = ResFieldConfig { rank: 2, frames: 2, layers: vec![1] };
        let m: Mlp<f32> = Mlp::new(&[8, 16, 16, 1], Some(&cfg), &mut rng);
        let n = 5 * BLOCK + 3;
        let x: Vec<f32> = (0..n * 8).map(|i| (i as f32 * 0.013).sin()).collect();
        let dy: Vec<f32> = (0..n).map(|i| (i as f32 * 0.007).cos()).collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut c = MlpCache::default();
                let y = m.forward(&x, n, 1, &mut c).to_vec();
                let mut g = m.zero_grad();
                let mut dx = vec![0.0; n * 8];
                m.backward(&x, &dy, &mut c, &mut g, Some(&mut dx));
                (y, g, dx)
            })
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn f32_compute_agrees_with_f64_on_the_stage1_shapes() {
        // 32-64-64-64-1 with rank-8 ResField, 2 blocks + a remainder: the 64-wide products
        // take the narrow f32 kernel where the CPU has it.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(12);
        let cfg = ResFieldConfig { rank: 8, frames: 2, layers: vec![1, 2] };
        let m64: Mlp<f64> = Mlp::new(&[32, 64, 64, 64, 1], Some(&cfg), &mut rng);
        let cast = |v: &Vec<f64>| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
        let m32: Mlp<f32> = Mlp {
            dims: m64.dims.clone(),
            w: m64.w.iter().map(cast).collect(),
            b: m64.b.iter().map(cast).collect(),
            res: m64.res.iter().map(|r| r.as_ref().map(|r| Res { rank: r.rank, frames: r.frames, c: cast(&r.c), m: cast(&r.m) })).collect(),
        };
        let n = 2 * BLOCK + 37;
        let x: Vec<f64> = (0..n * 32).map(|i| (i as f64 * 0.013).sin()).collect();
        let dy: Vec<f64> = (0..n).map(|i| (i as f64 * 0.007).cos() / n as f64).collect();
        let (mut c64, mut c32) = (MlpCache::default(), MlpCache::default());
        let y64 = m64.forward(&x, n, 1, &mut c64).to_vec();
        let y32 = m32.forward(&cast(&x), n, 1, &mut c32).to_vec();
        let (mut g64, mut g32) = (m64.zero_grad(), m32.zero_grad());
        let (mut dx64, mut dx32) = (vec![0.0; n * 32], vec![0.0f32; n * 32]);
        m64.backward(&x, &dy, &mut c64, &mut g64, Some(&mut dx64));
        m32.backward(&cast(&x), &cast(&dy), &mut c32, &mut g32, Some(&mut dx32));
        // Relative to each tensor's largest entry: f32 rounding over sums of <= n terms.
        let close = |name: &str, a: &[f64], b: &[f32]| {
            let scale = a.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-30);
            let err = a.iter().zip(b).fold(0.0f64, |s, (p, q)| s.max((p - *q as f64).abs()));
            assert!(err / scale < 1e-4, "{name}: max error {:.2e} of scale {scale:.2e}", err);
        };
        close("y", &y64, &y32);
        close("dx", &dx64, &dx32);
        for l in 0..4 {
            close("w", &g64.w[l], &g32.w[l]);
            close("b", &g64.b[l], &g32.b[l]);
            close("c", &g64.c[l], &g32.c[l]);
            close("m", &g64.m[l], &g32.m[l]);
        }
    }
}
