//! Tile-based forward and backward rasterisation of 2D Gaussian surfels (docs/METHOD.md §2):
//! 16x16 tiles, per-tile stable sort by camera-space centre depth, ray-splat intersection in
//! the splat's local frame, low-pass floor, alpha = min(0.99, o exp(-rho/2)), skip
//! alpha < 1/255, stop before transmittance would fall below 1e-4. Accumulated per pixel:
//! colour (+ background), alpha, sum of w z, sum of w n, and the two moments of the 2DGS
//! distortion. Backward walks each pixel's contributors back to front; per-splat gradients
//! are summed per tile and reduced in tile order (no data races, deterministic).

use crate::gaussians::Gaussians;
use crate::project::{project, project_backward, vcross, ParamGrad, Proj, ProjGrad, RCam, ALPHA_MIN, NEAR};
use rayon::prelude::*;
use uf_geom::Camera;

pub const TILE: usize = 16;
pub(crate) const T_MIN: f64 = 1e-4;
/// Near / far of the 2DGS distortion depth mapping.
pub(crate) const DIST_NEAR: f64 = 0.2;
pub(crate) const DIST_FAR: f64 = 100.0;

/// Accumulated channels: r g b, W (alpha), sum w z, sum w n (3), S1 = sum w m, S2 = sum w m^2.
pub const CH: usize = 10;

/// Which rasteriser runs: the f32 SIMD path (`fast`, what train, render and bench use) or
/// this module's f64 scalar reference (what the finite-difference tests run on).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    F32,
    F64,
}

#[derive(Clone, Debug, Default)]
pub struct Settings {
    pub background: [f64; 3],
    pub precision: Precision,
    /// Instruction set of the f32 path; None picks the best the CPU has.
    pub simd: Option<crate::fast::Simd>,
    /// The f32 path also sums the AbsGS statistic (`ParamGrad::mean2d_abs`, zero without it:
    /// two more accumulators per pixel in the backward kernel). The f64 reference always does.
    pub absgrad: bool,
    /// Run the f32 path's tile kernels on this GPU (`fast::gpu`); None: on the CPU.
    pub gpu: Option<std::sync::Arc<crate::fast::gpu::Raster>>,
    /// Leave the colour map unclamped, so that it passes gradient everywhere (3DGS and 2DGS
    /// train on the rasteriser's unclamped colour and clamp only images they save); false:
    /// clamped to [0, 1], no gradient where clipped.
    pub unclamped: bool,
}

impl Settings {
    /// The f32 path on `background`, on the process's device (`fast::gpu::use_device`).
    pub fn new(background: [f64; 3]) -> Settings {
        Settings { background, gpu: crate::fast::gpu::current(), ..Default::default() }
    }

    /// The f64 reference on `background`.
    pub fn reference(background: [f64; 3]) -> Settings {
        Settings { background, precision: Precision::F64, ..Default::default() }
    }
}

/// Forward result; per-pixel maps row-major.
#[derive(Clone, Debug, Default)]
pub struct Render {
    pub width: usize,
    pub height: usize,
    /// Colour including background, clipped to [0, 1], h x w x 3.
    pub rgb: Vec<f64>,
    pub alpha: Vec<f64>,
    /// Sum over contributors of w z (expected depth = depth_sum / alpha).
    pub depth_sum: Vec<f64>,
    /// Median depth (0 where nothing was hit).
    pub median: Vec<f64>,
    /// Sum over contributors of w n (world-space normals facing the camera), h x w x 3.
    pub normal_sum: Vec<f64>,
    /// 2DGS depth distortion sum_{i<j} w_i w_j (m_i - m_j)^2 = W S2 - S1^2 (W = alpha,
    /// S1 = sum w m, S2 = sum w m^2, m the NDC-mapped depth).
    pub distortion: Vec<f64>,
    // Saved for backward: the projections, and the per-pixel state of whichever path ran.
    pub(crate) proj: Vec<Proj>,
    pub(crate) bg: [f64; 3],
    /// `Settings::unclamped` of the render.
    pub(crate) unclamped: bool,
    reference: Option<Saved64>,
    pub(crate) fast: Option<Box<crate::fast::Saved>>,
}

#[derive(Clone, Debug, Default)]
struct Saved64 {
    acc: Vec<[f64; CH]>,
    final_t: Vec<f64>,
    last: Vec<u32>,
    median_idx: Vec<u32>,
    tiles: Vec<Vec<u32>>,
}

/// Gradients of a loss with respect to the render outputs (same shapes; empty = zero).
#[derive(Clone, Debug, Default)]
pub struct RenderGrad {
    pub rgb: Vec<f64>,
    pub alpha: Vec<f64>,
    pub depth_sum: Vec<f64>,
    pub median: Vec<f64>,
    pub normal_sum: Vec<f64>,
    pub distortion: Vec<f64>,
}

fn dist_m(z: f64) -> (f64, f64) {
    let k = DIST_FAR / (DIST_FAR - DIST_NEAR);
    (k * (1.0 - DIST_NEAR / z), k * DIST_NEAR / (z * z))
}

/// Per-pixel evaluation of one splat: alpha, rho terms and the contributed depth.
struct Hit {
    alpha: f64,
    /// Unclamped o exp(-rho/2) < 0.99.
    live: bool,
    use3d: bool,
    u: f64,
    v: f64,
    z: f64,
    g: f64,
}

#[inline]
fn hit(p: &Proj, x: f64, y: f64) -> Hit {
    let t = &p.t;
    let hu = [x * t[2][0] - t[0][0], x * t[2][1] - t[0][1], x * t[2][2] - t[0][2]];
    let hv = [y * t[2][0] - t[1][0], y * t[2][1] - t[1][1], y * t[2][2] - t[1][2]];
    let q = vcross(hu, hv);
    // No intersection when the ray runs parallel to the plane or meets it only behind the
    // near plane (no negative depths from large surfels); the low-pass disc stands in.
    let (u, v, rho3d) = match (q[2].abs() > 1e-12).then(|| (q[0] / q[2], q[1] / q[2])) {
        Some((u, v)) if t[2][0] * u + t[2][1] * v + t[2][2] > NEAR => (u, v, u * u + v * v),
        _ => (0.0, 0.0, f64::INFINITY),
    };
    let (dx, dy) = (x - p.c2d[0], y - p.c2d[1]);
    let rho2d = 2.0 * (dx * dx + dy * dy);
    let use3d = rho3d <= rho2d;
    let rho = if use3d { rho3d } else { rho2d };
    if rho > p.rho_cut {
        // alpha0 exp(-rho/2) < 1/255: the caller skips this splat.
        return Hit { alpha: 0.0, live: false, use3d, u: 0.0, v: 0.0, z: 0.0, g: 0.0 };
    }
    let g = (-0.5 * rho).exp();
    let a = p.alpha0 * g;
    let z = if use3d { t[2][0] * u + t[2][1] * v + t[2][2] } else { t[2][2] };
    Hit { alpha: a.min(0.99), live: a < 0.99, use3d, u, v, z, g }
}

/// Pixel rectangle [x0, x1) x [y0, y1) of tile `ti`.
fn tile_rect(ti: usize, tw: usize, w: usize, h: usize) -> [usize; 4] {
    let (tx, ty) = (ti % tw, ti / tw);
    [tx * TILE, ((tx + 1) * TILE).min(w), ty * TILE, ((ty + 1) * TILE).min(h)]
}

/// Intersection of a splat's box with a tile's rectangle, when not empty.
#[inline]
fn overlap(b: [usize; 4], r: [usize; 4]) -> Option<[usize; 4]> {
    let o = [b[0].max(r[0]), b[1].min(r[1]), b[2].max(r[2]), b[3].min(r[3])];
    (o[0] < o[1] && o[2] < o[3]).then_some(o)
}

fn bin(proj: &[Proj], w: usize, h: usize) -> Vec<Vec<u32>> {
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let mut tiles: Vec<Vec<u32>> = vec![Vec::new(); tw * th];
    for (i, p) in proj.iter().enumerate() {
        if !p.visible {
            continue;
        }
        let [x0, x1, y0, y1] = p.bbox;
        for ty in y0 / TILE..=(y1 - 1) / TILE {
            for tx in x0 / TILE..=(x1 - 1) / TILE {
                tiles[ty * tw + tx].push(i as u32);
            }
        }
    }
    tiles.par_iter_mut().for_each(|l| l.sort_by(|&a, &b| proj[a as usize].depth.total_cmp(&proj[b as usize].depth).then(a.cmp(&b))));
    tiles
}

/// A pixel's colour (background behind what is left of the transmittance `t`, clipped to
/// [0, 1]) and 2DGS distortion W S2 - S1^2 from its accumulated channels; both paths' maps.
pub(crate) fn finish_pixel(acc: &[f64; CH], t: f64, bg: [f64; 3], unclamped: bool) -> ([f64; 3], f64) {
    let rgb = [0, 1, 2].map(|c| {
        let v = acc[c] + t * bg[c];
        if unclamped {
            v
        } else {
            v.clamp(0.0, 1.0)
        }
    });
    (rgb, acc[3] * acc[9] - acc[8] * acc[8])
}

/// The loss gradient of pixel i with respect to its accumulated channels and its median
/// depth, from the output gradients (colour clipped to [0, 1] passes none): what both paths'
/// backward walks start from.
pub(crate) fn pixel_grads(acc: &[f64; CH], t: f64, bg: [f64; 3], unclamped: bool, dr: &RenderGrad, i: usize) -> ([f64; CH], f64) {
    let get = |v: &Vec<f64>, i: usize| if v.is_empty() { 0.0 } else { v[i] };
    let mut gc = [0.0; CH];
    for c in 0..3 {
        let v = acc[c] + t * bg[c];
        if (unclamped || (0.0..=1.0).contains(&v)) && !dr.rgb.is_empty() {
            gc[c] = dr.rgb[3 * i + c];
        }
        gc[5 + c] = get(&dr.normal_sum, 3 * i + c);
    }
    let gd = get(&dr.distortion, i);
    gc[3] = get(&dr.alpha, i) + gd * acc[9];
    gc[4] = get(&dr.depth_sum, i);
    gc[8] = -2.0 * acc[8] * gd;
    gc[9] = acc[3] * gd;
    (gc, get(&dr.median, i))
}

/// Renders all splats seen by `cam` with the path `s.precision` names.
pub fn render(g: &Gaussians, cam: &Camera, s: &Settings) -> Render {
    let mut r = Render::default();
    render_into(g, cam, s, &mut r);
    r
}

/// [`render`] into `r`, reusing its buffers: a training loop that renders into one `Render`
/// allocates nothing per view on the f32 path (the f64 reference allocates afresh).
pub fn render_into(g: &Gaussians, cam: &Camera, s: &Settings, r: &mut Render) {
    let rc = RCam::new(cam);
    let mut proj = std::mem::take(&mut r.proj);
    (0..g.len()).into_par_iter().map(|i| project(g, i, &rc)).collect_into_vec(&mut proj);
    match s.precision {
        Precision::F32 => crate::fast::render_into(proj, cam, s, r),
        Precision::F64 => *r = render_reference(proj, cam, s),
    }
}

/// `r` resized for a w x h render holding `proj`, its maps left for the caller to overwrite
/// in full.
pub(crate) fn reuse_render(r: &mut Render, proj: Vec<Proj>, w: usize, h: usize, s: &Settings) {
    let n = w * h;
    (r.width, r.height, r.proj, r.bg, r.unclamped, r.reference) = (w, h, proj, s.background, s.unclamped, None);
    for (v, k) in
        [(&mut r.rgb, 3), (&mut r.alpha, 1), (&mut r.depth_sum, 1), (&mut r.median, 1), (&mut r.normal_sum, 3), (&mut r.distortion, 1)]
    {
        v.resize(k * n, 0.0);
    }
}

/// An empty render of `cam`'s size holding `proj`, for either path to fill.
pub(crate) fn empty_render(proj: Vec<Proj>, w: usize, h: usize, bg: [f64; 3]) -> Render {
    let n = w * h;
    Render {
        width: w,
        height: h,
        rgb: vec![0.0; 3 * n],
        alpha: vec![0.0; n],
        depth_sum: vec![0.0; n],
        median: vec![0.0; n],
        normal_sum: vec![0.0; 3 * n],
        distortion: vec![0.0; n],
        proj,
        bg,
        unclamped: false,
        reference: None,
        fast: None,
    }
}

fn render_reference(proj: Vec<Proj>, cam: &Camera, s: &Settings) -> Render {
    let (w, h) = (cam.width, cam.height);
    let tiles = bin(&proj, w, h);
    let tw = w.div_ceil(TILE);
    let per_tile: Vec<Vec<(usize, [f64; CH], f64, u32, u32, f64)>> = tiles
        .par_iter()
        .enumerate()
        .map(|(ti, list)| {
            let rect = tile_rect(ti, tw, w, h);
            let tile_w = rect[1] - rect[0];
            let np = tile_w * (rect[3] - rect[2]);
            // Per-pixel state; splats are visited once each, front to back, over the pixels of
            // their box (the same per-pixel sequence as a pixel-major walk, without testing
            // every splat of the list at every pixel).
            let mut acc = vec![[0.0; CH]; np];
            let mut t = vec![1.0; np];
            let mut last = vec![0u32; np];
            let mut med_idx = vec![u32::MAX; np];
            let mut med = vec![0.0; np];
            let mut done = vec![false; np];
            let mut n_done = 0;
            for (k, &si) in list.iter().enumerate() {
                if n_done == np {
                    break;
                }
                let p = &proj[si as usize];
                let Some([x0, x1, y0, y1]) = overlap(p.bbox, rect) else { continue };
                for py in y0..y1 {
                    for px in x0..x1 {
                        let j = (py - rect[2]) * tile_w + (px - rect[0]);
                        if done[j] {
                            continue;
                        }
                        let hh = hit(p, px as f64 + 0.5, py as f64 + 0.5);
                        if hh.alpha < ALPHA_MIN {
                            continue;
                        }
                        let test_t = t[j] * (1.0 - hh.alpha);
                        if test_t < T_MIN {
                            done[j] = true;
                            n_done += 1;
                            continue;
                        }
                        let wgt = hh.alpha * t[j];
                        let (m, _) = dist_m(hh.z);
                        let f = [p.color[0], p.color[1], p.color[2], 1.0, hh.z, p.normal[0], p.normal[1], p.normal[2], m, m * m];
                        for c in 0..CH {
                            acc[j][c] += wgt * f[c];
                        }
                        if t[j] > 0.5 {
                            med[j] = hh.z;
                            med_idx[j] = k as u32;
                        }
                        last[j] = k as u32 + 1;
                        t[j] = test_t;
                    }
                }
            }
            (0..np).map(|j| ((rect[2] + j / tile_w) * w + rect[0] + j % tile_w, acc[j], t[j], last[j], med_idx[j], med[j])).collect()
        })
        .collect();
    let n = w * h;
    let mut r = empty_render(proj, w, h, s.background);
    r.unclamped = s.unclamped;
    let mut sv = Saved64 { acc: vec![[0.0; CH]; n], final_t: vec![1.0; n], last: vec![0; n], median_idx: vec![u32::MAX; n], tiles };
    for tile in per_tile {
        for (i, acc, t, last, mi, med) in tile {
            let (rgb, distortion) = finish_pixel(&acc, t, s.background, s.unclamped);
            for c in 0..3 {
                r.rgb[3 * i + c] = rgb[c];
                r.normal_sum[3 * i + c] = acc[5 + c];
            }
            r.alpha[i] = acc[3];
            r.depth_sum[i] = acc[4];
            r.median[i] = med;
            r.distortion[i] = distortion;
            sv.acc[i] = acc;
            sv.final_t[i] = t;
            sv.last[i] = last;
            sv.median_idx[i] = mi;
        }
    }
    r.reference = Some(sv);
    r
}

impl Render {
    /// Whether splat i took part in this render's tiles (3DGS's `radii > 0` visibility filter).
    pub fn visible(&self, i: usize) -> bool {
        self.proj[i].visible
    }

    /// Whether the f32 path's tile kernels ran on a GPU.
    pub fn on_gpu(&self) -> bool {
        self.fast.as_ref().is_some_and(|s| s.on_gpu())
    }

    /// The f32 path's work for this render (None for the reference).
    pub fn work(&self) -> Option<crate::fast::Work> {
        self.fast.as_ref().map(|f| f.work(self.width, self.height))
    }

    /// Screen radius of splat i in pixels (`Proj::radius`; 0 when not visible).
    pub fn radius(&self, i: usize) -> f64 {
        if self.proj[i].visible {
            self.proj[i].radius
        } else {
            0.0
        }
    }
}

/// Back-propagates output gradients to the splat parameters, on the path that rendered `r`.
pub fn backward(g: &Gaussians, cam: &Camera, r: &Render, dr: &RenderGrad) -> Vec<ParamGrad> {
    let mut out = Vec::new();
    backward_into(g, cam, r, dr, &mut out);
    out
}

/// [`backward`] into `out` (one `ParamGrad` per splat), reusing its allocation: a training
/// loop keeps one ~50 MB buffer (100,000 splats) instead of allocating it per view. Under
/// mimalloc (the CLI's allocator) this measured no faster; it spares allocators that return
/// such blocks to the kernel.
pub fn backward_into(g: &Gaussians, cam: &Camera, r: &Render, dr: &RenderGrad, out: &mut Vec<ParamGrad>) {
    let rc = RCam::new(cam);
    let mut each = |get: &(dyn Fn(usize) -> ProjGrad + Sync)| {
        (0..g.len()).into_par_iter().map(|i| project_backward(g, i, &rc, &r.proj[i], &get(i))).collect_into_vec(out)
    };
    match (&r.reference, &r.fast) {
        (Some(sv), _) => {
            let sum = backward_reference(g, r, sv, dr);
            each(&|i| sum[i])
        }
        (None, Some(fs)) => {
            let sums = crate::fast::backward(g.len(), r, fs, dr);
            each(&|i| sums.get(i))
        }
        (None, None) => each(&|_| ProjGrad::default()),
    }
}

/// The f64 reference backward: per-splat gradients of the projected quantities.
fn backward_reference(g: &Gaussians, r: &Render, sv: &Saved64, dr: &RenderGrad) -> Vec<ProjGrad> {
    let (w, h) = (r.width, r.height);
    let tw = w.div_ceil(TILE);
    let per_tile: Vec<Vec<ProjGrad>> = sv
        .tiles
        .par_iter()
        .enumerate()
        .map(|(ti, list)| {
            let rect = tile_rect(ti, tw, w, h);
            let tile_w = rect[1] - rect[0];
            let np = tile_w * (rect[3] - rect[2]);
            // Per-pixel state of the back-to-front walk: channel gradients, transmittance and
            // the suffix sums of what lies behind; splats are visited once each, back to front.
            let mut gcs = vec![[0.0; CH]; np];
            let mut gmeds = vec![0.0; np];
            let mut live = vec![false; np];
            let mut ts = vec![0.0; np];
            let mut suffixes = vec![[0.0; CH]; np];
            for j in 0..np {
                let i = (rect[2] + j / tile_w) * w + rect[0] + j % tile_w;
                (gcs[j], gmeds[j]) = pixel_grads(&sv.acc[i], sv.final_t[i], r.bg, r.unclamped, dr, i);
                live[j] = !(gcs[j].iter().all(|&v| v == 0.0) && gmeds[j] == 0.0);
                ts[j] = sv.final_t[i];
                for c in 0..3 {
                    suffixes[j][c] = ts[j] * r.bg[c];
                }
            }
            let mut grads = vec![ProjGrad::default(); list.len()];
            for k in (0..list.len()).rev() {
                let p = &r.proj[list[k] as usize];
                let Some([x0, x1, y0, y1]) = overlap(p.bbox, rect) else { continue };
                let pg = &mut grads[k];
                for py in y0..y1 {
                    for px in x0..x1 {
                        let j = (py - rect[2]) * tile_w + (px - rect[0]);
                        let i = py * w + px;
                        if !live[j] || k >= sv.last[i] as usize {
                            continue;
                        }
                        let (x, y) = (px as f64 + 0.5, py as f64 + 0.5);
                        let hh = hit(p, x, y);
                        if hh.alpha < ALPHA_MIN {
                            continue;
                        }
                        let gc = &gcs[j];
                        let suffix = &mut suffixes[j];
                        let t_before = ts[j] / (1.0 - hh.alpha);
                        let wgt = hh.alpha * t_before;
                        let (m, dm) = dist_m(hh.z);
                        let f = [p.color[0], p.color[1], p.color[2], 1.0, hh.z, p.normal[0], p.normal[1], p.normal[2], m, m * m];
                        let mut dalpha = 0.0;
                        for c in 0..CH {
                            dalpha += gc[c] * (t_before * f[c] - suffix[c] / (1.0 - hh.alpha));
                            suffix[c] += wgt * f[c];
                        }
                        for c in 0..3 {
                            pg.color[c] += wgt * gc[c];
                            pg.normal[c] += wgt * gc[5 + c];
                        }
                        let mut dz = wgt * (gc[4] + gc[8] * dm + gc[9] * 2.0 * m * dm);
                        if sv.median_idx[i] == k as u32 {
                            dz += gmeds[j];
                        }
                        let mut drho = 0.0;
                        if hh.live {
                            pg.alpha0 += dalpha * hh.g;
                            drho = -0.5 * hh.alpha * dalpha;
                        }
                        if hh.use3d {
                            let tt = &p.t;
                            let du = 2.0 * hh.u * drho + dz * tt[2][0];
                            let dv = 2.0 * hh.v * drho + dz * tt[2][1];
                            pg.t[2][0] += dz * hh.u;
                            pg.t[2][1] += dz * hh.v;
                            pg.t[2][2] += dz;
                            let hu = [x * tt[2][0] - tt[0][0], x * tt[2][1] - tt[0][1], x * tt[2][2] - tt[0][2]];
                            let hv = [y * tt[2][0] - tt[1][0], y * tt[2][1] - tt[1][1], y * tt[2][2] - tt[1][2]];
                            let q = vcross(hu, hv);
                            let dq = [du / q[2], dv / q[2], -(du * q[0] + dv * q[1]) / (q[2] * q[2])];
                            let dhu = vcross(hv, dq);
                            let dhv = vcross(dq, hu);
                            for c in 0..3 {
                                pg.t[2][c] += x * dhu[c] + y * dhv[c];
                                pg.t[0][c] -= dhu[c];
                                pg.t[1][c] -= dhv[c];
                            }
                            pg.centre_abs[0] += dhu[2].abs();
                            pg.centre_abs[1] += dhv[2].abs();
                        } else {
                            let dc = [drho * -4.0 * (x - p.c2d[0]), drho * -4.0 * (y - p.c2d[1])];
                            pg.c2d[0] += dc[0];
                            pg.c2d[1] += dc[1];
                            pg.t[2][2] += dz;
                            pg.centre_abs[0] += (p.centre_share * dc[0]).abs();
                            pg.centre_abs[1] += (p.centre_share * dc[1]).abs();
                        }
                        ts[j] = t_before;
                    }
                }
            }
            grads
        })
        .collect();
    let mut sum = vec![ProjGrad::default(); g.len()];
    for (list, grads) in sv.tiles.iter().zip(&per_tile) {
        for (&si, pg) in list.iter().zip(grads) {
            sum[si as usize].add(pg);
        }
    }
    sum
}
