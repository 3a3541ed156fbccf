//! Normals of a z-depth map from central-difference tangents of the back-projected points
//! (as MAtCha's and 2DGS's depth-to-normal), and the adjoint for gradients into the depth.
//! Stage 1's structure loss and Stage 2's normal terms both use it.

use glam::DVec3;

/// Camera-space ray of every pixel centre with z = 1, so the point is depth * ray.
pub fn pixel_rays(cam: &crate::Camera) -> Vec<DVec3> {
    let w = cam.width;
    (0..w * cam.height).map(|i| cam.unproject_cam(glam::DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5), 1.0)).collect()
}

/// Unit normal (camera frame, pointing away from the camera: tx x ty with x right, y down)
/// and the length of the unnormalised cross product; None on the border, where a depth of
/// the stencil is not positive, or where the tangents are degenerate.
pub fn depth_normals(d: &[f64], rays: &[DVec3], w: usize, h: usize) -> Vec<Option<(DVec3, f64)>> {
    let mut out = Vec::new();
    depth_normals_into(d, rays, w, h, &mut out);
    out
}

/// [`depth_normals`] into `out`, reusing its allocation.
pub fn depth_normals_into(d: &[f64], rays: &[DVec3], w: usize, h: usize, out: &mut Vec<Option<(DVec3, f64)>>) {
    let p = |i: usize| rays[i] * d[i];
    out.clear();
    out.extend((0..w * h).map(|i| {
        let (x, y) = (i % w, i / w);
        if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
            return None;
        }
        if [i - 1, i + 1, i - w, i + w].iter().any(|&j| d[j] <= 0.0) {
            return None;
        }
        let tx = p(i + 1) - p(i - 1);
        let ty = p(i + w) - p(i - w);
        let c = tx.cross(ty);
        let l = c.length();
        (l > 1e-12).then(|| (c / l, l))
    }));
}

/// Given dL/dn for the normals of `depth_normals`, adds weight * dL/dd into `g`.
pub fn depth_normals_backward(d: &[f64], rays: &[DVec3], w: usize, n: &[Option<(DVec3, f64)>], dn: &[DVec3], weight: f64, g: &mut [f64]) {
    let p = |j: usize| rays[j] * d[j];
    for i in 0..n.len() {
        let Some((ni, l)) = n[i] else { continue };
        if dn[i] == DVec3::ZERO {
            continue;
        }
        // Through the normalisation, the cross product and the central differences.
        let dc = (dn[i] - ni * ni.dot(dn[i])) / l;
        let tx = p(i + 1) - p(i - 1);
        let ty = p(i + w) - p(i - w);
        let dtx = ty.cross(dc);
        let dty = dc.cross(tx);
        for (j, t) in [(i + 1, dtx), (i - 1, -dtx), (i + w, dty), (i - w, -dty)] {
            g[j] += weight * t.dot(rays[j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Camera, Split};

    #[test]
    fn plane_normals_and_gradient_match_finite_differences() {
        let (w, h) = (9, 7);
        let cam = Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
        let rays = pixel_rays(&cam);
        // Fronto-parallel plane: normal +z in the camera frame.
        let flat = vec![2.0; w * h];
        for v in depth_normals(&flat, &rays, w, h).iter().flatten() {
            assert!((v.0 - DVec3::Z).length() < 1e-12);
        }
        let d: Vec<f64> = (0..w * h).map(|i| 2.0 + 0.3 * ((i % w) as f64 * 0.7).sin() + 0.2 * ((i / w) as f64 * 0.9).cos()).collect();
        let a = DVec3::new(0.3, -0.5, 0.8);
        let loss = |x: &[f64]| depth_normals(x, &rays, w, h).iter().flatten().map(|v| a.dot(v.0)).sum::<f64>();
        let n = depth_normals(&d, &rays, w, h);
        let mut g = vec![0.0; w * h];
        depth_normals_backward(&d, &rays, w, &n, &vec![a; w * h], 1.0, &mut g);
        let e = 1e-6;
        for i in 0..w * h {
            let (mut p, mut m) = (d.clone(), d.clone());
            p[i] += e;
            m[i] -= e;
            let fd = (loss(&p) - loss(&m)) / (2.0 * e);
            assert!((fd - g[i]).abs() <= 1e-6 * fd.abs().max(1.0), "[{i}] fd {fd} vs {}", g[i]);
        }
    }
}
