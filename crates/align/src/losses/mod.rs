//! Stage 1 losses (paper eq. 8-11). Each returns its value and adds its gradient with respect
//! to the depth maps (and the confidence logits) into caller-provided buffers, scaled by the
//! loss weight. Everything here is f64 and finite-difference tested.

pub mod consistency;
pub mod fit;
pub mod matching;
pub mod order;
pub mod ssi;
pub mod structure;

use glam::DVec3;
use uf_geom::Camera;

/// Per-view ray geometry: camera-space rays with z = 1 and their world-space rotation.
#[derive(Clone, Debug)]
pub struct ViewGeom {
    pub cam: Camera,
    /// Camera-space direction of each pixel's ray, z component 1 (so point = depth * ray).
    pub rays: Vec<DVec3>,
    /// The same rays in world space.
    pub rays_world: Vec<DVec3>,
}

impl ViewGeom {
    pub fn new(cam: &Camera) -> ViewGeom {
        let rays = uf_geom::depth_normals::pixel_rays(cam);
        let r = cam.rotation();
        let rays_world = rays.iter().map(|v| r * *v).collect();
        ViewGeom { cam: cam.clone(), rays, rays_world }
    }

    pub fn len(&self) -> usize {
        self.rays.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rays.is_empty()
    }
}

#[cfg(test)]
pub(crate) mod fd {
    //! Finite-difference helpers shared by the loss tests.

    /// Central differences of `f` at selected coordinates of `x`, compared with `grad`.
    pub fn check(name: &str, x: &[f64], grad: &[f64], idx: &[usize], f: impl Fn(&[f64]) -> f64) {
        let h = 1e-6;
        for &i in idx {
            let mut p = x.to_vec();
            p[i] += h;
            let mut m = x.to_vec();
            m[i] -= h;
            let fd = (f(&p) - f(&m)) / (2.0 * h);
            let err = (fd - grad[i]).abs() / fd.abs().max(grad[i].abs()).max(1e-4);
            assert!(err < 1e-4, "{name}[{i}]: analytic {} vs fd {fd}", grad[i]);
        }
    }

    /// A smooth, non-planar test depth map.
    pub fn bumpy(w: usize, h: usize, seed: f64) -> Vec<f64> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 / w as f64, (i / w) as f64 / h as f64);
                3.0 + 0.4 * (5.0 * x + seed).sin() * (3.0 * y).cos() + 0.3 * y + 0.05 * ((i * 7919 % 97) as f64 / 97.0)
            })
            .collect()
    }
}
