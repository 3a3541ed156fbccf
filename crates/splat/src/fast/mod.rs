//! The f32 rasteriser that train, render and bench use (the f64 `raster` module is the
//! reference the tests compare it with). Per view: splats projected once (`project`), packed
//! into f32 records, binned to the tiles their alpha >= 1/255 region really meets and sorted
//! once by (tile, depth); per tile, a forward and a backward kernel over 16-pixel rows in
//! SIMD lanes (AVX-512, AVX2 or baseline, chosen at run time). Per-splat gradients are written
//! per (tile, splat) pair and reduced in pair order in f64: the same output for any number of
//! threads and any instruction set. With `Settings::gpu` the two tile kernels run on a GPU
//! instead (`gpu`, WGSL), the set-up and the reduction staying here.

mod backward;
mod cull;
mod forward;
pub mod gpu;
mod lanes;
mod pack;
mod ranges;

pub use cull::tiles_touched;
pub use lanes::Simd;

use crate::project::{Proj, ProjGrad};
use crate::raster::{finish_pixel, pixel_grads, reuse_render, Render, RenderGrad, Settings, CH, TILE};
use backward::{backward_tile, backward_tile_abs, PairGrad, TileGrad, G};
use forward::{forward_tile, TileRect, TileState};
use pack::Splat32;
use rayon::prelude::*;
use std::sync::{Arc, Mutex, MutexGuard};
use uf_geom::Camera;

/// What the f32 forward leaves for its backward. A training loop renders into the same
/// `Render` every view, so these buffers (and the backward's) are allocated once.
#[derive(Clone)]
pub struct Saved {
    simd: Simd,
    absgrad: bool,
    /// The device and the view's buffers when the GPU ran the forward.
    gpu: Option<Arc<(Arc<gpu::Raster>, gpu::Uploaded)>>,
    /// Splat index of each visible splat.
    vis: Vec<u32>,
    splats: Vec<Splat32>,
    bins: cull::Bins,
    tiles: Vec<Box<TileState>>,
    /// The backward's buffers, kept for the next view.
    scratch: Scratch,
}

/// The backward pass's per-view buffers (behind a lock because the backward reads the render
/// by shared reference; one backward runs per render at a time).
#[derive(Default)]
struct Scratch(Mutex<BackBuffers>);

impl Clone for Scratch {
    /// Buffers are not state: a copy of a render starts with its own, empty.
    fn clone(&self) -> Scratch {
        Scratch::default()
    }
}

#[derive(Default)]
struct BackBuffers {
    pair_grads: Vec<PairGrad>,
    /// Pair indices grouped by visible splat, each group in pair (= tile) order.
    order: Vec<u32>,
    /// Group v is `order[start[v]..start[v + 1]]`.
    start: Vec<u32>,
    fill: Vec<u32>,
    /// Visible slot of each splat (u32::MAX: not visible).
    slot: Vec<u32>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "fast::Saved({} visible splats, {} pairs, {})", self.vis.len(), self.bins.pairs.len(), self.simd.name())
    }
}

/// Work of one f32 render: (tile, splat) pairs, and tile rows those pairs cover.
#[derive(Clone, Copy, Debug, Default)]
pub struct Work {
    pub pairs: usize,
    pub rows: usize,
}

impl Saved {
    /// Whether the forward ran on a GPU (its backward then does too).
    pub fn on_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    pub fn work(&self, w: usize, h: usize) -> Work {
        let rows = (self.bins.ranges.par_iter().enumerate())
            .map(|(ti, &(a, b))| {
                let rect = tile_rect(ti, w, h);
                self.bins.pairs[a..b]
                    .iter()
                    .map(|&v| {
                        let (r0, r1) = lanes::row_span(&self.splats[v as usize], rect.oy, rect.rows);
                        r1 - r0
                    })
                    .sum::<usize>()
            })
            .sum();
        Work { pairs: self.bins.pairs.len(), rows }
    }
}

fn tile_rect(ti: usize, w: usize, h: usize) -> TileRect {
    let tw = w.div_ceil(TILE);
    let (ox, oy) = ((ti % tw) * TILE, (ti / tw) * TILE);
    TileRect { ox, oy, cols: (w - ox).min(TILE), rows: (h - oy).min(TILE) }
}

/// Renders the projected splats `proj` into `r`, reusing the buffers of its last f32 render.
pub(crate) fn render_into(proj: Vec<Proj>, cam: &Camera, s: &Settings, r: &mut Render) {
    let (w, h) = (cam.width, cam.height);
    let simd = s.simd.unwrap_or_else(Simd::detect).supported();
    let mut sv = r.fast.take().unwrap_or_else(|| {
        Box::new(Saved {
            simd,
            absgrad: false,
            gpu: None,
            vis: Vec::new(),
            splats: Vec::new(),
            bins: Default::default(),
            tiles: Vec::new(),
            scratch: Scratch::default(),
        })
    });
    let Saved { vis, splats, bins, tiles, .. } = &mut *sv;
    vis.clear();
    vis.extend((0..proj.len() as u32).filter(|&i| proj[i as usize].visible));
    vis.par_iter().map(|&i| Splat32::new(&proj[i as usize])).collect_into_vec(splats);
    cull::bin(&proj, vis, w, h, bins);
    let on_gpu = s.gpu.as_ref().and_then(|g| {
        let (tiles, up) = g.forward(splats, bins, w, h, s.background, s.absgrad).map_err(|e| gpu_failed(&e)).ok()?;
        Some((tiles, Arc::new((g.clone(), up))))
    });
    sv.gpu = match on_gpu {
        Some((t, up)) => {
            sv.tiles = t;
            Some(up)
        }
        None => {
            cpu_forward(simd, splats, bins, w, h, tiles);
            None
        }
    };
    sv.simd = simd;
    sv.absgrad = s.absgrad;
    reuse_render(r, proj, w, h, s);
    write_maps(r, &sv.tiles, s.background);
    r.fast = Some(sv);
}

/// The forward kernel over every tile on the CPU, into `tiles` (one per tile, reused).
fn cpu_forward(simd: Simd, splats: &[Splat32], bins: &cull::Bins, w: usize, h: usize, tiles: &mut Vec<Box<TileState>>) {
    tiles.resize_with(bins.ranges.len(), TileState::new);
    tiles.par_iter_mut().zip(bins.ranges.par_iter()).enumerate().for_each(|(ti, (st, &(a, b)))| {
        **st = TileState::EMPTY;
        forward_tile(simd, splats, &bins.pairs[a..b], tile_rect(ti, w, h), st);
    });
}

/// A GPU kernel that failed (a lost device, an out-of-memory buffer): said once, and the CPU
/// kernels take over for that pass.
fn gpu_failed(e: &str) {
    gpu::FAILURES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    static SAID: std::sync::Once = std::sync::Once::new();
    SAID.call_once(|| eprintln!("warning: {e}; the CPU kernels run instead"));
}

/// The render's maps from the tiles' accumulators, one band of tile rows per task.
fn write_maps(r: &mut Render, tiles: &[Box<TileState>], bg: [f64; 3]) {
    let (w, h) = (r.width, r.height);
    debug_assert_eq!(tiles.len(), w.div_ceil(TILE) * h.div_ceil(TILE));
    let tw = w.div_ceil(TILE);
    let band = TILE * w;
    let bands = r
        .rgb
        .par_chunks_mut(3 * band)
        .zip(r.alpha.par_chunks_mut(band))
        .zip(r.depth_sum.par_chunks_mut(band))
        .zip(r.median.par_chunks_mut(band))
        .zip(r.normal_sum.par_chunks_mut(3 * band))
        .zip(r.distortion.par_chunks_mut(band));
    bands.enumerate().for_each(|(ty, (((((rgb, alpha), depth), median), normal), dist))| {
        for tx in 0..tw {
            let st = &tiles[ty * tw + tx];
            let rect = tile_rect(ty * tw + tx, w, h);
            for rr in 0..rect.rows {
                for l in 0..rect.cols {
                    let i = rr * w + rect.ox + l;
                    let acc = pixel_acc(st, rr, l);
                    let (c3, distortion) = finish_pixel(&acc, st.t[rr][l] as f64, bg, r.unclamped);
                    for c in 0..3 {
                        rgb[3 * i + c] = c3[c];
                        normal[3 * i + c] = acc[5 + c];
                    }
                    alpha[i] = acc[3];
                    depth[i] = acc[4];
                    median[i] = st.med[rr][l] as f64;
                    dist[i] = distortion;
                }
            }
        }
    });
}

/// The accumulated channels of pixel (row rr, lane l) of a tile, in f64.
fn pixel_acc(st: &TileState, rr: usize, l: usize) -> [f64; CH] {
    std::array::from_fn(|c| st.acc[c][rr][l] as f64)
}

/// The per-pixel loss gradients of tile `ti` (`raster::pixel_grads`, stored in f32) into `g`
/// (pixels beyond the image edge stay as they were: zero).
fn tile_grad(ti: usize, r: &Render, st: &TileState, dr: &RenderGrad, g: &mut TileGrad) {
    let (w, h) = (r.width, r.height);
    let rect = tile_rect(ti, w, h);
    for rr in 0..rect.rows {
        for l in 0..rect.cols {
            let i = (rect.oy + rr) * w + rect.ox + l;
            let (gc, gmed) = pixel_grads(&pixel_acc(st, rr, l), st.t[rr][l] as f64, r.bg, r.unclamped, dr, i);
            for c in 0..CH {
                g.gc[c][rr][l] = gc[c] as f32;
            }
            g.gmed[rr][l] = gmed as f32;
            g.live[rr][l] = if gc.iter().all(|&v| v == 0.0) && gmed == 0.0 { 0.0 } else { 1.0 };
        }
    }
}

/// The per-splat gradients of the projected quantities of one backward pass: the per-pair
/// gradients and, per visible splat, where its pairs lie. `get` sums one splat's on demand,
/// so the caller's per-splat pass (`project_backward`) reads them without a vector of
/// `ProjGrad`s in between.
pub(crate) struct Sums<'a> {
    sv: &'a Saved,
    b: MutexGuard<'a, BackBuffers>,
}

impl Sums<'_> {
    /// Splat i's gradient, its pairs summed in f64 in pair order whatever the threads.
    pub fn get(&self, i: usize) -> ProjGrad {
        let b = &*self.b;
        let v = b.slot[i];
        if v == u32::MAX {
            return ProjGrad::default();
        }
        let v = v as usize;
        let mut s = [0.0f64; G];
        for &pi in &b.order[b.start[v] as usize..b.start[v + 1] as usize] {
            for (acc, &x) in s.iter_mut().zip(&b.pair_grads[pi as usize]) {
                *acc += x as f64;
            }
        }
        let sp = &self.sv.splats[v];
        let (cx, cy) = (sp.c[0] as f64, sp.c[1] as f64);
        let mut pg = ProjGrad {
            color: [s[0], s[1], s[2]],
            normal: [s[3], s[4], s[5]],
            alpha0: s[6],
            c2d: [s[16], s[17]],
            centre_abs: [s[18], s[19]],
            ..Default::default()
        };
        // Undo the shift t0' = t0 - cx t2, t1' = t1 - cy t2.
        for c in 0..3 {
            pg.t[0][c] = s[7 + c];
            pg.t[1][c] = s[10 + c];
            pg.t[2][c] = s[13 + c] - cx * s[7 + c] - cy * s[10 + c];
        }
        pg
    }
}

/// The backward kernel over every tile on the CPU: per-pair gradients in pair order, into
/// `pair_grads` (every slot is written).
fn cpu_backward(r: &Render, sv: &Saved, dr: &RenderGrad, pair_grads: &mut Vec<PairGrad>) {
    let (w, h) = (r.width, r.height);
    let bg = [r.bg[0] as f32, r.bg[1] as f32, r.bg[2] as f32];
    pair_grads.resize(sv.bins.pairs.len(), [0.0; G]);
    ranges::par_ranges_mut(pair_grads, &sv.bins.ranges, |ti, out| {
        if out.is_empty() {
            return;
        }
        let (a, b) = sv.bins.ranges[ti];
        let st = &sv.tiles[ti];
        let mut gr = TileGrad::ZERO;
        tile_grad(ti, r, st, dr, &mut gr);
        let kernel = if sv.absgrad { backward_tile_abs } else { backward_tile };
        kernel(sv.simd, &sv.splats, &sv.bins.pairs[a..b], tile_rect(ti, w, h), st, &gr, bg, out);
    });
}

/// The backward kernels over every tile, for `n` splats; per-splat sums through `Sums::get`.
pub(crate) fn backward<'a>(n: usize, r: &Render, sv: &'a Saved, dr: &RenderGrad) -> Sums<'a> {
    let mut guard = sv.scratch.0.lock().unwrap_or_else(|e| e.into_inner());
    let b = &mut *guard;
    let on_gpu = sv.gpu.as_ref().and_then(|g| {
        let grads: Vec<Box<TileGrad>> = (0..sv.bins.ranges.len())
            .into_par_iter()
            .map(|ti| {
                let mut gr = TileGrad::new();
                tile_grad(ti, r, &sv.tiles[ti], dr, &mut gr);
                gr
            })
            .collect();
        g.0.backward(&g.1, &grads, sv.bins.pairs.len()).map_err(|e| gpu_failed(&e)).ok()
    });
    match on_gpu {
        Some(p) => b.pair_grads = p,
        None => cpu_backward(r, sv, dr, &mut b.pair_grads),
    }
    // Each visible splat's pairs in pair order (= tile order), by a counting sort.
    let nv = sv.vis.len();
    b.start.clear();
    b.start.resize(nv + 1, 0);
    for &v in &sv.bins.pairs {
        b.start[v as usize + 1] += 1;
    }
    for v in 0..nv {
        b.start[v + 1] += b.start[v];
    }
    b.fill.clear();
    b.fill.extend_from_slice(&b.start);
    b.order.clear();
    b.order.resize(sv.bins.pairs.len(), 0);
    for (pi, &v) in sv.bins.pairs.iter().enumerate() {
        b.order[b.fill[v as usize] as usize] = pi as u32;
        b.fill[v as usize] += 1;
    }
    b.slot.clear();
    b.slot.resize(n, u32::MAX);
    for (v, &i) in sv.vis.iter().enumerate() {
        b.slot[i as usize] = v as u32;
    }
    Sums { sv, b: guard }
}
