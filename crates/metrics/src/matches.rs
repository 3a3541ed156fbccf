//! Correspondences against ground truth (synth scenes): a match pairs position `uv_a` in
//! camera a with `uv_b` in camera b; the true correspondence of `uv_a` is where a's
//! ground-truth surface point there projects in b, and exists only where b sees that point.
//! Used for the image matches of `prepare --reference triangulate` and for the pixel pairs
//! L_match uses in Stage 1.

use serde::{Deserialize, Serialize};
use uf_geom::Camera;
use uf_geom::DVec2;

/// A match is gross (an outlier) beyond this many pixels from the true correspondence.
pub const OUTLIER_PX: f64 = 3.0;
/// Visible in b: the true point's depth in b agrees with b's true depth at that pixel to this
/// relative tolerance.
const VISIBLE_REL: f64 = 0.02;

/// The distance in pixels from `uv_b` to the true correspondence of `uv_a`, or None where
/// there is none (no depth in a, behind b, outside b, or hidden by b's surface).
/// `gt_a` / `gt_b` are the cameras' true z-depth maps (row-major, 0 = none).
pub fn error_px(a: &Camera, gt_a: &[f32], uv_a: DVec2, b: &Camera, gt_b: &[f32], uv_b: DVec2) -> Option<f64> {
    let at = |c: &Camera, g: &[f32], uv: DVec2| c.contains(uv).then(|| depth_at(c, g, uv)).flatten();
    let z = at(a, gt_a, uv_a)?;
    let (t, zb) = b.project(a.unproject(uv_a, z))?;
    let g = at(b, gt_b, t)?;
    ((zb - g).abs() < VISIBLE_REL * g).then(|| (t - uv_b).length())
}

/// A true depth map's value at the pixel holding `uv` (clamped to the image), None where it
/// has no depth.
pub fn depth_at(c: &Camera, g: &[f32], uv: DVec2) -> Option<f64> {
    Some(g[(uv.y as usize).min(c.height - 1) * c.width + (uv.x as usize).min(c.width - 1)] as f64).filter(|&z| z > 0.0)
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MatchCheck {
    pub matches: usize,
    /// Share within one pixel of the true correspondence.
    pub within_1px: f64,
    /// Share beyond `OUTLIER_PX`, or with no true correspondence (hidden in b): wrong matches.
    pub outlier_rate: f64,
    /// Share whose true point b cannot see (counted among the outliers).
    pub occluded: f64,
    /// Median distance over the inliers (within `OUTLIER_PX`), pixels.
    pub inlier_median_px: f64,
}

impl MatchCheck {
    /// One line for the console.
    pub fn line(&self) -> String {
        format!(
            "{} matches, {:.1}% within 1 px, {:.1}% outliers (> {OUTLIER_PX} px or hidden; {:.1}% hidden), inlier median {:.2} px",
            self.matches,
            100.0 * self.within_1px,
            100.0 * self.outlier_rate,
            100.0 * self.occluded,
            self.inlier_median_px
        )
    }

    /// From each match's `error_px` (None: no true correspondence). None when empty.
    pub fn from_errors(errors: &[Option<f64>]) -> Option<MatchCheck> {
        let n = errors.len();
        if n == 0 {
            return None;
        }
        let share = |k: usize| k as f64 / n as f64;
        let mut inl: Vec<f64> = errors.iter().flatten().copied().filter(|&e| e <= OUTLIER_PX).collect();
        inl.sort_by(f64::total_cmp);
        Some(MatchCheck {
            matches: n,
            within_1px: share(inl.iter().filter(|&&e| e <= 1.0).count()),
            outlier_rate: share(n - inl.len()),
            occluded: share(errors.iter().filter(|e| e.is_none()).count()),
            inlier_median_px: inl.get(inl.len() / 2).copied().unwrap_or(f64::NAN),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::DVec3;
    use uf_geom::Split;

    /// Camera a looks along +y at the plane y = 0 (depth 4 everywhere), camera b 45 degrees
    /// round from it.
    #[test]
    fn true_transfers_are_exact_and_hidden_points_have_none() {
        let look = |eye: DVec3| Camera::look_at("c", Split::Train, 64, 48, 60.0, eye, DVec3::ZERO, DVec3::Z);
        let (a, b) = (look(DVec3::new(0.0, -4.0, 0.0)), look(DVec3::new(2.83, -2.83, 0.0)));
        let gt_a = vec![4.0f32; 64 * 48];
        let plane_in_b: Vec<f32> = (0..64 * 48)
            .map(|i| {
                let (o, d) = b.ray(DVec2::new((i % 64) as f64 + 0.5, (i / 64) as f64 + 0.5));
                (-o.y / d.y) as f32
            })
            .collect();
        let uv = DVec2::new(20.5, 30.5);
        let t = b.project(a.unproject(uv, 4.0)).unwrap().0;
        // Exact transfer: a match 1 px off (0.6, -0.8) is 1 px off.
        let e = error_px(&a, &gt_a, uv, &b, &plane_in_b, t + DVec2::new(0.6, -0.8)).unwrap();
        assert!((e - 1.0).abs() < 1e-6, "{e}");
        // Something in front of the plane in b (true depth 1) hides the point: no correspondence.
        assert_eq!(error_px(&a, &gt_a, uv, &b, &vec![1.0; 64 * 48], t), None);
        // No depth in a: none either.
        assert_eq!(error_px(&a, &vec![0.0; 64 * 48], uv, &b, &plane_in_b, t), None);
        let c = MatchCheck::from_errors(&[Some(0.5), Some(2.0), Some(7.0), None]).unwrap();
        assert_eq!((c.matches, c.within_1px, c.outlier_rate, c.occluded, c.inlier_median_px), (4, 0.25, 0.5, 0.25, 2.0));
        assert!(MatchCheck::from_errors(&[]).is_none());
    }
}
