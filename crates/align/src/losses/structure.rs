//! L_struct (MAtCha): keep the monocular geometry while the depth moves.
//! - normals: 1 - n0 . n, with n from central-difference tangents of the back-projected
//!   points;
//! - curvature: |k0 - k| with k = mean over the 4 neighbours of (1 - n . n_nb);
//! - optional depth-gradient L1 between forward differences of D and D0 (named in the paper).
//!
//! Means over the pixels where each term is defined.

use glam::DVec3;

use uf_geom::depth_normals::{depth_normals as normals, depth_normals_backward};

fn curvature(n: &[Option<(DVec3, f64)>], i: usize, w: usize) -> Option<f64> {
    let ni = n[i]?.0;
    let mut s = 0.0;
    for j in [i - 1, i + 1, i - w, i + w] {
        s += 1.0 - ni.dot(n[j]?.0);
    }
    Some(0.25 * s)
}

/// Terms' weights inside L_struct.
#[derive(Clone, Copy, Debug)]
pub struct StructWeights {
    pub normal: f64,
    pub curvature: f64,
    pub depth_grad: f64,
}

/// Returns weight * L_struct and adds its gradient w.r.t. d into `g`.
pub fn structure(d: &[f64], d0: &[f64], rays: &[DVec3], w: usize, h: usize, sw: StructWeights, weight: f64, g: &mut [f64]) -> f64 {
    let n = normals(d, rays, w, h);
    let n0 = normals(d0, rays, w, h);
    let mut dn = vec![DVec3::ZERO; w * h];
    let mut loss = 0.0;
    // Normal term.
    let valid: Vec<usize> = (0..w * h).filter(|&i| n[i].is_some() && n0[i].is_some()).collect();
    if sw.normal > 0.0 && !valid.is_empty() {
        let k = sw.normal / valid.len() as f64;
        for &i in &valid {
            let (a, b) = (n[i].unwrap().0, n0[i].unwrap().0);
            loss += k * (1.0 - a.dot(b));
            dn[i] -= b * k;
        }
    }
    // Curvature term.
    if sw.curvature > 0.0 {
        let ks: Vec<(usize, f64, f64)> = (0..w * h)
            .filter_map(|i| {
                let (x, y) = (i % w, i / w);
                if x < 2 || y < 2 || x + 2 >= w || y + 2 >= h {
                    return None;
                }
                Some((i, curvature(&n, i, w)?, curvature(&n0, i, w)?))
            })
            .collect();
        if !ks.is_empty() {
            let k = sw.curvature / ks.len() as f64;
            for &(i, kc, k0) in &ks {
                loss += k * (kc - k0).abs();
                let s = k * (kc - k0).signum();
                // dk/dn_i = -(1/4) sum n_nb ; dk/dn_nb = -(1/4) n_i
                let ni = n[i].unwrap().0;
                for j in [i - 1, i + 1, i - w, i + w] {
                    let nj = n[j].unwrap().0;
                    dn[i] -= nj * (0.25 * s);
                    dn[j] -= ni * (0.25 * s);
                }
            }
        }
    }
    depth_normals_backward(d, rays, w, &n, &dn, weight, g);
    // Depth-gradient L1 on forward differences.
    if sw.depth_grad > 0.0 {
        let cnt = ((w - 1) * h + w * (h - 1)) as f64;
        let k = sw.depth_grad / cnt;
        for i in 0..w * h {
            let (x, y) = (i % w, i / w);
            for (j, ok) in [(i + 1, x + 1 < w), (i + w, y + 1 < h)] {
                if ok {
                    let r = (d[j] - d[i]) - (d0[j] - d0[i]);
                    loss += k * r.abs();
                    g[j] += weight * k * r.signum();
                    g[i] -= weight * k * r.signum();
                }
            }
        }
    }
    weight * loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::fd;
    use glam::DVec2;
    use uf_geom::{Camera, Split};

    #[test]
    fn structure_gradients() {
        let (w, h) = (12, 9);
        let cam = Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
        let rays: Vec<DVec3> = (0..w * h).map(|i| cam.unproject_cam(DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5), 1.0)).collect();
        let d = fd::bumpy(w, h, 0.2);
        let d0 = fd::bumpy(w, h, 1.1);
        let sw = StructWeights { normal: 1.0, curvature: 0.8, depth_grad: 0.5 };
        let mut g = vec![0.0; w * h];
        structure(&d, &d0, &rays, w, h, sw, 2.0, &mut g);
        let idx: Vec<usize> = (0..w * h).collect();
        fd::check("struct", &d, &g, &idx, |x| structure(x, &d0, &rays, w, h, sw, 2.0, &mut vec![0.0; w * h]));
        // Scaling depth keeps normals and curvature: zero normal/curvature loss.
        let scaled: Vec<f64> = d0.iter().map(|v| 1.7 * v).collect();
        let only = StructWeights { normal: 1.0, curvature: 1.0, depth_grad: 0.0 };
        assert!(structure(&scaled, &d0, &rays, w, h, only, 1.0, &mut vec![0.0; w * h]) < 1e-12);
    }
}
