//! Which pixels of each view another training camera confirms, by the views' own depth maps
//! (no ground truth): it sees the point at the depth its own map holds there, within a
//! tolerance. Where no camera sees it, nothing across views checks the depth, and an aligned
//! depth there rests on the prior and the reference alone (docs/BENCHMARKS.md, session 34:
//! with three cameras and a triangulated reference, 63-65 % of each view, holding most of the
//! error).

use crate::depth::View;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use uf_geom::sampling::Bilinear;
use uf_geom::Camera;

/// A point within this fraction of another view's surface is confirmed by it: the aligned
/// depth's cross-view disagreement on covisible surfaces is a few percent
/// (`Consistency::cross_view_abs_rel`), so a tighter test would leave seen surfaces unconfirmed.
pub const SEEN_TOL: f64 = 0.05;

/// Pixel counts of one view over its frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ViewCoverage {
    /// Pixels with a positive, finite depth.
    pub pixels: usize,
    /// Of those, pixels whose point no other camera confirms: outside its image, or off its
    /// surface by more than the tolerance (behind it: hidden; in front: the views disagree).
    pub single_view: usize,
    /// Of those, pixels whose point lies outside every other camera's image (behind it or off
    /// its sides), whatever the depth maps say.
    pub outside: usize,
}

/// The shares `metrics.json` records per camera: unconfirmed (`single_view`) and outside.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoverageShare {
    pub single_view_share: f64,
    pub outside_share: f64,
}

impl std::ops::Add for ViewCoverage {
    type Output = ViewCoverage;
    fn add(self, o: ViewCoverage) -> ViewCoverage {
        ViewCoverage { pixels: self.pixels + o.pixels, single_view: self.single_view + o.single_view, outside: self.outside + o.outside }
    }
}

impl ViewCoverage {
    pub fn share(&self) -> CoverageShare {
        let n = self.pixels.max(1) as f64;
        CoverageShare { single_view_share: self.single_view as f64 / n, outside_share: self.outside as f64 / n }
    }
}

/// One frame of view `k` against the frame's other views.
pub fn view_coverage(views: &[View], k: usize, tol: f64) -> ViewCoverage {
    let a = &views[k];
    let w = a.cam.width;
    let mut c = ViewCoverage::default();
    for (i, &z) in a.depth.iter().enumerate() {
        if !(z > 0.0 && z.is_finite()) {
            continue;
        }
        c.pixels += 1;
        let p = a.cam.unproject_pixel(i % w, i / w, z as f64);
        let (mut inside, mut seen) = (false, false);
        for (j, b) in views.iter().enumerate() {
            if j == k {
                continue;
            }
            let Some((uv, zb)) = b.cam.project(p) else { continue };
            if !b.cam.contains(uv) {
                continue;
            }
            inside = true;
            // b's surface there: the range of the four taps around the landing point (the
            // pixel itself on the image's outer half-pixel). A point in that range, widened by
            // the tolerance, is on b's surface: across a depth edge or a slope steeper than the
            // grid resolves it could lie between the samples. In front of it by more, the two
            // views contradict each other; behind it, b sees something else. Neither confirms.
            let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
            let mut take = |d: f32| {
                if d > 0.0 && d.is_finite() {
                    (lo, hi) = (lo.min(d as f64), hi.max(d as f64));
                }
            };
            match Bilinear::at(uv.x, uv.y, b.cam.width, b.cam.height) {
                Some(t) => t.idx.iter().for_each(|&q| take(b.depth[q])),
                None => take(b.depth[(uv.y as usize).min(b.cam.height - 1) * b.cam.width + (uv.x as usize).min(b.cam.width - 1)]),
            }
            if lo.is_finite() && zb >= lo * (1.0 - tol) && zb <= hi * (1.0 + tol) {
                seen = true;
                break;
            }
        }
        c.single_view += usize::from(!seen);
        c.outside += usize::from(!inside);
    }
    c
}

/// Per view (the order of `cams`), over every frame: `depth[v][f]` is view v's depth map at
/// frame f, each the size of its camera.
pub fn coverage(cams: &[&Camera], depth: &[Vec<&[f32]>], tol: f64) -> Vec<ViewCoverage> {
    let nv = cams.len();
    let frames = depth.first().map_or(0, |d| d.len());
    let jobs: Vec<(usize, usize)> = (0..nv).flat_map(|v| (0..frames).map(move |f| (v, f))).collect();
    let per: Vec<ViewCoverage> = jobs
        .par_iter()
        .map(|&(v, f)| {
            let views: Vec<View> = (0..nv).map(|j| View { cam: cams[j], depth: depth[j][f] }).collect();
            view_coverage(&views, v, tol)
        })
        .collect();
    (0..nv).map(|v| per[v * frames..(v + 1) * frames].iter().fold(ViewCoverage::default(), |s, &c| s + c)).collect()
}

/// `coverage` at [`SEEN_TOL`] as the shares per camera name, as metrics.json and `eval`
/// record them.
pub fn shares(cams: &[&Camera], depth: &[Vec<&[f32]>]) -> BTreeMap<String, CoverageShare> {
    cams.iter().zip(coverage(cams, depth, SEEN_TOL)).map(|(cam, c)| (cam.name.clone(), c.share())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::{DVec3, Split};

    /// Two cameras side by side, both facing a fronto-parallel plane at z-depth 3 along +y;
    /// camera b sits `base` to the right, so a point at column u in a lands at u - s in b,
    /// s = base fx / 3 pixels.
    fn pair(base: f64) -> (Camera, Camera) {
        let look =
            |x: f64, n: &str| Camera::look_at(n, Split::Train, 48, 32, 60.0, DVec3::new(x, -3.0, 0.0), DVec3::new(x, 0.0, 0.0), DVec3::Z);
        (look(0.0, "a"), look(base, "b"))
    }

    #[test]
    fn a_strip_the_other_camera_cannot_see_is_single_view() {
        // Choose the base so that the shift is s = 10.25 px. a's column c (centre c + 0.5)
        // lands at c + 0.5 - s in b: outside b for c + 0.5 < s, i.e. columns 0..=9. b's column c
        // lands at c + 0.5 + s in a: outside a for c + 0.5 + s >= 48, columns 38..=47.
        let (a0, _) = pair(1.0);
        let base = 10.25 * 3.0 / a0.fx;
        let (a, b) = pair(base);
        let plane = vec![3.0f32; 48 * 32];
        let d: Vec<Vec<&[f32]>> = vec![vec![&plane], vec![&plane]];
        let c = coverage(&[&a, &b], &d, SEEN_TOL);
        for v in &c {
            assert_eq!(v.pixels, 48 * 32);
            assert_eq!(v.single_view, 10 * 32, "{c:?}");
            assert_eq!(v.outside, 10 * 32, "{c:?}");
        }
        let s = c[0].share();
        assert!((s.single_view_share - 10.0 / 48.0).abs() < 1e-12);
    }

    #[test]
    fn a_point_off_the_other_views_surface_is_unconfirmed_but_inside() {
        // b's columns 20..=30 hold a nearer surface (depth 1.5). a's column c lands at
        // x = c - 10.25 in b's pixel-centre coordinates; its four taps are columns c - 11 and
        // c - 10, all inside 20..=30 for c in 31..=40: 10 more columns hidden, none outside
        // (where the taps straddle the band's edge, the plane behind is within their range).
        let (a0, _) = pair(1.0);
        let (a, b) = pair(10.25 * 3.0 / a0.fx);
        let plane = vec![3.0f32; 48 * 32];
        let mut near = plane.clone();
        for r in 0..32 {
            near[r * 48 + 20..=r * 48 + 30].fill(1.5);
        }
        let d: Vec<Vec<&[f32]>> = vec![vec![&plane], vec![&near]];
        let c = coverage(&[&a, &b], &d, SEEN_TOL);
        assert_eq!(c[0].outside, 10 * 32);
        assert_eq!(c[0].single_view, (10 + 10) * 32, "{c:?}");
        // A surface 4 % nearer than the point is within the tolerance: seen.
        near.iter_mut().filter(|z| **z == 1.5).for_each(|z| *z = 3.0 / 1.04);
        let d: Vec<Vec<&[f32]>> = vec![vec![&plane], vec![&near]];
        assert_eq!(coverage(&[&a, &b], &d, SEEN_TOL)[0].single_view, 10 * 32);
        // A farther surface there (depth 6): a's points lie in front of what b sees, the two
        // views disagree, and the same 10 columns are unconfirmed.
        near.iter_mut().filter(|z| **z < 3.0).for_each(|z| *z = 6.0);
        let d: Vec<Vec<&[f32]>> = vec![vec![&plane], vec![&near]];
        let c = coverage(&[&a, &b], &d, SEEN_TOL);
        assert_eq!((c[0].single_view, c[0].outside), ((10 + 10) * 32, 10 * 32), "{c:?}");
    }

    #[test]
    fn invalid_depth_is_not_counted_and_one_camera_is_all_single_view() {
        let (a, _) = pair(1.0);
        let mut d = vec![3.0f32; 48 * 32];
        d[0] = 0.0;
        d[1] = f32::NAN;
        let c = coverage(&[&a], &[vec![&d]], SEEN_TOL);
        assert_eq!(c[0], ViewCoverage { pixels: 48 * 32 - 2, single_view: 48 * 32 - 2, outside: 48 * 32 - 2 });
    }
}
