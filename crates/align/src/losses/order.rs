//! L_order, the multi-view depth-order hinge (paper eq. 8): view k's deformed depth is
//! unprojected, reprojected into view j at the same time, and
//! max(0, (d_j(u') - z_{j<-k}) / d_j(u')) penalises points lying in front of j's recorded
//! surface. d_j is sampled bilinearly, so gradients flow into both views (through the
//! sampled values and through the sample position u'). The same reprojection pass also
//! evaluates L_consist (`super::consistency`), our two-sided companion of the hinge.

use super::ViewGeom;
use glam::DVec3;
use rayon::prelude::*;
use uf_geom::sampling::Bilinear;

/// One pixel of view k reprojected into view j: the relative hinge value
/// h = (d_j(u') - z_{j<-k}) / d_j(u'); its derivatives on demand (most pixels need none).
pub(crate) struct Reproj {
    pub h: f64,
    pub taps: Bilinear,
    /// k's ray and point in j's camera frame, the sampled d_j, j's focal lengths.
    b: DVec3,
    p: DVec3,
    dhat: f64,
    f: (f64, f64),
}

impl Reproj {
    /// (dh/dD_k at the pixel, through z_{j<-k} and through the sample position u';
    /// dh/d(the sampled d_j), which times `taps.w` goes to each of j's four pixels).
    pub fn grads(&self, dj: &[f64]) -> (f64, f64) {
        let (b, p, dhat) = (self.b, self.p, self.dhat);
        let dh_dz = -1.0 / dhat;
        let dh_dd = p.z / (dhat * dhat);
        let (gu, gv) = self.taps.grad_uv(dj);
        let du = self.f.0 * (b.x * p.z - p.x * b.z) / (p.z * p.z);
        let dv = self.f.1 * (b.y * p.z - p.y * b.z) / (p.z * p.z);
        (dh_dz * b.z + dh_dd * (gu * du + gv * dv), dh_dd)
    }
}

/// Reprojects view k's pixels into view j with k's depths; calls `each(i, reproj)` for every
/// pixel that lands inside j with a positive sampled depth.
pub(crate) fn reproject(k: &ViewGeom, j: &ViewGeom, dk: &[f64], dj: &[f64], mut each: impl FnMut(usize, Reproj)) {
    let rj = j.cam.rotation().transpose();
    let a = rj * (k.cam.center() - j.cam.center());
    let (fx, fy, cx, cy) = (j.cam.fx, j.cam.fy, j.cam.cx, j.cam.cy);
    for i in 0..k.len() {
        let z_k = dk[i];
        if z_k <= 0.0 {
            continue;
        }
        let b: DVec3 = rj * k.rays_world[i];
        let p = a + b * z_k;
        if p.z <= 1e-6 {
            continue;
        }
        let (u, v) = (fx * p.x / p.z + cx, fy * p.y / p.z + cy);
        let Some(t) = Bilinear::at(u, v, j.cam.width, j.cam.height) else { continue };
        let dhat = t.sample(dj);
        if dhat <= 1e-9 {
            continue;
        }
        each(i, Reproj { h: (dhat - p.z) / dhat, taps: t, b, p, dhat, f: (fx, fy) });
    }
}

/// How L_order is applied (config `order_surface_share`, `order_max_violation`).
#[derive(Clone, Copy, Debug)]
pub struct Terms {
    /// Share of the exact gradient into the sampled surface d_j (1 = the paper's).
    pub surface_share: f64,
    /// Hinge values above this count at this value, without gradient (1 = the paper's).
    pub max_violation: f64,
}

impl Terms {
    /// The paper's L_order as written.
    pub const EXACT: Terms = Terms { surface_share: 1.0, max_violation: 1.0 };
}

/// Gradient entries of one ordered pair: (pixel of k, dL/dD_k) and (pixel of j, dL/dD_j),
/// unweighted.
#[derive(Default)]
struct Grads {
    k: Vec<(usize, f64)>,
    j: Vec<(usize, f64)>,
}

/// One ordered pair's sums of L_order and L_consist with their gradients: L_order's as
/// entries (only the pixels in front of another view's surface have any), L_consist's dense
/// over k's and j's pixels (most covisible pixels are inside its band; empty when it is off).
#[derive(Default)]
struct PairOut {
    order: f64,
    consist: f64,
    go: Grads,
    gc_k: Vec<f64>,
    gc_j: Vec<f64>,
}

/// The terms of the reprojection pass: L_order (when `order`) and L_consist with band
/// `consist` (when Some).
#[derive(Clone, Copy)]
struct Which {
    order: Option<Terms>,
    consist: Option<f64>,
}

fn pair(k: &ViewGeom, j: &ViewGeom, dk: &[f64], dj: &[f64], w: Which) -> PairOut {
    let mut o = PairOut::default();
    if w.consist.is_some() {
        (o.gc_k, o.gc_j) = (vec![0.0; k.len()], vec![0.0; j.len()]);
    }
    reproject(k, j, dk, dj, |i, r| {
        let mut g = None;
        if let Some(terms) = w.order {
            if r.h > terms.max_violation {
                o.order += terms.max_violation;
            } else if r.h > 0.0 {
                o.order += r.h;
                let (dh_dk, dh_dd) = *g.get_or_insert_with(|| r.grads(dj));
                o.go.k.push((i, dh_dk));
                if terms.surface_share != 0.0 {
                    for q in 0..4 {
                        o.go.j.push((r.taps.idx[q], terms.surface_share * dh_dd * r.taps.w[q]));
                    }
                }
            }
        }
        if let Some(tau) = w.consist {
            let (rho, psi) = super::consistency::tukey(r.h, tau);
            o.consist += rho;
            if psi != 0.0 {
                let (dh_dk, dh_dd) = *g.get_or_insert_with(|| r.grads(dj));
                o.gc_k[i] += psi * dh_dk;
                for q in 0..4 {
                    o.gc_j[r.taps.idx[q]] += psi * dh_dd * r.taps.w[q];
                }
            }
        }
    });
    o
}

/// L_order over all ordered pairs of `views` (one time step), normalised by the number of
/// ordered pairs and pixels. Returns weight * loss; adds weight * gradients into `grads`,
/// those into the sampled surface d_j scaled by `terms.surface_share`.
pub fn order(views: &[&ViewGeom], depths: &[&[f64]], weight: f64, terms: Terms, grads: &mut [&mut [f64]]) -> f64 {
    reprojection(views, depths, (weight, terms), (0.0, 1.0), grads).0
}

/// L_order (`order`: weight, terms) and L_consist (`consist`: weight, band;
/// `losses::consistency`) in one pass over every ordered view pair of one time step, each
/// normalised by the number of ordered pairs and pixels; a term with weight 0 is skipped.
/// Returns (weight * L_order, weight * L_consist) and adds the weighted gradients.
pub fn reprojection(
    views: &[&ViewGeom],
    depths: &[&[f64]],
    order: (f64, Terms),
    consist: (f64, f64),
    grads: &mut [&mut [f64]],
) -> (f64, f64) {
    let nv = views.len();
    let pairs: Vec<(usize, usize)> = (0..nv).flat_map(|k| (0..nv).filter(move |&j| j != k).map(move |j| (k, j))).collect();
    if pairs.is_empty() {
        return (0.0, 0.0);
    }
    let which = Which { order: (order.0 != 0.0).then_some(order.1), consist: (consist.0 != 0.0).then_some(consist.1) };
    let npix: usize = views.iter().map(|v| v.len()).sum::<usize>() / nv;
    let norm = 1.0 / (pairs.len() * npix) as f64;
    let results: Vec<PairOut> = pairs.par_iter().map(|&(k, j)| pair(views[k], views[j], depths[k], depths[j], which)).collect();
    let (mut lo, mut lc) = (0.0, 0.0);
    // Ordered reduction: the same result for any thread count.
    for (&(k, j), o) in pairs.iter().zip(results) {
        lo += o.order;
        lc += o.consist;
        for &(i, v) in &o.go.k {
            grads[k][i] += order.0 * norm * v;
        }
        for &(i, v) in &o.go.j {
            grads[j][i] += order.0 * norm * v;
        }
        for (g, &v) in grads[k].iter_mut().zip(&o.gc_k) {
            *g += consist.0 * norm * v;
        }
        for (g, &v) in grads[j].iter_mut().zip(&o.gc_j) {
            *g += consist.0 * norm * v;
        }
    }
    (order.0 * norm * lo, consist.0 * norm * lc)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::losses::fd;
    use uf_geom::{Camera, Split};

    pub fn two_views() -> (ViewGeom, ViewGeom) {
        let c0 = Camera::look_at("a", Split::Train, 14, 10, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
        let c1 = Camera::look_at("b", Split::Train, 14, 10, 60.0, DVec3::new(2.0, -2.2, 1.2), DVec3::ZERO, DVec3::Z);
        (ViewGeom::new(&c0), ViewGeom::new(&c1))
    }

    /// Bumpy depth maps for `two_views()`; view b's surface a bit farther in places, so that
    /// some of a's points lie in front of it.
    pub fn bumpy_pair() -> (Vec<f64>, Vec<f64>) {
        (fd::bumpy(14, 10, 0.4), fd::bumpy(14, 10, 2.0).iter().map(|v| v * 1.05).collect())
    }

    #[test]
    fn order_gradients_through_both_views() {
        let (a, b) = two_views();
        let n = a.len();
        let (da, db) = bumpy_pair();
        let f = |da: &[f64], db: &[f64]| order(&[&a, &b], &[da, db], 1.5, Terms::EXACT, &mut [&mut vec![0.0; n], &mut vec![0.0; n]]);
        let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
        let l = order(&[&a, &b], &[&da, &db], 1.5, Terms::EXACT, &mut [&mut ga, &mut gb]);
        assert!(l > 0.0, "test needs violations");
        let idx: Vec<usize> = (0..n).collect();
        fd::check("dA", &da, &ga, &idx, |x| f(x, &db));
        fd::check("dB", &db, &gb, &idx, |x| f(&da, x));
        assert!(gb.iter().any(|&g| g != 0.0) && ga.iter().any(|&g| g != 0.0));
    }

    /// `max_violation` caps the hinge: less loss than the exact one, the capped pixels add
    /// their cap and no gradient, and what is left is still the exact gradient of the capped
    /// loss (finite differences).
    #[test]
    fn max_violation_caps_the_hinge_and_its_gradient() {
        let (a, b) = two_views();
        let n = a.len();
        let (da, db) = bumpy_pair();
        let capped = Terms { max_violation: 0.3, ..Terms::EXACT };
        let run = |t: Terms, da: &[f64], db: &[f64]| {
            let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
            let l = order(&[&a, &b], &[da, db], 1.5, t, &mut [&mut ga, &mut gb]);
            (l, ga, gb)
        };
        let (l1, ga1, _) = run(Terms::EXACT, &da, &db);
        let (lc, gac, gbc) = run(capped, &da, &db);
        assert!(lc > 0.0 && lc < l1, "the test needs capped and uncapped violations: {lc} vs {l1}");
        let zeroed = (0..n).filter(|&i| ga1[i] != 0.0 && gac[i] == 0.0).count();
        assert!(zeroed > 0, "capped pixels pass no gradient");
        let idx: Vec<usize> = (0..n).collect();
        fd::check("dA capped", &da, &gac, &idx, |x| run(capped, x, &db).0);
        fd::check("dB capped", &db, &gbc, &idx, |x| run(capped, &da, x).0);
    }

    /// `surface_share` scales only the surface side: the gradient is linear in the share, the
    /// loss does not depend on it, and share 0 leaves the surface-only pixels without gradient.
    #[test]
    fn surface_share_scales_only_the_surface_gradient() {
        let (a, b) = two_views();
        let n = a.len();
        let (da, db) = bumpy_pair();
        let grads = |s: f64| {
            let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
            let l = order(&[&a, &b], &[&da, &db], 1.5, Terms { surface_share: s, ..Terms::EXACT }, &mut [&mut ga, &mut gb]);
            (l, ga, gb)
        };
        let ((l0, a0, b0), (l1, a1, b1), (lq, aq, bq)) = (grads(0.0), grads(1.0), grads(0.25));
        assert_eq!(l0, l1);
        assert_eq!(l0, lq);
        for (g0, g1, gq) in [(&a0, &a1, &aq), (&b0, &b1, &bq)] {
            assert_ne!(g0, g1, "the surface side contributes");
            for i in 0..n {
                let want = 0.75 * g0[i] + 0.25 * g1[i];
                assert!((gq[i] - want).abs() <= 1e-12 * (1.0 + want.abs()), "{i}: {} vs {want}", gq[i]);
            }
        }
    }
}
