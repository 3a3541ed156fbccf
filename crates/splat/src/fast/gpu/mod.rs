//! The f32 rasteriser's tile kernels on a GPU (issue 22), in WGSL: the same per-view set-up
//! on the CPU (projection, packing, exact tile lists, sort), then the forward and backward
//! tile kernels on the device, one workgroup per tile and one invocation per pixel, with the
//! same per-pixel arithmetic as `forward.rs` / `backward.rs`. The forward's per-pixel state
//! comes back as the CPU path's `TileState`s, so maps, loss gradients and the per-splat
//! reduction are shared code; each splat's per-tile gradient is summed over the tile's pixels
//! by a fixed tree, so results do not depend on scheduling.
//! On this path each view uploads its splats and reads its state back; `resident` keeps the
//! model on the device and runs each view's set-up (projection, binning, sort), the maps and
//! the backward's per-splat work there too (what `uf_recon::device` trains on).

use super::backward::{PairGrad, TileGrad, G};
use super::forward::TileState;
use super::lanes::{Rows, ALPHA_MIN, DIST_K, DIST_NEAR, LANES, NEAR32, T_MIN};
use super::pack::Splat32;
use crate::raster::CH;
use std::sync::Arc;
use uf_gpu::{Gpu, Kernel};

pub mod resident;

/// The process's GPU rasteriser (`--device`): what `Settings::new` uses.
static CURRENT: std::sync::RwLock<Option<Arc<Raster>>> = std::sync::RwLock::new(None);

/// Makes `raster` the device of every f32 render made through `Settings::new` from now on
/// (None: the CPU).
pub fn use_device(raster: Option<Arc<Raster>>) {
    *CURRENT.write().unwrap_or_else(|e| e.into_inner()) = raster;
}

/// The device `use_device` set.
pub fn current() -> Option<Arc<Raster>> {
    CURRENT.read().unwrap_or_else(|e| e.into_inner()).clone()
}

/// GPU passes that failed and ran on the CPU instead (the tests require none).
pub static FAILURES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Words per packed splat record (`common.wgsl`'s REC).
const REC: usize = 24;
/// Words of one tile's `TileState` and `TileGrad` blocks.
pub(crate) const STATE: usize = (CH + 4) * LANES * LANES;
const GRADS: usize = (CH + 2) * LANES * LANES;

/// The GPU rasteriser: a device and its two compiled kernels.
pub struct Raster {
    pub gpu: Arc<Gpu>,
    forward: Kernel,
    backward: Kernel,
}

impl std::fmt::Debug for Raster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "gpu::Raster({})", self.gpu.name)
    }
}

fn source(kernel: &str) -> String {
    // The CPU kernels' f32 constants, printed so that they parse back to the same bits.
    let f = |v: f32| format!("{v:?}");
    let common = include_str!("common.wgsl")
        .replace("{ALPHA_MIN}", &f(ALPHA_MIN))
        .replace("{T_MIN}", &f(T_MIN))
        .replace("{DIST_K}", &f(DIST_K))
        .replace("{DIST_NEAR}", &f(DIST_NEAR))
        .replace("{NEAR}", &f(NEAR32));
    format!("{common}\n{kernel}")
}

impl Raster {
    /// The kernels for `gpu`: the per-tile sums of the backward in one tree of all G terms
    /// when 256 x G floats fit the device's workgroup memory (9 barriers per splat), else in
    /// two trees of G / 2 (18).
    pub fn new(gpu: Arc<Gpu>) -> Result<Raster, String> {
        let whole = gpu.device.limits().max_compute_workgroup_storage_size as usize >= 256 * G * 4;
        Raster::with_reduction(gpu, whole)
    }

    /// As `new`, with the reduction chosen (`whole`: one tree; else two, which every WebGPU
    /// device can run).
    pub fn with_reduction(gpu: Arc<Gpu>, whole: bool) -> Result<Raster, String> {
        let forward = gpu.kernel("splat forward", &source(include_str!("forward.wgsl")), "main")?;
        let half = if whole { G } else { G / 2 };
        let bw = source(include_str!("backward.wgsl")).replace("{HALF}", &half.to_string()).replace("{RED}", &(256 * half).to_string());
        let backward = gpu.kernel("splat backward", &bw, "main")?;
        Ok(Raster { gpu, forward, backward })
    }
}

/// One view's inputs on the device.
pub(crate) struct Uploaded {
    params: wgpu::Buffer,
    splats: wgpu::Buffer,
    ranges: wgpu::Buffer,
    pairs: wgpu::Buffer,
    state: wgpu::Buffer,
    tiles: usize,
}

fn record(s: &Splat32) -> [f32; REC] {
    let mut r = [0.0f32; REC];
    r[0..3].copy_from_slice(&s.t0);
    r[3..6].copy_from_slice(&s.t1);
    r[6..9].copy_from_slice(&s.t2);
    r[9..11].copy_from_slice(&s.c);
    r[11] = s.alpha0;
    r[12..15].copy_from_slice(&s.color);
    r[15..18].copy_from_slice(&s.normal);
    r[18] = s.share;
    for (k, &v) in [s.rows[0], s.rows[1], s.cols[0], s.cols[1]].iter().enumerate() {
        r[19 + k] = f32::from_bits(v);
    }
    r
}

impl Raster {
    /// The forward kernel over every tile: the tiles' state, and what the backward reuses.
    pub(crate) fn forward(
        &self,
        splats: &[Splat32],
        bins: &super::cull::Bins,
        w: usize,
        h: usize,
        bg: [f64; 3],
        absgrad: bool,
    ) -> Result<(Vec<Box<TileState>>, Uploaded), String> {
        let g = &self.gpu;
        let tiles = bins.ranges.len();
        let tw = w.div_ceil(LANES);
        let params: Vec<u32> = [w as u32, h as u32, tw as u32, tiles as u32, absgrad as u32]
            .into_iter()
            .chain(bg.iter().map(|&c| (c as f32).to_bits()))
            .collect();
        let recs: Vec<[f32; REC]> = splats.iter().map(record).collect();
        let ranges: Vec<u32> = bins.ranges.iter().flat_map(|&(a, b)| [a as u32, b as u32]).collect();
        let up = Uploaded {
            params: g.upload("params", &params)?,
            splats: g.upload("splats", recs.as_flattened())?,
            ranges: g.upload("ranges", &ranges)?,
            pairs: g.upload("pairs", &bins.pairs)?,
            state: g.zeros("state", tiles * STATE)?,
            tiles,
        };
        g.dispatch(&self.forward, &[&up.params, &up.splats, &up.ranges, &up.pairs, &up.state], tiles as u32);
        let words: Vec<u32> = g.read(&up.state, tiles * STATE)?;
        let states = words.chunks_exact(STATE).map(tile_state).collect();
        Ok((states, up))
    }

    /// The backward kernel: per-pair gradients (`backward::PairGrad`, in pair order).
    pub(crate) fn backward(&self, up: &Uploaded, grads: &[Box<TileGrad>], pairs: usize) -> Result<Vec<PairGrad>, String> {
        let g = &self.gpu;
        let mut words = vec![0.0f32; up.tiles * GRADS];
        for (block, tg) in words.chunks_exact_mut(GRADS).zip(grads) {
            let planes = tg.gc.iter().chain([&tg.gmed, &tg.live]);
            for (dst, plane) in block.chunks_exact_mut(LANES * LANES).zip(planes) {
                dst.copy_from_slice(plane.as_flattened());
            }
        }
        let gbuf = g.upload("pixel grads", &words)?;
        let out = g.zeros("pair grads", pairs * G)?;
        g.dispatch(&self.backward, &[&up.params, &up.splats, &up.ranges, &up.pairs, &up.state, &gbuf, &out], up.tiles as u32);
        let flat: Vec<f32> = g.read(&out, pairs * G)?;
        Ok(flat.chunks_exact(G).map(|c| c.try_into().unwrap()).collect())
    }
}

/// A tile's state from its block of words (layout of `forward.wgsl`).
pub(crate) fn tile_state(block: &[u32]) -> Box<TileState> {
    let mut st = TileState::new();
    let plane = |i: usize| &block[i * LANES * LANES..(i + 1) * LANES * LANES];
    let floats = |dst: &mut Rows, src: &[u32]| dst.as_flattened_mut().iter_mut().zip(src).for_each(|(d, &v)| *d = f32::from_bits(v));
    for c in 0..CH {
        floats(&mut st.acc[c], plane(c));
    }
    floats(&mut st.t, plane(CH));
    st.last.as_flattened_mut().copy_from_slice(plane(CH + 1));
    st.med_idx.as_flattened_mut().copy_from_slice(plane(CH + 2));
    floats(&mut st.med, plane(CH + 3));
    st
}
