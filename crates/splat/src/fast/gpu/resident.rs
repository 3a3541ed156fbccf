//! The model resident on the device and each view's set-up there (issue 22): projection,
//! binning and the sort of a view run as kernels over the packed model, so that a render
//! needs no upload of splats. Per view: `project` writes each splat's record, depth key and
//! tile count; a stable radix sort orders the splats by depth; their counts, scanned in that
//! order, place each splat's pairs; `emit` writes them; a stable sort by tile leaves each
//! tile's splats front to back with ties by index (`cull::bin`'s order), and `tile_ranges`
//! cuts the list into tiles. `Resident::forward` runs the forward kernel and forms the
//! render's maps; `Resident::backward` takes the maps' loss gradients through the backward
//! kernel, sums each splat's pairs in tile order and runs the projection's backward into the
//! packed model's layout, with the view's density statistics. The one read-back is the pair
//! count, a scalar the pair buffers are sized by.

use super::Raster;
use crate::gaussians::Gaussians;
use crate::project::NEAR;
use crate::raster::TILE;
use uf_geom::Camera;
use uf_gpu::{groups, word, Gpu, Kernel, Sorter};

/// Words per splat of the packed model (`setup_common.wgsl`'s STRIDE): mean 3, quat 4,
/// log-scale 2, opacity 1, SH 16 x 3 ([coefficient][channel]).
pub const STRIDE: usize = 58;
/// Words per splat of a view's aux block: rho_cut, screen radius, normal flip, clamped bits.
pub const AUX: usize = 4;
const REC: usize = 24;

/// Packs `g` into the device layout (f32).
pub fn pack(g: &Gaussians) -> Vec<f32> {
    let mut out = Vec::with_capacity(g.len() * STRIDE);
    for i in 0..g.len() {
        let row = g.mean[i].iter().chain(&g.quat[i]).chain(&g.log_scale[i]).chain([&g.opacity[i]]).chain(g.sh[i].as_flattened());
        out.extend(row.map(|&v| v as f32));
    }
    out
}

/// The Gaussians a packed buffer holds (the inverse of `pack`, in f64).
pub fn unpack(words: &[f32], sh_degree: usize) -> Gaussians {
    let mut g = Gaussians { sh_degree, ..Default::default() };
    for r in words.chunks_exact(STRIDE) {
        let f = |k: usize| r[k] as f64;
        g.mean.push([f(0), f(1), f(2)]);
        g.quat.push([f(3), f(4), f(5), f(6)]);
        g.log_scale.push([f(7), f(8)]);
        g.opacity.push(f(9));
        g.sh.push(std::array::from_fn(|k| std::array::from_fn(|c| f(10 + 3 * k + c))));
    }
    g
}

/// A model on the device: `n` splats in the packed layout.
pub struct DeviceModel {
    pub n: usize,
    pub sh_degree: usize,
    pub buf: wgpu::Buffer,
}

impl DeviceModel {
    pub fn upload(gpu: &Gpu, g: &Gaussians) -> Result<DeviceModel, String> {
        Ok(DeviceModel { n: g.len(), sh_degree: g.sh_degree.min(3), buf: gpu.upload("model", &pack(g))? })
    }

    pub fn download(&self, gpu: &Gpu) -> Result<Gaussians, String> {
        Ok(unpack(&gpu.read::<f32>(&self.buf, self.n * STRIDE)?, self.sh_degree))
    }
}

/// One view set up on the device: what the tile kernels read, and what the backward needs.
pub struct DeviceView {
    pub w: usize,
    pub h: usize,
    pub tiles: usize,
    /// Splats of the model (records and aux are indexed by splat).
    pub n: usize,
    pub pairs: usize,
    /// The set-up kernels' parameters (`setup_common.wgsl`).
    pub params: wgpu::Buffer,
    /// REC words per splat (`Splat32` layout; only visible splats' are meaningful).
    pub rec: wgpu::Buffer,
    /// AUX words per splat; a zero flip (word 2) marks a splat the view does not see.
    pub aux: wgpu::Buffer,
    /// Per pair the splat index, tile by tile, front to back.
    pub pair_splats: wgpu::Buffer,
    /// Per tile [start, end) into `pair_splats`.
    pub ranges: wgpu::Buffer,
    /// Splats in depth order, each one's first emitted pair in that order, and where each
    /// emitted pair lies in the tile order (the per-splat reduction's walk).
    order: wgpu::Buffer,
    offsets: wgpu::Buffer,
    inv: wgpu::Buffer,
}

/// A forward over a resident view: the tiles' state, the maps (`maps.wgsl` layout) and the
/// tile kernels' parameters.
pub struct DeviceRender {
    pub state: wgpu::Buffer,
    pub maps: wgpu::Buffer,
    params: wgpu::Buffer,
}

/// Words of a render's maps: rgb, alpha, depth sum, median, normal sum, distortion.
pub const MAP_WORDS: usize = 10;

/// The resident kernels of one device: the set-up, the maps, the backward's per-pixel inputs,
/// the per-splat reduction and the projection's backward, with the tile kernels of `raster`.
pub struct Resident {
    pub raster: std::sync::Arc<Raster>,
    project: Kernel,
    sorted_counts: Kernel,
    emit: Kernel,
    gather: Kernel,
    ranges: Kernel,
    maps: Kernel,
    pixel_grads: Kernel,
    reduce: Kernel,
    project_backward: Kernel,
    pub sorter: Sorter,
}

impl Resident {
    pub fn new(raster: std::sync::Arc<Raster>) -> Result<Resident, String> {
        let gpu = raster.gpu.clone();
        let common = include_str!("setup_common.wgsl");
        let f = |v: f32| format!("{v:?}");
        let constants = format!("const NEAR: f32 = {};\nconst ALPHA_MIN: f32 = {};\n", f(NEAR as f32), f(crate::project::ALPHA_MIN as f32));
        let with = |parts: &[&str]| format!("{common}\n{constants}\n{}", parts.join("\n"));
        let frame = include_str!("splat_frame.wgsl");
        let sh = include_str!("sh.wgsl");
        Ok(Resident {
            project: gpu.kernel("splat projection", &with(&[frame, sh, include_str!("project.wgsl")]), "main")?,
            sorted_counts: gpu.kernel("splat counts in depth order", &with(&[include_str!("sorted_counts.wgsl")]), "main")?,
            emit: gpu.kernel("splat-tile pairs", &with(&[include_str!("emit.wgsl")]), "main")?,
            gather: gpu.kernel("pairs by tile", include_str!("gather_pairs.wgsl"), "main")?,
            ranges: gpu.kernel("tile ranges", include_str!("tile_ranges.wgsl"), "main")?,
            maps: gpu.kernel("render maps", include_str!("maps.wgsl"), "main")?,
            pixel_grads: gpu.kernel("pixel gradients", include_str!("pixel_grads.wgsl"), "main")?,
            reduce: gpu.kernel("per-splat sums", include_str!("reduce.wgsl"), "main")?,
            project_backward: gpu.kernel("projection backward", &with(&[frame, sh, include_str!("project_backward.wgsl")]), "main")?,
            sorter: Sorter::new(&gpu)?,
            raster,
        })
    }

    /// Projects, bins and sorts `model` for camera `cam` on the device (`absgrad`: the view's
    /// density statistic is AbsGS's).
    pub fn view(&self, model: &DeviceModel, cam: &Camera, absgrad: bool) -> Result<DeviceView, String> {
        let gpu = &*self.raster.gpu;
        let (w, h, n) = (cam.width, cam.height, model.n);
        let tw = w.div_ceil(TILE);
        let tiles = tw * h.div_ceil(TILE);
        let rc = crate::project::RCam::new(cam);
        let mut p: Vec<u32> = vec![word(n)?, word(w)?, word(h)?, word(tw)?, model.sh_degree.min(3) as u32, absgrad as u32, 0, 0];
        let floats = [cam.fx, cam.fy, cam.cx, cam.cy].into_iter().chain(rc.r_wc.into_iter().flatten()).chain(rc.t_wc).chain(rc.center);
        p.extend(floats.map(|v| (v as f32).to_bits()));
        let params = gpu.upload("view params", &p)?;
        let rec = gpu.zeros("records", n * REC)?;
        let aux = gpu.zeros("aux", n * AUX)?;
        let (keys, vals, counts) = (gpu.zeros("depth keys", n)?, gpu.zeros("splat order", n)?, gpu.zeros("tile counts", n)?);
        if n > 0 {
            gpu.dispatch(&self.project, &[&params, &model.buf, &rec, &keys, &vals, &counts, &aux], groups(n)?);
        }
        let (_, order) = self.sorter.sort(gpu, keys, vals, n, 32)?;
        let offsets = gpu.zeros("pair offsets", n + 1)?;
        gpu.dispatch(&self.sorted_counts, &[&params, &order, &counts, &offsets], groups(n + 1)?);
        self.sorter.scan(gpu, &offsets, n + 1)?;
        let pairs = gpu.read::<u32>(&offsets, n + 1)?[n] as usize;
        let (pair_tiles, pair_pos, pair_src) =
            (gpu.zeros("pair tiles", pairs)?, gpu.zeros("pair positions", pairs)?, gpu.zeros("pair splats", pairs)?);
        if pairs > 0 {
            gpu.dispatch(&self.emit, &[&params, &rec, &aux, &order, &offsets, &pair_tiles, &pair_pos, &pair_src], groups(n)?);
        }
        let bits = usize::BITS - tiles.saturating_sub(1).leading_zeros();
        let (pair_tiles, sorted_pos) = self.sorter.sort(gpu, pair_tiles, pair_pos, pairs, bits)?;
        let (pair_splats, inv) = (gpu.zeros("pair splats by tile", pairs)?, gpu.zeros("pair places", pairs)?);
        let ranges = gpu.zeros("tile ranges", 2 * tiles)?;
        if pairs > 0 {
            let pp = gpu.upload("pair params", &[word(pairs)?])?;
            gpu.dispatch(&self.gather, &[&pp, &sorted_pos, &pair_src, &pair_splats, &inv], groups(pairs)?);
            gpu.dispatch(&self.ranges, &[&pp, &pair_tiles, &ranges], groups(pairs)?);
        }
        Ok(DeviceView { w, h, tiles, n, pairs, params, rec, aux, pair_splats, ranges, order, offsets, inv })
    }

    /// The forward kernel over a resident view and the maps of its render.
    pub fn forward(&self, v: &DeviceView, bg: [f64; 3], absgrad: bool, unclamped: bool) -> Result<DeviceRender, String> {
        let g = &*self.raster.gpu;
        let tw = v.w.div_ceil(TILE);
        let words: Vec<u32> = [word(v.w)?, word(v.h)?, word(tw)?, word(v.tiles)?, absgrad as u32]
            .into_iter()
            .chain(bg.iter().map(|&c| (c as f32).to_bits()))
            .chain([unclamped as u32])
            .collect();
        let params = g.upload("raster params", &words)?;
        let state = g.zeros("state", v.tiles * super::STATE)?;
        g.dispatch(&self.raster.forward, &[&params, &v.rec, &v.ranges, &v.pair_splats, &state], word(v.tiles)?);
        let maps = g.zeros("maps", MAP_WORDS * v.w * v.h)?;
        g.dispatch(&self.maps, &[&params, &state, &maps], word(v.tiles)?);
        Ok(DeviceRender { state, maps, params })
    }

    /// The backward of a resident render from its maps' loss gradients `dmaps` (the layout of
    /// `DeviceRender::maps`): per-splat parameter gradients into `pgrad` (the model's layout,
    /// overwritten) and the view's density statistics added into `stats` (3 words per splat:
    /// gradient-norm sum, views, largest radius).
    pub fn backward(
        &self,
        model: &DeviceModel,
        v: &DeviceView,
        r: &DeviceRender,
        dmaps: &wgpu::Buffer,
        pgrad: &wgpu::Buffer,
        stats: &wgpu::Buffer,
    ) -> Result<(), String> {
        let g = &*self.raster.gpu;
        let tile_grads = g.zeros("pixel grads", v.tiles * super::GRADS)?;
        g.dispatch(&self.pixel_grads, &[&r.params, &r.state, dmaps, &tile_grads], word(v.tiles)?);
        let pair_grads = g.zeros("pair grads", v.pairs * super::G)?;
        if v.pairs > 0 {
            g.dispatch(
                &self.raster.backward,
                &[&r.params, &v.rec, &v.ranges, &v.pair_splats, &r.state, &tile_grads, &pair_grads],
                word(v.tiles)?,
            );
        }
        let sgrad = g.zeros("splat grads", v.n * (super::G + 1))?;
        if v.n > 0 {
            g.dispatch(&self.reduce, &[&v.params, &v.order, &v.offsets, &v.inv, &pair_grads, &sgrad], groups(v.n)?);
            g.dispatch(&self.project_backward, &[&v.params, &model.buf, &v.aux, &sgrad, pgrad, stats], groups(v.n)?);
        }
        Ok(())
    }
}
