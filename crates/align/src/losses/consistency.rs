//! L_consist (our change, not in the paper; `w_consist`, 0 = off): a two-sided companion of
//! L_order. Where view k's point, reprojected into view j at the same time, lies within a
//! relative band `tau` of j's recorded surface, the two views are taken to see the same
//! surface and are pulled together by Tukey's biweight of the relative gap
//! h = (d_j(u') - z_{j<-k}) / d_j(u'): rho(h) = tau^2 / 6 (1 - (1 - (h / tau)^2)^3), constant
//! (no gradient) outside the band, so occluded points and gross errors pass nothing. L_order
//! only pushes points out from in front of another view's surface; with a sparse reference
//! the covisible pixels between reference points are otherwise held only by the prior's shape
//! and L_struct, while here every covisible pixel constrains both views' depths (two rays 90
//! degrees apart meet at one depth each).

use super::order::{reprojection, Terms};
use super::ViewGeom;

/// Tukey's biweight of the relative gap h with band tau: (rho, d rho / dh); rho is
/// tau^2 / 6 outside the band, where the derivative is 0.
pub(crate) fn tukey(h: f64, tau: f64) -> (f64, f64) {
    let full = tau * tau / 6.0;
    let s = h / tau;
    if s.abs() >= 1.0 {
        return (full, 0.0);
    }
    let m = 1.0 - s * s;
    (full * (1.0 - m * m * m), h * m * m)
}

/// L_consist over all ordered pairs of `views` (one time step), normalised as L_order.
/// Returns weight * loss; adds weight * gradients into `grads`. (Stage 1 evaluates it in
/// L_order's pass, `order::reprojection`.)
pub fn consistency(views: &[&ViewGeom], depths: &[&[f64]], weight: f64, tau: f64, grads: &mut [&mut [f64]]) -> f64 {
    reprojection(views, depths, (0.0, Terms::EXACT), (weight, tau), grads).1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::fd;
    use crate::losses::order::tests::{bumpy_pair, two_views};

    /// Finite differences through both views, with some pixels inside the band and some out.
    #[test]
    fn consistency_gradients_through_both_views() {
        let (a, b) = two_views();
        let n = a.len();
        let (da, db) = bumpy_pair();
        let tau = 0.15;
        let run = |da: &[f64], db: &[f64]| {
            let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
            let l = consistency(&[&a, &b], &[da, db], 1.5, tau, &mut [&mut ga, &mut gb]);
            (l, ga, gb)
        };
        let (l, ga, gb) = run(&da, &db);
        assert!(l > 0.0);
        let inside = ga.iter().filter(|&&g| g != 0.0).count();
        assert!(inside > 0 && inside < n, "the test needs pixels in and out of the band: {inside} of {n}");
        let idx: Vec<usize> = (0..n).collect();
        fd::check("dA", &da, &ga, &idx, |x| run(x, &db).0);
        fd::check("dB", &db, &gb, &idx, |x| run(&da, x).0);
    }

    /// Two depth maps of one surface are (up to bilinear sampling) a minimum: the loss there
    /// is far below that of either view's depth off by 3 %, and so is its gradient.
    #[test]
    fn one_surface_seen_by_both_is_a_minimum() {
        let (a, b) = two_views();
        let n = a.len();
        // A plane through the origin facing both cameras (its normal between their
        // directions, so every pixel's ray meets it): exact depths by intersecting the rays.
        let nrm = (a.cam.center().normalize() + b.cam.center().normalize()).normalize();
        let depth = |v: &ViewGeom| -> Vec<f64> { v.rays_world.iter().map(|r| -nrm.dot(v.cam.center()) / nrm.dot(*r)).collect() };
        let (da, db) = (depth(&a), depth(&b));
        assert!(da.iter().chain(&db).all(|&d| d > 0.0 && d.is_finite()));
        let run = |da: &[f64], db: &[f64]| {
            let (mut ga, mut gb) = (vec![0.0; n], vec![0.0; n]);
            let l = consistency(&[&a, &b], &[da, db], 1.0, 0.1, &mut [&mut ga, &mut gb]);
            (l, ga.iter().chain(&gb).map(|g| g * g).sum::<f64>().sqrt())
        };
        let (l0, g0) = run(&da, &db);
        // The depth of a plane is not bilinear in the pixel position (its inverse is linear
        // along a row), so sampling leaves a residual; at 14x10 pixels it is ~0.3 %, a
        // hundredth of the loss of a 3 % error (rho ~ h^2 / 2).
        for (sa, sb) in [(1.03, 1.0), (1.0, 0.97)] {
            let (l1, g1) = run(&da.iter().map(|d| d * sa).collect::<Vec<_>>(), &db.iter().map(|d| d * sb).collect::<Vec<_>>());
            assert!(l0 < 0.02 * l1, "{l0} vs {l1}");
            assert!(g0 < 0.1 * g1, "{g0} vs {g1}");
        }
    }
}
