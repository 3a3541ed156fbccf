//! Stage 1's losses between pixels and views on the device (issue 22): L_struct, SSI (both
//! variants), L_order and L_match as WGSL kernels over depth maps that stay on the device,
//! term for term as `losses::*` in f32. Per step each chart's depth is formed from its field
//! output (`depth`), every loss adds its depth gradient into the chart's resident gradient
//! (atomic f32 additions where a term scatters, gathers where it can), and `to_output` turns
//! that into the field-output gradient. Only the loss values come back, as f32 scalars in the
//! step's `LossSlots`. Sums run in device order, so values agree with the CPU to rounding.

use crate::losses::matching::Matches;
use crate::losses::order::Terms;
use crate::losses::structure::StructWeights;
use crate::losses::ViewGeom;
use glam::{DVec2, DVec3};
use std::sync::Arc;
use uf_field::gpu::LossSlots;
use uf_geom::sampling::Bilinear;
use uf_gpu::{bits, cas_add, word, Gpu, Kernel};

#[cfg(test)]
mod tests;

/// Scratch words per chart: the counts and sums a loss passes between its kernels (the WGSL
/// names each word) and, from word 16, the median's 256-bucket histogram.
const SCRATCH: usize = 16 + 256;

struct LossKernels {
    depth: Kernel,
    normals: Kernel,
    curvature: Kernel,
    dnormal: Kernel,
    structure_back: Kernel,
    ssi_hist: Kernel,
    ssi_pick: Kernel,
    ssi_stats: Kernel,
    ssi_terms: Kernel,
    ssi_grad: Kernel,
    lsq_mean: Kernel,
    lsq_cov: Kernel,
    lsq_terms: Kernel,
    lsq_grad: Kernel,
    order: Kernel,
    matching: Kernel,
    to_output: Kernel,
}

impl LossKernels {
    fn new(gpu: &Gpu) -> Result<LossKernels, String> {
        let common = include_str!("common.wgsl");
        let k = |label: &str, extra: &[String], src: &str| gpu.kernel(label, &format!("{common}\n{}\n{src}", extra.concat()), "main");
        let sums = || uf_gpu::workgroup_sum("grad", 3);
        Ok(LossKernels {
            depth: k("stage 1 depth", &[cas_add("gd", 4), cas_add("scr", 5)], include_str!("depth.wgsl"))?,
            normals: k("structure normals", &[cas_add("scr", 5)], include_str!("normals.wgsl"))?,
            curvature: k("structure curvature", &[cas_add("scr", 3)], include_str!("curvature.wgsl"))?,
            dnormal: k("structure normal gradient", &[sums()], include_str!("dnormal.wgsl"))?,
            structure_back: k("structure backward", &[sums(), cas_add("gd", 7)], include_str!("structure_back.wgsl"))?,
            ssi_hist: k("ssi histogram", &[cas_add("scr", 2)], include_str!("ssi_hist.wgsl"))?,
            ssi_pick: k("ssi radix pick", &[cas_add("scr", 1)], include_str!("ssi_pick.wgsl"))?,
            ssi_stats: k("ssi median statistics", &[cas_add("scr", 2)], include_str!("ssi_stats.wgsl"))?,
            ssi_terms: k("ssi terms", &[sums(), cas_add("scr", 4)], include_str!("ssi_terms.wgsl"))?,
            ssi_grad: k("ssi gradient", &[cas_add("gd", 4)], include_str!("ssi_grad.wgsl"))?,
            lsq_mean: k("lsq ssi mean", &[cas_add("scr", 2)], include_str!("lsq_mean.wgsl"))?,
            lsq_cov: k("lsq ssi covariance", &[cas_add("scr", 3)], include_str!("lsq_cov.wgsl"))?,
            lsq_terms: k("lsq ssi terms", &[sums(), cas_add("scr", 4)], include_str!("lsq_terms.wgsl"))?,
            lsq_grad: k("lsq ssi gradient", &[cas_add("gd", 4)], include_str!("lsq_grad.wgsl"))?,
            order: k("order", &[sums(), cas_add("gk", 5), cas_add("gj", 6)], include_str!("order.wgsl"))?,
            matching: k("matching", &[sums(), cas_add("gi", 6), cas_add("gj", 7)], include_str!("matching.wgsl"))?,
            to_output: k("output gradient", &[], include_str!("to_output.wgsl"))?,
        })
    }
}

/// A view's rays on the device: camera-space (z = 1, L_struct) and world-space (L_order,
/// L_match), as vec4.
pub(crate) struct ViewBuffers {
    w: usize,
    h: usize,
    rays: wgpu::Buffer,
    rays_world: wgpu::Buffer,
}

/// One chart's buffers in a step's batch.
pub(crate) struct ChartBuffers {
    n: usize,
    /// Its depth map (f32).
    dep: wgpu::Buffer,
    /// dL/dD, summed by the losses (f32 bits).
    pub gd: wgpu::Buffer,
    scr: wgpu::Buffer,
    /// Per pixel the depth's and the prior's normals (2 vec4), curvatures (vec2), dL/dn (vec4).
    nrm: wgpu::Buffer,
    kv: wgpu::Buffer,
    dn: wgpu::Buffer,
}

/// One match set on the device (`losses::matching::Matches` with its sampling precomputed,
/// `match_words`).
struct MatchSet {
    i: usize,
    j: usize,
    count: usize,
    data: wgpu::Buffer,
    /// c_i - c_j.
    cij: DVec3,
}

/// Per frame its match sets and L_match's normaliser (every match of the frame, as the CPU
/// counts them).
struct FrameMatches {
    sets: Vec<MatchSet>,
    total: usize,
}

/// The device losses of one Stage 1 problem: the kernels, the views' rays and the match sets.
pub(crate) struct DeviceLosses {
    gpu: Arc<Gpu>,
    k: LossKernels,
    views: Vec<ViewBuffers>,
    matches: Vec<FrameMatches>,
}

/// SSI's constants of a chart's prior D0: (median, MAD) for the paper's variant, (mean, 0)
/// for the least-squares one.
pub(crate) fn ssi_prior(kind: crate::config::SsiKind, d0: &[f64]) -> [f64; 2] {
    match kind {
        crate::config::SsiKind::MedianMad => {
            let (m, _, s) = crate::losses::ssi::median_mad(d0);
            [m, s]
        }
        crate::config::SsiKind::LeastSquares => [d0.iter().sum::<f64>() / d0.len().max(1) as f64, 0.0],
    }
}

impl DeviceLosses {
    /// Compiles the kernels and uploads every view's rays and every frame's match sets.
    pub fn new(gpu: Arc<Gpu>, geoms: &[ViewGeom], matches: &[Vec<Matches>]) -> Result<DeviceLosses, String> {
        let k = LossKernels::new(&gpu)?;
        let v4 = |v: &[DVec3]| -> Vec<f32> { v.iter().flat_map(|r| [r.x as f32, r.y as f32, r.z as f32, 0.0]).collect() };
        let views = geoms
            .iter()
            .map(|g| {
                Ok(ViewBuffers {
                    w: g.cam.width,
                    h: g.cam.height,
                    rays: gpu.upload("camera rays", &v4(&g.rays))?,
                    rays_world: gpu.upload("world rays", &v4(&g.rays_world))?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let matches = matches
            .iter()
            .map(|sets| {
                let total = sets.iter().map(|s| s.pix.len()).sum();
                let sets = sets
                    .iter()
                    .map(|s| {
                        if s.i >= geoms.len() || s.j >= geoms.len() || s.i == s.j {
                            return Err(format!("a match set between views {} and {} of {}", s.i, s.j, geoms.len()));
                        }
                        let words = match_words(geoms, s);
                        let cij = geoms[s.i].cam.center() - geoms[s.j].cam.center();
                        Ok(MatchSet { i: s.i, j: s.j, count: words.len() / 12, data: gpu.upload("matches", &words)?, cij })
                    })
                    .collect::<Result<Vec<_>, String>>()?;
                Ok(FrameMatches { sets, total })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(DeviceLosses { gpu, k, views, matches })
    }

    /// Buffers for a chart of `n` pixels.
    pub fn chart(&self, n: usize) -> Result<ChartBuffers, String> {
        let z = |label: &str, len: usize| self.gpu.zeros(label, len);
        Ok(ChartBuffers {
            n,
            dep: z("depth", n)?,
            gd: z("depth gradient", n)?,
            scr: z("loss scratch", SCRATCH)?,
            nrm: z("normals", 8 * n)?,
            kv: z("curvatures", 2 * n)?,
            dn: z("normal gradient", 4 * n)?,
        })
    }

    fn q(&self, words: &[u32]) -> Result<wgpu::Buffer, String> {
        self.gpu.upload("loss sizes", words)
    }

    /// The chart's depth from its field output `out` (`geo`: fit.wgsl's per-pixel D0, 1 / |r|,
    /// ...), its gradient and scratch zeroed.
    pub fn depth(&self, c: &ChartBuffers, out: &wgpu::Buffer, geo: &wgpu::Buffer, extent: f64) -> Result<(), String> {
        let q = self.q(&[word(c.n)?, bits(extent)])?;
        self.gpu.dispatch(&self.k.depth, &[&q, out, geo, &c.dep, &c.gd, &c.scr], uf_gpu::groups(c.n.max(SCRATCH))?);
        Ok(())
    }

    /// weight * L_struct of chart `c` seen by view `v` (`losses::structure`).
    pub fn structure(
        &self,
        v: usize,
        c: &ChartBuffers,
        geo: &wgpu::Buffer,
        w: &StructWeights,
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        let vb = &self.views[v];
        let g = uf_gpu::groups(c.n)?;
        let wh = [word(vb.w)?, word(vb.h)?];
        let q = self.q(&wh)?;
        self.gpu.dispatch(&self.k.normals, &[&q, &vb.rays, &c.dep, geo, &c.nrm, &c.scr], g);
        self.gpu.dispatch(&self.k.curvature, &[&q, &c.nrm, &c.kv, &c.scr], g);
        let s = word(slot)?;
        let q = self.q(&[wh[0], wh[1], s, bits(w.normal), bits(w.curvature), bits(weight)])?;
        self.gpu.dispatch(&self.k.dnormal, &[&q, &c.nrm, &c.kv, sums.buffer(), &c.scr, &c.dn], g);
        let q = self.q(&[wh[0], wh[1], s, bits(weight), bits(w.depth_grad)])?;
        self.gpu.dispatch(&self.k.structure_back, &[&q, &vb.rays, &c.dep, sums.buffer(), geo, &c.nrm, &c.dn, &c.gd], g);
        Ok(())
    }

    /// weight * SSI of chart `c` against its prior (`losses::ssi`, every pixel valid), with
    /// the prior's constants from [`ssi_prior`].
    #[allow(clippy::too_many_arguments)]
    pub fn ssi(
        &self,
        kind: crate::config::SsiKind,
        prior: [f64; 2],
        c: &ChartBuffers,
        geo: &wgpu::Buffer,
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        if c.n < 2 {
            return Ok(());
        }
        let (n, s) = (word(c.n)?, word(slot)?);
        let g = uf_gpu::groups(c.n)?;
        let k = &self.k;
        match kind {
            crate::config::SsiKind::MedianMad => {
                for pass in 0..4 {
                    let q = self.q(&[n, pass])?;
                    self.gpu.dispatch(&k.ssi_hist, &[&q, &c.dep, &c.scr], g);
                    self.gpu.dispatch(&k.ssi_pick, &[&q, &c.scr], 1);
                }
                let q = self.q(&[n])?;
                self.gpu.dispatch(&k.ssi_stats, &[&q, &c.dep, &c.scr], g);
                let q = self.q(&[n, s, bits(prior[0]), bits(prior[1]), bits(weight)])?;
                self.gpu.dispatch(&k.ssi_terms, &[&q, &c.dep, geo, sums.buffer(), &c.scr], g);
                let q = self.q(&[n, bits(prior[0]), bits(prior[1]), bits(weight)])?;
                self.gpu.dispatch(&k.ssi_grad, &[&q, &c.dep, geo, &c.scr, &c.gd], g);
            }
            crate::config::SsiKind::LeastSquares => {
                let q = self.q(&[n])?;
                self.gpu.dispatch(&k.lsq_mean, &[&q, &c.dep, &c.scr], g);
                let q = self.q(&[n, bits(prior[0])])?;
                self.gpu.dispatch(&k.lsq_cov, &[&q, &c.dep, geo, &c.scr], g);
                let q = self.q(&[n, s, bits(prior[0]), bits(weight)])?;
                self.gpu.dispatch(&k.lsq_terms, &[&q, &c.dep, geo, sums.buffer(), &c.scr], g);
                let q = self.q(&[n, bits(prior[0]), bits(weight)])?;
                self.gpu.dispatch(&k.lsq_grad, &[&q, &c.dep, geo, &c.scr, &c.gd], g);
            }
        }
        Ok(())
    }

    /// weight * L_order over every ordered pair of the views at one time (`losses::order`);
    /// `charts[v]` is view v's chart and `cams[v]` its geometry.
    pub fn order(
        &self,
        cams: &[ViewGeom],
        charts: &[&ChartBuffers],
        w: &Terms,
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        self.reprojection(cams, charts, (0, w.surface_share, w.max_violation), weight, sums, slot)
    }

    /// weight * L_consist with band `tau` over every ordered pair of the views at one time
    /// (`losses::consistency`), as `order`.
    pub fn consistency(
        &self,
        cams: &[ViewGeom],
        charts: &[&ChartBuffers],
        tau: f64,
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        self.reprojection(cams, charts, (1, 1.0, tau), weight, sums, slot)
    }

    /// order.wgsl over every ordered view pair: `term` is (mode, surface share, cap or band).
    fn reprojection(
        &self,
        cams: &[ViewGeom],
        charts: &[&ChartBuffers],
        term: (u32, f64, f64),
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        let nv = charts.len();
        if nv < 2 {
            return Ok(());
        }
        let npix: usize = charts.iter().map(|c| c.n).sum::<usize>() / nv;
        let norm = 1.0 / (nv * (nv - 1) * npix) as f64;
        for k in 0..nv {
            for j in (0..nv).filter(|&j| j != k) {
                let (ck, cj) = (&cams[k].cam, &cams[j].cam);
                let rj = cj.rotation().transpose();
                let a = rj * (ck.center() - cj.center());
                let mut q = vec![word(charts[k].n)?, word(cj.width)?, word(cj.height)?, word(slot)?];
                for r in 0..3 {
                    q.extend(rj.row(r).to_array().map(bits));
                }
                q.extend(a.to_array().map(bits));
                q.extend([cj.fx, cj.fy, cj.cx, cj.cy, weight * norm, term.1, term.2].map(bits));
                q.push(term.0);
                let q = self.q(&q)?;
                let bufs = [&q, &self.views[k].rays_world, &charts[k].dep, sums.buffer(), &charts[j].dep, &charts[k].gd, &charts[j].gd];
                self.gpu.dispatch(&self.k.order, &bufs, uf_gpu::groups(charts[k].n)?);
            }
        }
        Ok(())
    }

    /// weight * L_match over frame `frame`'s match sets (`losses::matching`).
    pub fn matching(
        &self,
        frame: usize,
        charts: &[&ChartBuffers],
        extent: f64,
        weight: f64,
        sums: &LossSlots,
        slot: usize,
    ) -> Result<(), String> {
        let fm = self.matches.get(frame).ok_or_else(|| format!("no match sets for frame {frame}"))?;
        if fm.total == 0 {
            return Ok(());
        }
        let norm = 1.0 / fm.total as f64;
        for s in fm.sets.iter().filter(|s| s.count > 0) {
            let q = [word(s.count)?, word(slot)?, bits(s.cij.x), bits(s.cij.y), bits(s.cij.z), bits(extent), bits(weight * norm)];
            let q = self.q(&q)?;
            let (ci, cj) = (charts[s.i], charts[s.j]);
            let bufs = [&q, &s.data, &self.views[s.i].rays_world, sums.buffer(), &ci.dep, &cj.dep, &ci.gd, &cj.gd];
            self.gpu.dispatch(&self.k.matching, &bufs, uf_gpu::groups(s.count)?);
        }
        Ok(())
    }

    /// Writes dL/d(field output) of chart `c` into `dout` from the losses' depth gradient.
    pub fn to_output(&self, c: &ChartBuffers, geo: &wgpu::Buffer, dout: &wgpu::Buffer, extent: f64) -> Result<(), String> {
        let q = self.q(&[word(c.n)?, bits(extent)])?;
        self.gpu.dispatch(&self.k.to_output, &[&q, geo, &c.gd, &c.dep, dout], uf_gpu::groups(c.n)?);
        Ok(())
    }
}

/// A match set's words for matching.wgsl: each match's sampling in view j, as
/// `losses::matching` does it per step (the taps and weights of the bilinear sample and j's
/// world ray at the match). Matches outside j's sampling range are left out (they add nothing
/// on the CPU either) but still count in the normaliser.
fn match_words(views: &[ViewGeom], s: &Matches) -> Vec<u32> {
    let vj = &views[s.j];
    let (w, h) = (vj.cam.width, vj.cam.height);
    let mut out = Vec::with_capacity(12 * s.pix.len());
    for &(p, u, v) in &s.pix {
        let Some(t) = Bilinear::at(u, v, w, h) else { continue };
        let rj = vj.cam.rotation() * vj.cam.unproject_cam(DVec2::new(u, v), 1.0);
        out.push(p as u32);
        out.extend(t.idx.map(|i| i as u32));
        out.extend(t.w.map(bits));
        out.extend(rj.to_array().map(bits));
    }
    out
}
