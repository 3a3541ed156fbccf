//! L_match (MAtCha's cross-view matching loss): correspondences are built once from the
//! reference geometry (a pixel of view i matches view j where the reference point reprojects
//! onto j's reference surface, |z_j(P) - D_j| < tol * E); each iteration the matched 3D
//! points are recomputed from the deformed depths (j's depth sampled bilinearly at the
//! continuous match position) and their distance, relative to the extent E, is penalised
//! with a Charbonnier norm sqrt(|e|^2 + eps^2) - eps.

use super::ViewGeom;
use rayon::prelude::*;
use uf_geom::sampling::Bilinear;

const EPS: f64 = 1e-3;

/// Matches from view `i` to view `j` at one time step: (pixel of i, continuous (u, v) in j).
#[derive(Clone, Debug, Default)]
pub struct Matches {
    pub i: usize,
    pub j: usize,
    pub pix: Vec<(usize, f64, f64)>,
}

/// Builds matches from reference depths (0 = none), keeping at most `max` (evenly strided).
pub fn build(vi: &ViewGeom, vj: &ViewGeom, ri: &[f64], rj: &[f64], tol: f64, max: usize) -> Vec<(usize, f64, f64)> {
    let mut out = Vec::new();
    for (p, &z) in ri.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let world = vi.cam.center() + vi.rays_world[p] * z;
        let Some((uv, zj)) = vj.cam.project(world) else { continue };
        let Some(t) = Bilinear::at(uv.x, uv.y, vj.cam.width, vj.cam.height) else { continue };
        let r = rj[t.nearest()];
        if r > 0.0 && (zj - r).abs() < tol {
            out.push((p, uv.x, uv.y));
        }
    }
    if out.len() > max && max > 0 {
        let step = out.len() as f64 / max as f64;
        out = (0..max).map(|k| out[(k as f64 * step) as usize]).collect();
    }
    out
}

/// Mean matching loss over all given match sets. Returns weight * loss; adds gradients.
pub fn matching(views: &[&ViewGeom], depths: &[&[f64]], sets: &[Matches], extent: f64, weight: f64, grads: &mut [&mut [f64]]) -> f64 {
    let total: usize = sets.iter().map(|s| s.pix.len()).sum();
    if total == 0 {
        return 0.0;
    }
    let norm = 1.0 / total as f64;
    let res: Vec<(f64, Vec<(usize, f64)>, Vec<(usize, f64)>)> = sets
        .par_iter()
        .map(|s| {
            let (vi, vj) = (views[s.i], views[s.j]);
            let (di, dj) = (depths[s.i], depths[s.j]);
            let (mut l, mut gi, mut gj) = (0.0, Vec::new(), Vec::new());
            for &(p, u, v) in &s.pix {
                let Some(t) = Bilinear::at(u, v, vj.cam.width, vj.cam.height) else { continue };
                let zj = t.sample(dj);
                let rj = vj.cam.rotation() * vj.cam.unproject_cam(glam::DVec2::new(u, v), 1.0);
                let e = (vi.cam.center() + vi.rays_world[p] * di[p] - vj.cam.center() - rj * zj) / extent;
                let r = (e.length_squared() + EPS * EPS).sqrt();
                l += r - EPS;
                let de = e / (r * extent);
                gi.push((p, de.dot(vi.rays_world[p])));
                let gz = -de.dot(rj);
                for q in 0..4 {
                    gj.push((t.idx[q], gz * t.w[q]));
                }
            }
            (l, gi, gj)
        })
        .collect();
    let mut loss = 0.0;
    for (s, (l, gi, gj)) in sets.iter().zip(res) {
        loss += l;
        for (p, g) in gi {
            grads[s.i][p] += weight * norm * g;
        }
        for (p, g) in gj {
            grads[s.j][p] += weight * norm * g;
        }
    }
    weight * norm * loss
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::losses::fd;
    use crate::losses::order::tests::two_views;

    /// The z-depth of the plane y = 0 in view `v` (0 where the plane is behind it).
    pub fn plane(v: &ViewGeom) -> Vec<f64> {
        (0..v.len())
            .map(|i| {
                let (o, d) = (v.cam.center(), v.rays_world[i]);
                let t = -o.y / d.y;
                if t > 0.0 {
                    t
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn matching_gradients_and_zero_at_consistency() {
        let (a, b) = two_views();
        let n = a.len();
        // A consistent pair: both views see the plane y = 0.
        let (pa, pb) = (plane(&a), plane(&b));
        let m = build(&a, &b, &pa, &pb, 0.05, 1000);
        assert!(m.len() > 20);
        let sets = vec![Matches { i: 0, j: 1, pix: m.clone() }, Matches { i: 1, j: 0, pix: build(&b, &a, &pb, &pa, 0.05, 1000) }];
        let l0 = matching(&[&a, &b], &[&pa, &pb], &sets, 5.0, 1.0, &mut [&mut vec![0.0; n], &mut vec![0.0; n]]);
        // Bilinear sampling of a plane's depth is exact only in inverse depth: tiny residual.
        assert!(l0 < 2e-3, "{l0}");
        let da: Vec<f64> = pa.iter().zip(fd::bumpy(14, 10, 0.1)).map(|(p, b)| p * (0.9 + 0.05 * b)).collect();
        let f = |x: &[f64], y: &[f64]| matching(&[&a, &b], &[x, y], &sets, 5.0, 2.0, &mut [&mut vec![0.0; n], &mut vec![0.0; n]]);
        let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
        matching(&[&a, &b], &[&da, &pb], &sets, 5.0, 2.0, &mut [&mut ga, &mut gb]);
        let idx: Vec<usize> = (0..n).collect();
        fd::check("dA", &da, &ga, &idx, |x| f(x, &pb));
        fd::check("dB", &pb, &gb, &idx, |x| f(&da, x));
    }
}
