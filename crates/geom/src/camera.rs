//! Pinhole camera with a camera-to-world pose.

use glam::{DMat3, DMat4, DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Which evaluation split a camera belongs to (scene.json `"split"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

/// A calibrated pinhole camera. Intrinsics in pixels, pixel centres at +0.5.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub name: String,
    pub split: Split,
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Camera-to-world rigid transform, OpenCV axes.
    pub camera_to_world: DMat4,
}

impl Camera {
    /// Camera centre in world coordinates.
    pub fn center(&self) -> DVec3 {
        self.camera_to_world.w_axis.truncate()
    }

    /// Rotation part of camera-to-world (columns are the camera axes in world space).
    pub fn rotation(&self) -> DMat3 {
        DMat3::from_mat4(self.camera_to_world)
    }

    /// World-to-camera transform; uses the rigid inverse (R^T, -R^T t).
    pub fn world_to_camera(&self) -> DMat4 {
        let r = self.rotation();
        let rt = r.transpose();
        let t = -(rt * self.center());
        DMat4::from_cols(rt.x_axis.extend(0.0), rt.y_axis.extend(0.0), rt.z_axis.extend(0.0), t.extend(1.0))
    }

    /// World point to camera coordinates.
    pub fn to_camera(&self, p_world: DVec3) -> DVec3 {
        self.rotation().transpose() * (p_world - self.center())
    }

    /// Camera point to world coordinates.
    pub fn to_world(&self, p_cam: DVec3) -> DVec3 {
        self.rotation() * p_cam + self.center()
    }

    /// Projects a camera-space point to continuous pixel coordinates (u, v). Needs z > 0.
    pub fn project_cam(&self, p: DVec3) -> DVec2 {
        DVec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// Projects a world point: returns (u, v, z) with z the camera z-depth, or None behind the camera.
    pub fn project(&self, p_world: DVec3) -> Option<(DVec2, f64)> {
        let p = self.to_camera(p_world);
        if p.z <= 1e-9 {
            return None;
        }
        Some((self.project_cam(p), p.z))
    }

    /// Camera-space point at continuous pixel (u, v) with z-depth z.
    pub fn unproject_cam(&self, uv: DVec2, z: f64) -> DVec3 {
        DVec3::new((uv.x - self.cx) / self.fx * z, (uv.y - self.cy) / self.fy * z, z)
    }

    /// World point at continuous pixel (u, v) with z-depth z.
    pub fn unproject(&self, uv: DVec2, z: f64) -> DVec3 {
        self.to_world(self.unproject_cam(uv, z))
    }

    /// World point seen at the centre of pixel (col, row) with z-depth z.
    pub fn unproject_pixel(&self, col: usize, row: usize, z: f64) -> DVec3 {
        self.unproject(DVec2::new(col as f64 + 0.5, row as f64 + 0.5), z)
    }

    /// Ray through continuous pixel (u, v): origin and direction scaled so that the direction's
    /// camera z-component is 1 (so `origin + z * dir` is the point at z-depth z).
    pub fn ray(&self, uv: DVec2) -> (DVec3, DVec3) {
        (self.center(), self.rotation() * self.unproject_cam(uv, 1.0))
    }

    /// Whether a continuous pixel coordinate falls inside the image.
    pub fn contains(&self, uv: DVec2) -> bool {
        uv.x >= 0.0 && uv.y >= 0.0 && uv.x < self.width as f64 && uv.y < self.height as f64
    }

    /// Builds a camera at `eye` looking at `target` with world `up` (OpenCV axes: y down in the
    /// image, so the camera y axis points along -up).
    #[allow(clippy::too_many_arguments)]
    /// `n` cameras on a circle at the mean horizontal radius and mean height of `cams` around
    /// `target` (z up), starting at the first camera's angle, looking at `target` with its
    /// image size and field of view: a viewing path through a capture ring. `cams` is not empty.
    pub fn orbit(cams: &[Camera], target: DVec3, n: usize) -> Vec<Camera> {
        let c0 = &cams[0];
        let k = cams.len() as f64;
        let r = cams.iter().map(|c| (c.center() - target).truncate().length()).sum::<f64>() / k;
        let hgt = cams.iter().map(|c| c.center().z).sum::<f64>() / k;
        let a0 = (c0.center().y - target.y).atan2(c0.center().x - target.x);
        let fov = 2.0 * (0.5 * c0.width as f64 / c0.fx).atan().to_degrees();
        (0..n)
            .map(|i| {
                let a = a0 + std::f64::consts::TAU * i as f64 / n as f64;
                let eye = DVec3::new(target.x + r * a.cos(), target.y + r * a.sin(), hgt);
                Camera::look_at(&format!("orbit{i:03}"), Split::Test, c0.width, c0.height, fov, eye, target, DVec3::Z)
            })
            .collect()
    }

    pub fn look_at(name: &str, split: Split, width: usize, height: usize, fov_x_deg: f64, eye: DVec3, target: DVec3, up: DVec3) -> Camera {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let fx = 0.5 * width as f64 / (0.5 * fov_x_deg.to_radians()).tan();
        Camera {
            name: name.to_string(),
            split,
            width,
            height,
            fx,
            fy: fx,
            cx: width as f64 * 0.5,
            cy: height as f64 * 0.5,
            camera_to_world: DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), eye.extend(1.0)),
        }
    }

    /// Intrinsic matrix K.
    pub fn k(&self) -> DMat3 {
        DMat3::from_cols(DVec3::new(self.fx, 0.0, 0.0), DVec3::new(0.0, self.fy, 0.0), DVec3::new(self.cx, self.cy, 1.0))
    }

    /// Whether the rotation block is orthonormal with determinant +1 (within `tol`) and all
    /// entries are finite.
    pub fn pose_is_rigid(&self, tol: f64) -> bool {
        let m = self.camera_to_world;
        if !m.to_cols_array().iter().all(|v| v.is_finite()) {
            return false;
        }
        let r = self.rotation();
        let rrt = r * r.transpose();
        let id = DMat3::IDENTITY;
        let err = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| (rrt.col(i)[j] - id.col(i)[j]).abs()).fold(0.0, f64::max);
        let bottom = DVec3::new(m.x_axis.w, m.y_axis.w, m.z_axis.w);
        err < tol && (r.determinant() - 1.0).abs() < tol && bottom.length() < tol && (m.w_axis.w - 1.0).abs() < tol
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera::look_at("c", Split::Train, 64, 48, 70.0, DVec3::new(3.0, -1.0, 2.0), DVec3::ZERO, DVec3::Z)
    }

    /// The orbit keeps the ring's radius and height, looks at the target (which lands on the
    /// principal point) and starts at the first camera's angle.
    #[test]
    fn orbit_circles_the_target_at_the_rings_radius() {
        let target = DVec3::new(0.5, -0.25, 0.3);
        let ring: Vec<Camera> = (0..4)
            .map(|i| {
                let a = 0.3 + i as f64 * std::f64::consts::FRAC_PI_2;
                let eye = target + DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0) + DVec3::new(0.0, 0.0, 1.2 + 0.1 * i as f64);
                Camera::look_at("r", Split::Train, 64, 48, 60.0, eye, target, DVec3::Z)
            })
            .collect();
        let orbit = Camera::orbit(&ring, target, 7);
        assert_eq!(orbit.len(), 7);
        let height = target.z + 1.2 + 0.15;
        for c in &orbit {
            let e = c.center();
            assert!(((e - target).truncate().length() - 2.0).abs() < 1e-9);
            assert!((e.z - height).abs() < 1e-9);
            let (uv, _) = c.project(target).unwrap();
            assert!((uv - DVec2::new(c.cx, c.cy)).length() < 1e-6, "{uv:?}");
            assert_eq!((c.width, c.height), (64, 48));
        }
        let a0 = (orbit[0].center() - target).truncate();
        assert!((a0.y.atan2(a0.x) - 0.3).abs() < 1e-9);
    }

    #[test]
    fn project_unproject_round_trip() {
        let c = cam();
        for (i, &(u, v, z)) in [(0.5, 0.5, 1.0), (63.2, 11.0, 7.5), (31.9, 47.9, 0.3)].iter().enumerate() {
            let p = c.unproject(DVec2::new(u, v), z);
            let (uv, zz) = c.project(p).unwrap();
            assert!((uv.x - u).abs() < 1e-9 && (uv.y - v).abs() < 1e-9, "case {i}");
            assert!((zz - z).abs() < 1e-9);
        }
        let p = DVec3::new(0.3, 0.2, -0.4);
        let (uv, z) = c.project(p).unwrap();
        assert!((c.unproject(uv, z) - p).length() < 1e-9);
    }

    #[test]
    fn look_at_centre_projects_to_principal_point() {
        let c = cam();
        let (uv, z) = c.project(DVec3::ZERO).unwrap();
        assert!((uv.x - 32.0).abs() < 1e-9 && (uv.y - 24.0).abs() < 1e-9);
        assert!((z - c.center().length()).abs() < 1e-9);
        assert!(c.pose_is_rigid(1e-9));
        // up (+Z) must appear towards the top of the image (smaller v).
        let (uv_up, _) = c.project(DVec3::new(0.0, 0.0, 0.5)).unwrap();
        assert!(uv_up.y < uv.y);
    }

    #[test]
    fn world_to_camera_inverts_pose() {
        let c = cam();
        let m = c.world_to_camera() * c.camera_to_world;
        let err: f64 = (m - DMat4::IDENTITY).to_cols_array().iter().map(|v| v.abs()).sum();
        assert!(err < 1e-12);
    }

    #[test]
    fn ray_hits_unprojected_point() {
        let c = cam();
        let uv = DVec2::new(10.5, 40.25);
        let (o, d) = c.ray(uv);
        assert!((o + 2.5 * d - c.unproject(uv, 2.5)).length() < 1e-12);
    }

    #[test]
    fn behind_camera_is_none() {
        let c = cam();
        assert!(c.project(c.center() * 2.0).is_none());
    }
}
