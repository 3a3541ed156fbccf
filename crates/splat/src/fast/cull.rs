//! Exact splat-tile overlap and the per-view sort. A pixel sees a splat above the alpha
//! threshold exactly where rho = min(rho_3d, rho_2d) <= rho_cut (`Proj::rho_cut`), the union
//! of two regions: the low-pass disc |x - c|^2 <= rho_cut / 2, and the conic
//! x^T Q x <= 0 with Q = M^T diag(1, 1, -rho_cut) M, M = adj(T) (the ray-splat intersection
//! (u, v) is M (x, y, 1) dehomogenised, so u^2 + v^2 <= rho_cut there). A tile is kept when
//! either region meets the rectangle of its pixel centres: the disc by the distance to the
//! rectangle, the conic by the minimum of its quadratic over the rectangle (corners, the
//! minimum along each edge, and the interior critical point when the form is positive
//! definite) - exact for ellipses and for the hyperbolas of splats seen edge-on, where the
//! loose box is the whole image. Both regions are grown by a relative 1e-3 so that rounding
//! never drops a pixel. Pairs are then sorted once by (tile, depth, splat).

use crate::project::Proj;
use crate::raster::TILE;
use rayon::prelude::*;

/// The quadratic a x^2 + 2b xy + c y^2 + 2d x + 2e y + f of a splat's conic.
#[derive(Clone, Copy, Debug)]
struct Quad {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    e: f64,
    f: f64,
}

impl Quad {
    fn new(p: &Proj, cut2: f64) -> Quad {
        let t = &p.t;
        let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        // Columns of adj(T): t1 x t2, t2 x t0, t0 x t1 (q = hu x hv = adj(T) (x, y, 1)).
        let cols = [cross(t[1], t[2]), cross(t[2], t[0]), cross(t[0], t[1])];
        let qab = |a: usize, b: usize| cols[a][0] * cols[b][0] + cols[a][1] * cols[b][1] - cut2 * cols[a][2] * cols[b][2];
        Quad { a: qab(0, 0), b: qab(0, 1), c: qab(1, 1), d: qab(0, 2), e: qab(1, 2), f: qab(2, 2) }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        self.a * x * x + 2.0 * self.b * x * y + self.c * y * y + 2.0 * self.d * x + 2.0 * self.e * y + self.f
    }

    /// Minimum over the rectangle [x0, x1] x [y0, y1].
    fn min_over(&self, [x0, x1, y0, y1]: [f64; 4]) -> f64 {
        let mut m = self.at(x0, y0).min(self.at(x1, y0)).min(self.at(x0, y1)).min(self.at(x1, y1));
        if self.c > 0.0 {
            for x in [x0, x1] {
                let y = (-(self.b * x + self.e) / self.c).clamp(y0, y1);
                m = m.min(self.at(x, y));
            }
        }
        if self.a > 0.0 {
            for y in [y0, y1] {
                let x = (-(self.b * y + self.d) / self.a).clamp(x0, x1);
                m = m.min(self.at(x, y));
            }
        }
        let det = self.a * self.c - self.b * self.b;
        if self.a > 0.0 && det > 0.0 {
            let x = (self.b * self.e - self.c * self.d) / det;
            let y = (self.b * self.d - self.a * self.e) / det;
            if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
                m = m.min(self.at(x, y));
            }
        }
        m
    }
}

const GROW: f64 = 1e-3;

/// Tiles (row-major index, `tw` tiles per row) where splat `p` reaches alpha 1/255 at some
/// pixel centre of a `w` x `h` image.
pub fn tiles_touched(p: &Proj, w: usize, h: usize, out: &mut Vec<u32>) {
    if !p.visible {
        return;
    }
    let tw = w.div_ceil(TILE);
    let cut2 = p.rho_cut * (1.0 + GROW) + GROW;
    let disc2 = 0.5 * cut2;
    let q = Quad::new(p, cut2);
    let [x0, x1, y0, y1] = p.bbox;
    for ty in y0 / TILE..=(y1 - 1) / TILE {
        for tx in x0 / TILE..=(x1 - 1) / TILE {
            let r = [
                (tx * TILE) as f64 + 0.5,
                (((tx + 1) * TILE).min(w)) as f64 - 0.5,
                (ty * TILE) as f64 + 0.5,
                (((ty + 1) * TILE).min(h)) as f64 - 0.5,
            ];
            let ddx = (p.c2d[0] - p.c2d[0].clamp(r[0], r[1])).abs();
            let ddy = (p.c2d[1] - p.c2d[1].clamp(r[2], r[3])).abs();
            if ddx * ddx + ddy * ddy <= disc2 || q.min_over(r) <= 0.0 {
                out.push((ty * tw + tx) as u32);
            }
        }
    }
}

/// The per-view tile lists: `pairs[ranges[t].0..ranges[t].1]` are the splats (indices into
/// `vis`) of tile t, front to back (ties by index, so the order never depends on threads).
/// The other fields are `bin`'s working buffers, kept for the next view.
#[derive(Clone, Default)]
pub struct Bins {
    pub pairs: Vec<u32>,
    pub ranges: Vec<(usize, usize)>,
    /// Per chunk of visible splats: the tiles each touches, flat, and how many each has.
    chunks: Vec<(Vec<u32>, Vec<u32>)>,
    /// (depth bits, visible slot) per pair, bucketed by tile.
    keys: Vec<u64>,
    fill: Vec<usize>,
}

/// Splats of a chunk of `bin`'s per-splat pass (a vector per splat costs an allocation each).
const CHUNK: usize = 2048;

/// Bins the visible splats `vis` of `proj` into `b`, reusing its buffers.
pub fn bin(proj: &[Proj], vis: &[u32], w: usize, h: usize, b: &mut Bins) {
    let n_tiles = w.div_ceil(TILE) * h.div_ceil(TILE);
    // Tiles per splat in parallel, in chunks of splats that each keep one flat list and a
    // count per splat.
    let nc = vis.len().div_ceil(CHUNK);
    if b.chunks.len() < nc {
        b.chunks.resize_with(nc, Default::default);
    }
    let chunks = &mut b.chunks[..nc];
    vis.par_chunks(CHUNK).zip(chunks.par_iter_mut()).for_each(|(c, (tiles, counts))| {
        tiles.clear();
        counts.clear();
        for &i in c {
            let before = tiles.len();
            tiles_touched(&proj[i as usize], w, h, tiles);
            counts.push((tiles.len() - before) as u32);
        }
    });
    // Bucket the pairs by tile (a counting sort, in splat order), then sort each tile's
    // bucket by (depth, splat) in parallel: a few hundred keys per tile sort in cache, where
    // one global sort of all pairs does not.
    b.ranges.clear();
    b.ranges.resize(n_tiles, (0, 0));
    for (tiles, _) in chunks.iter() {
        for &t in tiles {
            b.ranges[t as usize].1 += 1;
        }
    }
    let mut at = 0;
    for r in b.ranges.iter_mut() {
        *r = (at, at + r.1);
        at = r.1;
    }
    b.fill.clear();
    b.fill.extend(b.ranges.iter().map(|r| r.0));
    b.keys.clear();
    b.keys.resize(at, 0);
    for (ci, (tiles, counts)) in chunks.iter().enumerate() {
        let mut tiles = tiles.iter();
        for (k, &n) in counts.iter().enumerate() {
            let v = ci * CHUNK + k;
            // Visible splats lie beyond the near plane, so depth > 0 and its bits sort as it does.
            let d = ((proj[vis[v] as usize].depth as f32).to_bits() as u64) << 32;
            for &t in tiles.by_ref().take(n as usize) {
                b.keys[b.fill[t as usize]] = d | v as u64;
                b.fill[t as usize] += 1;
            }
        }
    }
    super::ranges::par_ranges_mut(&mut b.keys, &b.ranges, |_, bucket| bucket.sort_unstable());
    b.pairs.clear();
    b.pairs.extend(b.keys.iter().map(|&k| k as u32));
}
