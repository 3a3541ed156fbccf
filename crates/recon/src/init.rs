//! Initial canonical Gaussians: from the aligned depth of the training cameras at the
//! canonical (first training) frame, from the scene's reference geometry, or at random.

use rand::Rng;
use uf_geom::{Camera, DVec3};
use uf_io::RgbImage;
use uf_splat::Gaussians;

/// Inverse sigmoid of the initial opacity 0.1 (3DGS).
pub const INIT_OPACITY_LOGIT: f64 = -2.1972245773362196;

/// Quaternion (w, x, y, z) rotating +z onto `n`.
pub fn quat_from_normal(n: DVec3) -> [f64; 4] {
    let n = n.normalize_or(DVec3::Z);
    let d = DVec3::Z.dot(n);
    if d < -0.999999 {
        return [0.0, 1.0, 0.0, 0.0];
    }
    let a = DVec3::Z.cross(n);
    let q = [1.0 + d, a.x, a.y, a.z];
    let l = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / l)
}

/// One splat per `stride`-th pixel with depth > 0: position on the surface, oriented by the
/// depth-map normal, sized to the pixel footprint, coloured from the image.
pub fn from_depth(g: &mut Gaussians, cam: &Camera, depth: &[f32], img: &RgbImage, stride: usize) {
    let (w, h) = (cam.width, cam.height);
    let p = |x: usize, y: usize| cam.unproject_pixel(x, y, depth[y * w + x] as f64);
    for y in (1..h - 1).step_by(stride) {
        for x in (1..w - 1).step_by(stride) {
            let z = depth[y * w + x] as f64;
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            // Tangents from neighbours on the same surface (fall back to the pixel itself).
            let nb = |xx: usize, yy: usize| if depth[yy * w + xx] > 0.0 { p(xx, yy) } else { p(x, y) };
            let c = p(x, y);
            let tx = nb(x + 1, y) - nb(x - 1, y);
            let ty = nb(x, y + 1) - nb(x, y - 1);
            let n = tx.cross(ty);
            // Scale = the spacing of neighbouring samples (3DGS uses the mean distance to the 3 nearest
            // neighbours, which on a pixel grid is this spacing).
            let s = (z / cam.fx * stride as f64).max(1e-4).ln();
            let col = img.get(x, y);
            g.push(c.to_array(), quat_from_normal(n), [s, s], INIT_OPACITY_LOGIT, [col[0] as f64, col[1] as f64, col[2] as f64]);
        }
    }
}

/// Adds splats for surfaces that frame `f` reveals behind frame 0's (static cameras: the pixel's
/// depth grew by more than 5 %), so that the background an actor uncovers is represented.
pub fn disoccluded(g: &mut Gaussians, cam: &Camera, depth0: &[f32], depth_f: &[f32], img: &RgbImage, stride: usize) {
    let mask: Vec<bool> = depth_f.iter().zip(depth0).map(|(&df, &d0)| df > 1.05 * d0).collect();
    from_masked_depth(g, cam, depth_f, &mask, img, stride);
}

/// Where a camera's frames differ from its static background (static cameras): a pixel whose
/// depth is nearer than the per-pixel temporal median by more than `depth_tol` (relative), or
/// whose colour differs from the median colour by more than `colour_tol` without being farther.
pub struct Background {
    /// Per-pixel temporal median of the depth and of each colour channel.
    pub depth: Vec<f32>,
    pub colour: RgbImage,
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

impl Background {
    pub fn new(depths: &[&[f32]], images: &[&RgbImage]) -> Background {
        let (w, h) = (images[0].width, images[0].height);
        let n = w * h;
        let mut buf = vec![0.0f32; depths.len()];
        let mut depth = vec![0.0f32; n];
        let mut colour = RgbImage { width: w, height: h, data: vec![0.0; 3 * n] };
        for i in 0..n {
            buf.iter_mut().zip(depths).for_each(|(b, d)| *b = d[i]);
            depth[i] = median(&mut buf);
            for k in 0..3 {
                buf.iter_mut().zip(images).for_each(|(b, im)| *b = im.data[3 * i + k]);
                colour.data[3 * i + k] = median(&mut buf);
            }
        }
        Background { depth, colour }
    }

    /// The moving-part mask of one frame, dilated by one pixel.
    pub fn dynamic_mask(&self, depth: &[f32], img: &RgbImage, depth_tol: f32, colour_tol: f32) -> Vec<bool> {
        let (w, h) = (img.width, img.height);
        let raw: Vec<bool> = (0..w * h)
            .map(|i| {
                let (d, b) = (depth[i], self.depth[i]);
                if !(d > 0.0 && b > 0.0) {
                    return false;
                }
                let rel = (d - b) / b;
                let dc = (0..3).map(|k| (img.data[3 * i + k] - self.colour.data[3 * i + k]).abs()).fold(0.0f32, f32::max);
                rel < -depth_tol || (dc > colour_tol && rel < depth_tol)
            })
            .collect();
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dx| {
                        let (xx, yy) = (x + dx, y + dy);
                        xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h && raw[yy as usize * w + xx as usize]
                    })
                })
            })
            .collect()
    }
}

/// `from_depth` on the pixels of `mask` only (a frame's moving parts, a disocclusion); returns
/// how many splats were added.
pub fn from_masked_depth(g: &mut Gaussians, cam: &Camera, depth: &[f32], mask: &[bool], img: &RgbImage, stride: usize) -> usize {
    let masked: Vec<f32> = depth.iter().zip(mask).map(|(&d, &m)| if m { d } else { 0.0 }).collect();
    let n0 = g.len();
    from_depth(g, cam, &masked, img, stride);
    g.len() - n0
}

/// One splat per point (3DGS / 2DGS from SfM points): scale the root of the mean squared
/// distance to the 3 nearest other points (3DGS `distCUDA2`, floored at 1e-7), random
/// orientation (2DGS), opacity 0.1, the given colour.
pub fn from_points(g: &mut Gaussians, points: &[[f64; 3]], colours: &[[f64; 3]], rng: &mut impl Rng) {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    if points.is_empty() {
        return;
    }
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(points);
    let k = points.len().min(4);
    for (p, c) in points.iter().zip(colours) {
        // The query point itself comes back first (distance 0).
        let nn = tree.nearest_n::<SquaredEuclidean>(p, std::num::NonZero::new(k).expect("k >= 1"));
        let others: Vec<f64> = nn.iter().skip(1).map(|n| n.distance).collect();
        let d2 = if others.is_empty() { 1e-2 } else { others.iter().sum::<f64>() / others.len() as f64 };
        let s = d2.max(1e-7).sqrt().ln();
        let q = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
        g.push(*p, q, [s, s], INIT_OPACITY_LOGIT, *c);
    }
}

/// `n` random splats inside a box, random orientation, grey, sized to their mean spacing
/// (3DGS's nearest-neighbour scale of a uniform cloud: (volume / n)^(1/3)).
pub fn random(g: &mut Gaussians, lo: DVec3, hi: DVec3, n: usize, rng: &mut impl Rng) {
    let v = hi - lo;
    let scale = (v.x * v.y * v.z / n.max(1) as f64).cbrt().max(1e-6);
    for _ in 0..n {
        let p = DVec3::new(rng.gen_range(lo.x..hi.x), rng.gen_range(lo.y..hi.y), rng.gen_range(lo.z..hi.z));
        let q = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
        g.push(p.to_array(), q, [scale.ln(), scale.ln()], INIT_OPACITY_LOGIT, [0.5, 0.5, 0.5]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_is_the_temporal_median_and_the_mask_finds_what_moved() {
        // 8x8 wall at depth 4, grey; a 2x2 red block at depth 2 passes by over five frames.
        let (w, h) = (8, 8);
        let mut depths = Vec::new();
        let mut images = Vec::new();
        for f in 0..5 {
            let mut d = vec![4.0f32; w * h];
            let mut im = RgbImage { width: w, height: h, data: vec![0.5; 3 * w * h] };
            for (x, y) in [(f, 3), (f + 1, 3), (f, 4), (f + 1, 4)] {
                d[y * w + x] = 2.0;
                im.data[3 * (y * w + x)] = 1.0;
            }
            depths.push(d);
            images.push(im);
        }
        let bg = Background::new(&depths.iter().map(|d| d.as_slice()).collect::<Vec<_>>(), &images.iter().collect::<Vec<_>>());
        assert!(bg.depth.iter().all(|&d| d == 4.0));
        assert!(bg.colour.data.iter().all(|&c| c == 0.5));
        let m = bg.dynamic_mask(&depths[2], &images[2], 0.1, 0.1);
        // The block (columns 2-3, rows 3-4) dilated by one pixel: columns 1-4, rows 2-5.
        for y in 0..h {
            for x in 0..w {
                assert_eq!(m[y * w + x], (1..=4).contains(&x) && (2..=5).contains(&y), "({x}, {y})");
            }
        }
    }

    #[test]
    fn point_splats_are_sized_by_their_three_nearest_neighbours() {
        // A unit-spaced 3 x 3 x 3 lattice: the centre's 3 nearest are at distance 1; a corner's too.
        let pts: Vec<[f64; 3]> = (0..27).map(|i| [(i % 3) as f64, ((i / 3) % 3) as f64, (i / 9) as f64]).collect();
        let mut g = Gaussians::default();
        from_points(&mut g, &pts, &vec![[0.2, 0.4, 0.6]; 27], &mut rand_pcg::Pcg64::new(1, 1));
        assert_eq!(g.len(), 27);
        assert!(g.log_scale.iter().all(|s| s[0].abs() < 1e-12 && s[1].abs() < 1e-12));
        assert_eq!(g.mean[13], [1.0, 1.0, 1.0]);
        let rgb = 0.5 + uf_splat::sh::C0 * g.sh[0][0][1];
        assert!((rgb - 0.4).abs() < 1e-12);
        // Coincident points are floored, not zero.
        let mut g = Gaussians::default();
        from_points(&mut g, &[[0.0; 3]; 5], &[[0.5; 3]; 5], &mut rand_pcg::Pcg64::new(1, 1));
        assert!(g.log_scale.iter().all(|s| (s[0] - 1e-7f64.sqrt().ln()).abs() < 1e-9));
    }

    #[test]
    fn quaternion_rotates_z_onto_the_normal() {
        for n in [DVec3::new(0.3, -0.2, 0.9), DVec3::X, -DVec3::Z, DVec3::new(-1.0, 2.0, -0.5)] {
            let q = quat_from_normal(n);
            let r = uf_splat::project::rotation(q);
            let z = DVec3::new(r[0][2], r[1][2], r[2][2]);
            assert!((z - n.normalize()).length() < 1e-9, "{n:?}");
        }
    }
}
