//! Meshes of a trained model (issue 21) by TSDF fusion of rendered depth, as 2DGS extracts them
//! (its `extract_mesh`: Open3D's TSDF integration of the rendered median depth and colour of
//! the training cameras, then an isosurface). The grid covers the opaque splats (2nd to 98th
//! percentile of their centres per axis, padded by 10 %); its voxel size is the longest side
//! over `resolution`, the truncation `trunc_voxels` voxels (2DGS: sdf_trunc = 5 voxels), and
//! depths beyond the farthest grid corner are ignored. The surface is extracted with surface
//! nets (`fast-surface-nets`), dropping faces next to voxels no camera observed (Open3D's
//! marching cubes skips those cells likewise).

use rayon::prelude::*;
use uf_geom::{Camera, DVec3};
use uf_splat::{Gaussians, Settings};

/// Grid and truncation settings (defaults derived from the model, overridable).
#[derive(Clone, Debug)]
pub struct MeshConfig {
    /// Voxels along the longest side of the grid.
    pub resolution: usize,
    /// Truncation distance in voxels.
    pub trunc_voxels: f64,
    /// Voxel size in scene units; overrides `resolution` when set.
    pub voxel: Option<f64>,
    /// Pixels whose rendered opacity is below this carry no depth.
    pub min_alpha: f64,
    /// Depths beyond this are ignored (scene units); default: the farthest grid corner from
    /// each camera, plus the truncation.
    pub max_depth: Option<f64>,
}

impl Default for MeshConfig {
    fn default() -> Self {
        MeshConfig { resolution: 192, trunc_voxels: 5.0, voxel: None, min_alpha: 0.5, max_depth: None }
    }
}

/// A triangle mesh with per-vertex colour.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub faces: Vec<[u32; 3]>,
}

/// Upper bound on voxels (a memory guard: 5 floats each).
const MAX_VOXELS: usize = 32 << 20;

/// The fused volume: signed distances (truncated, in units of the truncation), weights, colour.
struct Volume {
    origin: DVec3,
    voxel: f64,
    dims: [usize; 3],
    tsdf: Vec<f32>,
    weight: Vec<f32>,
    color: Vec<[f32; 3]>,
}

/// Bounds of the opaque splats (opacity > 0.5): per-axis 2nd-98th percentile, padded.
fn bounds(g: &Gaussians) -> Option<(DVec3, DVec3)> {
    let pts: Vec<[f64; 3]> = (0..g.len()).filter(|&i| g.opacity[i] > 0.0).map(|i| g.mean[i]).collect();
    if pts.len() < 4 {
        return None;
    }
    let mut lo = [0.0; 3];
    let mut hi = [0.0; 3];
    for a in 0..3 {
        let mut v: Vec<f64> = pts.iter().map(|p| p[a]).collect();
        v.sort_by(f64::total_cmp);
        let (l, h) = (v[v.len() / 50], v[v.len() - 1 - v.len() / 50]);
        let pad = 0.1 * (h - l).max(1e-6);
        (lo[a], hi[a]) = (l - pad, h + pad);
    }
    Some((DVec3::from_array(lo), DVec3::from_array(hi)))
}

impl Volume {
    fn new(lo: DVec3, hi: DVec3, cfg: &MeshConfig) -> Result<Volume, String> {
        let ext = hi - lo;
        let voxel = cfg.voxel.unwrap_or(ext.max_element() / cfg.resolution.max(2) as f64);
        if !(voxel > 0.0 && voxel.is_finite()) {
            return Err(format!("voxel size {voxel} is not positive"));
        }
        let dims = [0, 1, 2].map(|a| ((ext[a] / voxel).ceil() as usize + 1).max(2));
        let n = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).filter(|&n| n <= MAX_VOXELS);
        let Some(n) = n else {
            return Err(format!("a {}x{}x{} grid exceeds {MAX_VOXELS} voxels: choose a larger voxel size", dims[0], dims[1], dims[2]));
        };
        Ok(Volume { origin: lo, voxel, dims, tsdf: vec![1.0; n], weight: vec![0.0; n], color: vec![[0.0; 3]; n] })
    }

    /// Integrates one view: depth (z-depth, 0 = none) and colour (h x w x 3).
    fn integrate(&mut self, cam: &Camera, depth: &[f64], rgb: &[f64], max_depth: f64, trunc: f64) {
        let (origin, voxel, dims) = (self.origin, self.voxel, self.dims);
        let slab = dims[0] * dims[1];
        self.tsdf.par_chunks_mut(slab).zip(self.weight.par_chunks_mut(slab)).zip(self.color.par_chunks_mut(slab)).enumerate().for_each(
            |(z, ((ts, ws), cs))| {
                for j in 0..slab {
                    let (x, y) = (j % dims[0], j / dims[0]);
                    let p = origin + DVec3::new(x as f64, y as f64, z as f64) * voxel;
                    let Some((uv, zc)) = cam.project(p) else { continue };
                    if !cam.contains(uv) {
                        continue;
                    }
                    let k = uv.y as usize * cam.width + uv.x as usize;
                    let d = depth[k];
                    if !(d > 0.0 && d < max_depth) {
                        continue;
                    }
                    let sdf = d - zc;
                    if sdf < -trunc {
                        continue; // far behind the surface: unobserved
                    }
                    let t = (sdf / trunc).min(1.0) as f32;
                    let w = ws[j];
                    ts[j] = (ts[j] * w + t) / (w + 1.0);
                    for c in 0..3 {
                        cs[j][c] = (cs[j][c] * w + rgb[3 * k + c] as f32) / (w + 1.0);
                    }
                    ws[j] = w + 1.0;
                }
            },
        );
    }

    fn extract(&self) -> Mesh {
        use fast_surface_nets::ndshape::{RuntimeShape, Shape};
        let [nx, ny, nz] = self.dims;
        let shape = RuntimeShape::<u32, 3>::new([nx as u32, ny as u32, nz as u32]);
        let mut buf = fast_surface_nets::SurfaceNetsBuffer::default();
        fast_surface_nets::surface_nets(&self.tsdf, &shape, [0; 3], [nx as u32 - 1, ny as u32 - 1, nz as u32 - 1], &mut buf);
        // A vertex is kept when every corner of its cell was observed.
        let observed = |p: [f32; 3]| -> bool {
            let c = [0, 1, 2].map(|a| (p[a].floor().max(0.0) as usize).min(self.dims[a] - 2));
            (0..8).all(|k| {
                let q = [c[0] + (k & 1), c[1] + ((k >> 1) & 1), c[2] + ((k >> 2) & 1)];
                self.weight[shape.linearize([q[0] as u32, q[1] as u32, q[2] as u32]) as usize] > 0.0
            })
        };
        let keep: Vec<bool> = buf.positions.iter().map(|&p| observed(p)).collect();
        let mut remap = vec![u32::MAX; buf.positions.len()];
        let mut m = Mesh::default();
        for (i, p) in buf.positions.iter().enumerate() {
            if !keep[i] {
                continue;
            }
            remap[i] = m.positions.len() as u32;
            let w = self.origin + DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) * self.voxel;
            m.positions.push([w.x as f32, w.y as f32, w.z as f32]);
            let near = [0, 1, 2].map(|a| (p[a].round().max(0.0) as usize).min(self.dims[a] - 1));
            let c = self.color[shape.linearize([near[0] as u32, near[1] as u32, near[2] as u32]) as usize];
            m.colors.push(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        for t in buf.indices.chunks(3) {
            let f = [remap[t[0] as usize], remap[t[1] as usize], remap[t[2] as usize]];
            if f.iter().all(|&v| v != u32::MAX) {
                m.faces.push(f);
            }
        }
        m
    }
}

/// Fuses the rendered median depth and colour of `cams` (one frame's splats `g`) into a mesh.
pub fn tsdf_mesh(g: &Gaussians, cams: &[Camera], background: [f64; 3], cfg: &MeshConfig) -> Result<Mesh, String> {
    let (lo, hi) = bounds(g).ok_or("fewer than 4 opaque splats: nothing to mesh")?;
    let mut vol = Volume::new(lo, hi, cfg)?;
    let trunc = cfg.trunc_voxels * vol.voxel;
    for cam in cams {
        let r = uf_splat::render(g, cam, &Settings::new(background));
        let depth: Vec<f64> = r.median.iter().zip(&r.alpha).map(|(&d, &a)| if a >= cfg.min_alpha { d } else { 0.0 }).collect();
        // Beyond the farthest grid corner a depth says nothing about the grid.
        let far = (0..8)
            .map(|k| {
                let c = DVec3::new([lo.x, hi.x][k & 1], [lo.y, hi.y][(k >> 1) & 1], [lo.z, hi.z][(k >> 2) & 1]);
                cam.to_camera(c).z
            })
            .fold(0.0, f64::max);
        vol.integrate(cam, &depth, &r.rgb, cfg.max_depth.unwrap_or(far + trunc), trunc);
    }
    Ok(vol.extract())
}
