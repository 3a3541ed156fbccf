//! Scene normalisation (docs/METHOD.md §1, MAtCha): translate the camera centres' mean to the origin
//! and scale so that the extent E = 1.1 x max distance of a camera centre from the mean equals a
//! target (MAtCha uses E = 5).

use crate::Camera;
use glam::{DMat4, DVec3};

/// Extent of a camera set: 1.1 x the largest distance of a centre from the centres' mean, and
/// that mean.
pub fn scene_extent(cams: &[Camera]) -> (f64, DVec3) {
    if cams.is_empty() {
        return (1.0, DVec3::ZERO);
    }
    let mean = cams.iter().map(|c| c.center()).sum::<DVec3>() / cams.len() as f64;
    let r = cams.iter().map(|c| (c.center() - mean).length()).fold(0.0, f64::max);
    (1.1 * r, mean)
}

/// The point nearest (least squares) to all cameras' optical axes: where a ring or dome of
/// cameras looks. None when the axes are (nearly) parallel, as in a forward-facing capture.
pub fn axes_focus(cams: &[Camera]) -> Option<DVec3> {
    let mut a = glam::DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for c in cams {
        let d = c.rotation().z_axis.normalize_or_zero();
        // (I - d d^T) projects onto the plane normal to the axis.
        let p = glam::DMat3::IDENTITY - glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += p;
        b += p * c.center();
    }
    // Parallel axes leave a rank-2 system; require a clearly invertible one.
    let det = a.determinant();
    let scale = (cams.len() as f64).powi(3);
    if cams.len() < 2 || !(det.abs() > 1e-3 * scale) {
        return None;
    }
    let x = a.inverse() * b;
    x.is_finite().then_some(x)
}

/// A similarity transform p' = scale * (p - center) applied to the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalization {
    pub center: DVec3,
    pub scale: f64,
}

impl Normalization {
    /// The normalisation taking `cams` to extent `target` (falls back to scale 1 when all
    /// centres coincide).
    pub fn fit(cams: &[Camera], target: f64) -> Normalization {
        let (e, center) = scene_extent(cams);
        let scale = if e > 1e-12 { target / e } else { 1.0 };
        Normalization { center, scale }
    }

    pub fn identity() -> Normalization {
        Normalization { center: DVec3::ZERO, scale: 1.0 }
    }

    pub fn apply_point(&self, p: DVec3) -> DVec3 {
        (p - self.center) * self.scale
    }

    pub fn invert_point(&self, p: DVec3) -> DVec3 {
        p / self.scale + self.center
    }

    /// Depth values scale with the world.
    pub fn apply_depth(&self, z: f64) -> f64 {
        z * self.scale
    }

    /// Camera with its centre moved into the normalised world (rotation unchanged).
    pub fn apply_camera(&self, c: &Camera) -> Camera {
        let mut out = c.clone();
        let t = self.apply_point(c.center());
        out.camera_to_world = DMat4::from_cols(c.camera_to_world.x_axis, c.camera_to_world.y_axis, c.camera_to_world.z_axis, t.extend(1.0));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_focus_of_a_camera_ring_is_where_it_looks() {
        let target = DVec3::new(0.5, -0.2, 0.3);
        let cams: Vec<Camera> = (0..5)
            .map(|i| {
                let a = i as f64 * 1.3;
                let eye = target + DVec3::new(4.0 * a.cos(), 4.0 * a.sin(), 1.0 + 0.3 * i as f64);
                Camera::look_at("c", crate::Split::Train, 8, 8, 60.0, eye, target, DVec3::Z)
            })
            .collect();
        assert!((axes_focus(&cams).unwrap() - target).length() < 1e-9);
        // Forward-facing: all axes parallel, no focus.
        let fwd: Vec<Camera> = (0..4)
            .map(|i| {
                Camera::look_at(
                    "c",
                    crate::Split::Train,
                    8,
                    8,
                    60.0,
                    DVec3::new(i as f64, 0.0, 0.0),
                    DVec3::new(i as f64, 5.0, 0.0),
                    DVec3::Z,
                )
            })
            .collect();
        assert!(axes_focus(&fwd).is_none());
    }
    use crate::Split;
    use glam::DVec2;

    #[test]
    fn normalised_extent_matches_target_and_projection_is_invariant() {
        let cams: Vec<Camera> = (0..4)
            .map(|i| {
                let a = i as f64 * std::f64::consts::FRAC_PI_2;
                let eye = DVec3::new(10.0 + 7.0 * a.cos(), 3.0 + 7.0 * a.sin(), 2.0);
                Camera::look_at(&format!("c{i}"), Split::Train, 32, 24, 60.0, eye, DVec3::new(10.0, 3.0, 1.0), DVec3::Z)
            })
            .collect();
        let (e, mean) = scene_extent(&cams);
        assert!((e - 7.7).abs() < 1e-9);
        assert!((mean - DVec3::new(10.0, 3.0, 2.0)).length() < 1e-9);
        let n = Normalization::fit(&cams, 5.0);
        let ncams: Vec<Camera> = cams.iter().map(|c| n.apply_camera(c)).collect();
        assert!((scene_extent(&ncams).0 - 5.0).abs() < 1e-9);
        // A world point projects to the same pixel before and after, with depth scaled.
        let p = DVec3::new(10.5, 2.5, 1.2);
        let (uv0, z0) = cams[1].project(p).unwrap();
        let (uv1, z1) = ncams[1].project(n.apply_point(p)).unwrap();
        assert!((uv0 - uv1).length() < 1e-9);
        assert!((n.apply_depth(z0) - z1).abs() < 1e-9);
        assert!((n.invert_point(n.apply_point(p)) - p).length() < 1e-12);
        let _ = DVec2::ZERO;
    }
}
