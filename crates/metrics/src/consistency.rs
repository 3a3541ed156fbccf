//! Direct alignment metrics without ground truth (paper appendix, issue 19): computed from the
//! depth maps, the cameras and the images alone, so that `align` reports them on real captures.
//!
//! - Cross-view depth disagreement: every valid pixel of view k is lifted with k's depth and
//!   projected into every other view j; where it lands inside j and is not hidden behind j's
//!   surface (occlusion is not disagreement), the relative difference between its depth in j
//!   and j's depth there, |z' - D_j| / D_j, capped at 1. Points in front of j's surface count in
//!   full: that is the free-space contradiction the depth-order loss fights.
//! - Forward-backward reprojection error (px) over the same pixels: k -> j with k's depth, back
//!   with j's depth.
//! - Temporal consistency along the image motion. The cameras of a scene are static, so image
//!   motion is zero wherever the image does not change: a pixel is static between frames t and
//!   t+1 when the 3x3 mean of its largest channel change is below `STATIC_RGB_TOL`. On those
//!   pixels the error is |D_{t+1} - D_t| / D_t (depth flicker and drift); moving pixels are
//!   left out, which needs no optical flow.
//! - Depth-order violation with its margin: `depth::order_violation_rate`.

use crate::depth::{order_violation_rate, View};
use rayon::prelude::*;
use serde::Serialize;
use uf_geom::sampling::Bilinear;
use uf_geom::{Camera, DVec2};

/// A reprojected point farther than j's surface by more than this (relative) is occluded in j.
pub const OCCLUSION_TOL: f64 = 0.05;
/// Largest 3x3-mean colour change (of [0, 1] channels) of a pixel counted as static.
pub const STATIC_RGB_TOL: f32 = 0.02;

/// The ground-truth-free metrics of one set of depth maps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Consistency {
    /// Mean capped |z' - D_j| / D_j over the reprojected, unoccluded pixels.
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub cross_view_abs_rel: f64,
    /// Fraction of those pixels that agree within 2 %.
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub cross_view_agree: f64,
    pub cross_view_pixels: usize,
    /// Mean L1 forward-backward reprojection error over the same pixels (pixels; 10 when the
    /// way back leaves the image).
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub reprojection_px: f64,
    /// Mean |D_{t+1} - D_t| / D_t over static pixels of consecutive frames (0 for one frame).
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub temporal_abs_rel: f64,
    pub temporal_pixels: usize,
    /// Depth-order violation rate at margin `order_margin`.
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub order_violation: f64,
    #[serde(deserialize_with = "crate::json::nan_if_null")]
    pub order_margin: f64,
}

/// j's surface depth met by a point at depth `z` landing at `t`, and the relative residual
/// (z - s) / s: the inverse-depth bilinear surface where the four taps agree within 5 % (exact
/// on planes), else, across a depth edge or a slope steeper than the pixel grid resolves, the
/// depth in the taps' range [lo, hi] nearest to z (a point inside the range could lie on the
/// surface between the samples). None where a tap is invalid.
fn surface(t: &Bilinear, d: &[f32], z: f64) -> Option<(f64, f64)> {
    let v = t.idx.map(|i| d[i] as f64);
    let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
    if !(lo > 0.0) || !hi.is_finite() {
        return None;
    }
    let s = if hi <= 1.05 * lo { 1.0 / (0..4).map(|k| t.w[k] / v[k]).sum::<f64>() } else { z.clamp(lo, hi) };
    Some((s, (z - s) / s))
}

/// Sums over one ordered pair (k -> j): (sum of capped errors, agreeing, counted, sum of px).
fn pair_terms(ck: &Camera, dk: &[f32], cj: &Camera, dj: &[f32], stride: usize) -> (f64, usize, usize, f64) {
    let (mut s, mut agree, mut n, mut px) = (0.0, 0usize, 0usize, 0.0);
    let w = ck.width;
    for i in (0..dk.len()).step_by(stride.max(1)) {
        let z = dk[i] as f64;
        if !(z > 0.0) || !z.is_finite() {
            continue;
        }
        let u0 = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let Some((uv, zj)) = cj.project(ck.unproject(u0, z)) else { continue };
        let Some(t) = Bilinear::at(uv.x, uv.y, cj.width, cj.height) else { continue };
        let Some((sj, r)) = surface(&t, dj, zj) else { continue };
        if r > OCCLUSION_TOL {
            continue; // hidden behind j's surface
        }
        n += 1;
        s += r.abs().min(1.0);
        if r.abs() < 0.02 {
            agree += 1;
        }
        px += match ck.project(cj.unproject(uv, sj)) {
            Some((ub, _)) => ((ub.x - u0.x).abs() + (ub.y - u0.y).abs()).min(10.0),
            None => 10.0,
        };
    }
    (s, agree, n, px)
}

/// Static pixels between two images (interleaved RGB in [0, 1]) of size w x h.
pub fn static_pixels(a: &[f32], b: &[f32], w: usize, h: usize) -> Vec<bool> {
    let diff: Vec<f32> = (0..w * h).map(|i| (0..3).map(|c| (a[3 * i + c] - b[3 * i + c]).abs()).fold(0.0, f32::max)).collect();
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            let (mut s, mut n) = (0.0f32, 0.0f32);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        s += diff[yy as usize * w + xx as usize];
                        n += 1.0;
                    }
                }
            }
            s / n < STATIC_RGB_TOL
        })
        .collect()
}

/// The metrics of depth maps `depth[v][f]` (z-depth, 0 = invalid) of static cameras `cams`
/// with their images `images[v][f]` (interleaved RGB). `stride` subsamples the pixels lifted
/// for the cross-view terms (1 = all).
pub fn consistency(cams: &[&Camera], depth: &[Vec<&[f32]>], images: &[Vec<&[f32]>], order_margin: f64, stride: usize) -> Consistency {
    let nv = cams.len();
    let frames = depth.first().map_or(0, |d| d.len());
    // Cross-view terms, per (frame, k, j), in parallel; summed in a fixed order.
    let jobs: Vec<(usize, usize, usize)> =
        (0..frames).flat_map(|f| (0..nv).flat_map(move |k| (0..nv).filter(move |&j| j != k).map(move |j| (f, k, j)))).collect();
    let terms: Vec<(f64, usize, usize, f64)> =
        jobs.par_iter().map(|&(f, k, j)| pair_terms(cams[k], depth[k][f], cams[j], depth[j][f], stride)).collect();
    let (mut s, mut agree, mut n, mut px) = (0.0, 0usize, 0usize, 0.0);
    for t in &terms {
        s += t.0;
        agree += t.1;
        n += t.2;
        px += t.3;
    }
    let viol: f64 = (0..frames)
        .into_par_iter()
        .map(|f| {
            let views: Vec<View> = (0..nv).map(|v| View { cam: cams[v], depth: depth[v][f] }).collect();
            order_violation_rate(&views, order_margin)
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum::<f64>()
        / frames.max(1) as f64;
    // Temporal terms on static pixels.
    let tjobs: Vec<(usize, usize)> = (0..nv).flat_map(|v| (0..frames.saturating_sub(1)).map(move |f| (v, f))).collect();
    let tt: Vec<(f64, usize)> = tjobs
        .par_iter()
        .map(|&(v, f)| {
            let (w, h) = (cams[v].width, cams[v].height);
            let stat = static_pixels(images[v][f], images[v][f + 1], w, h);
            let (d0, d1) = (depth[v][f], depth[v][f + 1]);
            let (mut s, mut n) = (0.0, 0usize);
            for i in 0..w * h {
                let (a, b) = (d0[i] as f64, d1[i] as f64);
                if stat[i] && a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite() {
                    s += ((b - a) / a).abs().min(1.0);
                    n += 1;
                }
            }
            (s, n)
        })
        .collect();
    let (ts, tn) = tt.iter().fold((0.0, 0usize), |(s, n), t| (s + t.0, n + t.1));
    let nf = n.max(1) as f64;
    Consistency {
        cross_view_abs_rel: s / nf,
        cross_view_agree: agree as f64 / nf,
        cross_view_pixels: n,
        reprojection_px: px / nf,
        temporal_abs_rel: ts / tn.max(1) as f64,
        temporal_pixels: tn,
        order_violation: viol,
        order_margin,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::{DVec3, Split};

    /// Two cameras 90 degrees apart seeing the plane y = 0; depths of b scaled by `scale_b`.
    fn plane(scale_b: f32) -> (Vec<Camera>, Vec<Vec<f32>>) {
        let c0 = Camera::look_at("a", Split::Train, 48, 32, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
        let c1 = Camera::look_at("b", Split::Train, 48, 32, 60.0, DVec3::new(2.1, -2.1, 1.0), DVec3::ZERO, DVec3::Z);
        let depth_of = |c: &Camera, s: f32| -> Vec<f32> {
            (0..c.width * c.height)
                .map(|i| {
                    let (o, d) = c.ray(DVec2::new((i % c.width) as f64 + 0.5, (i / c.width) as f64 + 0.5));
                    let t = -o.y / d.y;
                    if t > 0.0 {
                        t as f32 * s // the ray's direction has unit camera z: t is z-depth
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let d = vec![depth_of(&c0, 1.0), depth_of(&c1, scale_b)];
        (vec![c0, c1], d)
    }

    fn run(cams: &[Camera], d: &[Vec<f32>], frames: [f32; 2]) -> Consistency {
        let img = |v: f32, c: &Camera| vec![v; 3 * c.width * c.height];
        let imgs: Vec<Vec<Vec<f32>>> = cams.iter().map(|c| frames.iter().map(|&v| img(v, c)).collect()).collect();
        let cr: Vec<&Camera> = cams.iter().collect();
        // Two frames with the same depth each.
        let dr: Vec<Vec<&[f32]>> = d.iter().map(|x| vec![x.as_slice(), x.as_slice()]).collect();
        let ir: Vec<Vec<&[f32]>> = imgs.iter().map(|p| p.iter().map(|x| x.as_slice()).collect()).collect();
        consistency(&cr, &dr, &ir, 0.02, 1)
    }

    #[test]
    fn consistent_depths_score_zero_and_a_scaled_view_does_not() {
        let (cams, d) = plane(1.0);
        let m = run(&cams, &d, [0.5, 0.5]);
        assert!(m.cross_view_pixels > 500, "{m:?}");
        assert!(m.cross_view_abs_rel < 1e-4 && m.cross_view_agree > 0.999 && m.reprojection_px < 1e-3, "{m:?}");
        assert!(m.temporal_pixels == 2 * 48 * 32 && m.temporal_abs_rel == 0.0 && m.order_violation < 0.01);
        // b 20 % nearer: b's points lie in front of a's surface (counted, ~0.2 each); a's points
        // lie behind b's surface (occluded, not counted). In a's frame b's residual is ~0.14.
        let (_, d2) = plane(0.8);
        let m2 = run(&cams, &d2, [0.5, 0.5]);
        assert!(m2.cross_view_abs_rel > 0.1 && m2.cross_view_agree < 0.05, "{m2:?}");
        assert!(m2.order_violation > 0.3 && m2.reprojection_px > 0.5, "{m2:?}");
        // A changed image is not static: no temporal pixels.
        assert_eq!(run(&cams, &d, [0.2, 0.8]).temporal_pixels, 0);
    }

    #[test]
    fn flicker_on_static_pixels_is_measured() {
        let (cams, d) = plane(1.0);
        let cr: Vec<&Camera> = cams.iter().collect();
        let d1: Vec<Vec<f32>> = d.iter().map(|x| x.iter().map(|z| z * 1.1).collect()).collect();
        let dr: Vec<Vec<&[f32]>> = (0..2).map(|v| vec![d[v].as_slice(), d1[v].as_slice()]).collect();
        let im = vec![0.5f32; 3 * 48 * 32];
        let ir: Vec<Vec<&[f32]>> = (0..2).map(|_| vec![im.as_slice(), im.as_slice()]).collect();
        let m = consistency(&cr, &dr, &ir, 0.02, 1);
        assert!((m.temporal_abs_rel - 0.1).abs() < 1e-5, "{m:?}");
    }
}
