//! Depth and direct alignment metrics. Depth maps are z-depth, row-major, 0 = invalid.

use serde::Serialize;
use uf_geom::sampling::Bilinear;
use uf_geom::{Camera, DVec2};

/// A camera with one depth map.
pub struct View<'a> {
    pub cam: &'a Camera,
    pub depth: &'a [f32],
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DepthStats {
    pub abs_rel: f64,
    pub delta1: f64,
    pub pixels: usize,
}

/// AbsRel = mean |p - g| / g and the fraction with max(p/g, g/p) < 1.25, over pixels with
/// valid ground truth (a missing prediction counts as a full error).
pub fn abs_rel_delta(pred: &[f32], gt: &[f32]) -> DepthStats {
    let (mut s, mut d, mut n) = (0.0, 0usize, 0usize);
    for (&p, &g) in pred.iter().zip(gt) {
        if g <= 0.0 || !g.is_finite() {
            continue;
        }
        n += 1;
        let (p, g) = (p as f64, g as f64);
        if p > 0.0 && p.is_finite() {
            s += (p - g).abs() / g;
            if (p / g).max(g / p) < 1.25 {
                d += 1;
            }
        } else {
            s += 1.0;
        }
    }
    let nf = n.max(1) as f64;
    DepthStats { abs_rel: s / nf, delta1: d as f64 / nf, pixels: n }
}

/// Pixels of `a` that ground truth says are visible in `b`: the GT point reprojects inside b
/// and b's GT depth there agrees within 1 %. Returns (pixel index in a, continuous uv in b).
pub fn covisible(a: &View, b: &View) -> Vec<(usize, DVec2)> {
    let w = a.cam.width;
    let mut out = Vec::new();
    for (i, &z) in a.depth.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let p = a.cam.unproject_pixel(i % w, i / w, z as f64);
        let Some((uv, zb)) = b.cam.project(p) else { continue };
        let Some(t) = Bilinear::at(uv.x, uv.y, b.cam.width, b.cam.height) else { continue };
        let g = b.depth[t.nearest()] as f64;
        if g > 0.0 && (g - zb).abs() < 0.01 * zb {
            out.push((i, uv));
        }
    }
    out
}

/// Fraction of reprojected pixels whose cross-view depth order is violated: view k's point,
/// reprojected into j, lies in front of j's recorded surface by more than `tol` (relative).
/// Counts over all ordered pairs (k, j), k != j, of pixels that land inside j. j's surface
/// is the minimum depth of the four pixels around the landing point.
pub fn order_violation_rate(views: &[View], tol: f64) -> f64 {
    let (mut bad, mut n) = (0usize, 0usize);
    for (k, a) in views.iter().enumerate() {
        for (j, b) in views.iter().enumerate() {
            if k == j {
                continue;
            }
            let w = a.cam.width;
            for (i, &z) in a.depth.iter().enumerate() {
                if z <= 0.0 {
                    continue;
                }
                let p = a.cam.unproject_pixel(i % w, i / w, z as f64);
                let Some((uv, zj)) = b.cam.project(p) else { continue };
                let Some(t) = Bilinear::at(uv.x, uv.y, b.cam.width, b.cam.height) else { continue };
                // The nearest of the four surrounding surface samples: a violation needs the whole
                // neighbourhood to lie behind the point (robust to slopes and edges).
                let d = t.idx.iter().map(|&q| b.depth[q] as f64).fold(f64::INFINITY, f64::min);
                if d <= 0.0 {
                    continue;
                }
                n += 1;
                if (d - zj) / d > tol {
                    bad += 1;
                }
            }
        }
    }
    bad as f64 / n.max(1) as f64
}

/// Bilinear in inverse depth (exact on planes) where the four taps agree within 5 %, else
/// the nearest tap (no blending across depth edges).
fn edge_aware_sample(t: &Bilinear, d: &[f32]) -> f64 {
    let v = t.idx.map(|i| d[i] as f64);
    let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
    if lo <= 0.0 || hi > 1.05 * lo {
        return d[t.nearest()] as f64;
    }
    1.0 / (0..4).map(|k| t.w[k] / v[k]).sum::<f64>()
}

/// Mean L1 pixel error of the forward-backward correspondence induced by the depths: a pixel
/// of k goes to j with k's depth, comes back with j's depth (sampled bilinearly), and lands at
/// some pixel of k; evaluated on the given covisible pixel lists (from ground truth, so
/// that every method is scored on the same pixels).
pub fn reprojection_consistency(pairs: &[(usize, usize, Vec<(usize, DVec2)>)], cams: &[&Camera], depths: &[&[f32]]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (k, j, px) in pairs {
        let (ck, cj) = (cams[*k], cams[*j]);
        let w = ck.width;
        for &(i, _) in px {
            let z = depths[*k][i] as f64;
            let u0 = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let Some((uv, _)) = cj.project(ck.unproject(u0, z)) else {
                s += 10.0;
                n += 1;
                continue;
            };
            let back = Bilinear::at(uv.x, uv.y, cj.width, cj.height).map(|t| edge_aware_sample(&t, depths[*j])).filter(|&d| d > 0.0);
            n += 1;
            match back.and_then(|d| ck.project(cj.unproject(uv, d))) {
                Some((ub, _)) => s += (ub.x - u0.x).abs() + (ub.y - u0.y).abs(),
                None => s += 10.0, // left the image: a capped penalty
            }
        }
    }
    s / n.max(1) as f64
}

/// Flow-warped depth error between frames t and t+1 of one view: pixels follow the ground
/// truth flow; the predicted temporal change of depth is compared with the true change,
/// relative to the true depth. `static_mask` restricts to static pixels (flicker) when given.
/// Pixels whose GT target is occluded (GT depth change above 10 %) are skipped.
pub fn flow_warped_error(
    pred_t: &[f32],
    pred_t1: &[f32],
    gt_t: &[f32],
    gt_t1: &[f32],
    flow: &[f32],
    w: usize,
    h: usize,
    static_mask: Option<&[bool]>,
) -> (f64, usize) {
    let (mut s, mut n) = (0.0, 0usize);
    for i in 0..w * h {
        if let Some(m) = static_mask {
            if !m[i] {
                continue;
            }
        }
        let g0 = gt_t[i] as f64;
        if g0 <= 0.0 {
            continue;
        }
        let (u, v) = ((i % w) as f64 + 0.5 + flow[2 * i] as f64, (i / w) as f64 + 0.5 + flow[2 * i + 1] as f64);
        let Some(t) = Bilinear::at(u, v, w, h) else { continue };
        let j = t.nearest();
        let g1 = gt_t1[j] as f64;
        if g1 <= 0.0 || (g1 - g0).abs() > 0.1 * g0 {
            continue;
        }
        let dp = pred_t1[j] as f64 - pred_t[i] as f64;
        s += (dp - (g1 - g0)).abs() / g0;
        n += 1;
    }
    (s / n.max(1) as f64, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::{DVec3, Split};

    #[test]
    fn abs_rel_of_a_known_scale_error() {
        let gt = vec![1.0f32, 2.0, 4.0, 0.0];
        let pred: Vec<f32> = gt.iter().map(|g| g * 1.1).collect();
        let s = abs_rel_delta(&pred, &gt);
        assert!((s.abs_rel - 0.1).abs() < 1e-6 && s.delta1 == 1.0 && s.pixels == 3);
        let pred: Vec<f32> = gt.iter().map(|g| g * 1.3).collect();
        assert_eq!(abs_rel_delta(&pred, &gt).delta1, 0.0);
        assert_eq!(abs_rel_delta(&gt, &gt).abs_rel, 0.0);
    }

    fn plane_views(scale_b: f32) -> (Vec<Camera>, Vec<Vec<f32>>) {
        // Two cameras looking at the plane y = 0 from 90 degrees apart in azimuth.
        let c0 = Camera::look_at("a", Split::Train, 32, 24, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
        let c1 = Camera::look_at("b", Split::Train, 32, 24, 60.0, DVec3::new(2.1, -2.1, 1.0), DVec3::ZERO, DVec3::Z);
        let depth_of = |c: &Camera| -> Vec<f32> {
            (0..c.width * c.height)
                .map(|i| {
                    let (o, d) = c.ray(DVec2::new((i % c.width) as f64 + 0.5, (i / c.width) as f64 + 0.5));
                    let t = -o.y / d.y;
                    if t > 0.0 {
                        t as f32
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let d0 = depth_of(&c0);
        let d1: Vec<f32> = depth_of(&c1).iter().map(|z| z * scale_b).collect();
        (vec![c0, c1], vec![d0, d1])
    }

    #[test]
    fn consistent_depths_have_no_violations_and_zero_reprojection_error() {
        let (cams, d) = plane_views(1.0);
        let views: Vec<View> = cams.iter().zip(&d).map(|(cam, depth)| View { cam, depth }).collect();
        assert!(order_violation_rate(&views, 0.01) < 0.01);
        let pairs = vec![(0, 1, covisible(&views[0], &views[1]))];
        assert!(pairs[0].2.len() > 100);
        let e = reprojection_consistency(&pairs, &[&cams[0], &cams[1]], &[&d[0], &d[1]]);
        // Exact up to pixels where the 5 % edge test falls back to the nearest tap.
        assert!(e < 0.1, "{e}");
        // Pushing view b's surface 20 % farther makes a's points lie in front of it.
        let (_, d2) = plane_views(1.2);
        let views2 = [View { cam: &cams[0], depth: &d[0] }, View { cam: &cams[1], depth: &d2[1] }];
        assert!(order_violation_rate(&views2, 0.01) > 0.3);
        assert!(reprojection_consistency(&pairs, &[&cams[0], &cams[1]], &[&d[0], &d2[1]]) > 0.5);
    }

    #[test]
    fn flow_warped_error_measures_flicker() {
        let (w, h) = (4, 3);
        let gt = vec![2.0f32; 12];
        let flow = vec![0.0f32; 24];
        let p0 = vec![2.0f32; 12];
        let p1 = vec![2.2f32; 12];
        let (e, n) = flow_warped_error(&p0, &p1, &gt, &gt, &flow, w, h, None);
        assert_eq!(n, 12);
        assert!((e - 0.1).abs() < 1e-6);
        assert_eq!(flow_warped_error(&p0, &p0, &gt, &gt, &flow, w, h, None).0, 0.0);
    }
}
