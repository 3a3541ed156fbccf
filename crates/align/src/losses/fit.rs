//! L_fit (MAtCha's SfM fitting loss): mean over reference pixels of
//! c |D - D_ref| - alpha log c with a learnable per-pixel confidence c = 1 + exp(theta),
//! weighted by the reference confidence when given.

/// Returns the loss; adds `weight * dL/dD` into `gd` and `weight * dL/dtheta` into `gt`.
pub fn fit(d: &[f64], dref: &[f64], wref: &[f64], theta: &[f64], alpha: f64, weight: f64, gd: &mut [f64], gt: &mut [f64]) -> f64 {
    let wsum: f64 = dref.iter().zip(wref).filter(|(&r, _)| r > 0.0).map(|(_, &w)| w).sum();
    if wsum <= 0.0 {
        return 0.0;
    }
    let mut loss = 0.0;
    for i in 0..d.len() {
        if dref[i] <= 0.0 || wref[i] <= 0.0 {
            continue;
        }
        let e = theta[i].exp();
        let c = 1.0 + e;
        let r = d[i] - dref[i];
        let k = wref[i] / wsum;
        loss += k * (c * r.abs() - alpha * c.ln());
        gd[i] += weight * k * c * r.signum();
        gt[i] += weight * k * (r.abs() - alpha / c) * e;
    }
    weight * loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::fd;

    #[test]
    fn fit_gradients() {
        let n = 50;
        let d = fd::bumpy(10, 5, 0.3);
        let dref: Vec<f64> = (0..n).map(|i| if i % 4 == 0 { 0.0 } else { 3.1 + 0.01 * i as f64 }).collect();
        let wref: Vec<f64> = (0..n).map(|i| 0.2 + (i % 5) as f64 * 0.2).collect();
        let theta: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.37).sin()).collect();
        let (mut gd, mut gt) = (vec![0.0; n], vec![0.0; n]);
        fit(&d, &dref, &wref, &theta, 0.2, 1.7, &mut gd, &mut gt);
        let all: Vec<usize> = (0..n).collect();
        fd::check("dD", &d, &gd, &all, |x| fit(x, &dref, &wref, &theta, 0.2, 1.7, &mut vec![0.0; n], &mut vec![0.0; n]));
        fd::check("dtheta", &theta, &gt, &all, |x| fit(&d, &dref, &wref, x, 0.2, 1.7, &mut vec![0.0; n], &mut vec![0.0; n]));
        // The optimal confidence for residual r solves |r| = alpha / c.
        assert!(gd.iter().step_by(4).all(|&g| g == 0.0));
    }
}
