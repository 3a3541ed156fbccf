//! Scale-and-shift-invariant L1 between the deformed depth and the monocular reference
//! (paper eq. 9-10: each map minus its median, divided by its mean absolute deviation), and
//! the public code's variant (least-squares scale/shift of the prediction onto the reference).
//! Gradients are exact (through the median element and the MAD / the closed-form fit).

/// Lower median (torch.median convention) and its index.
fn median(v: &[f64]) -> (f64, usize) {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    let k = (v.len() - 1) / 2;
    idx.select_nth_unstable_by(k, |&a, &b| v[a].total_cmp(&v[b]));
    (v[idx[k]], idx[k])
}

/// The median and the mean absolute deviation from it (at least 1e-12) that normalise a map.
pub(crate) fn median_mad(v: &[f64]) -> (f64, usize, f64) {
    let (m, mi) = median(v);
    let s = (v.iter().map(|x| (x - m).abs()).sum::<f64>() / v.len() as f64).max(1e-12);
    (m, mi, s)
}

fn normalise(v: &[f64]) -> (Vec<f64>, f64, usize, f64) {
    let (m, mi, s) = median_mad(v);
    (v.iter().map(|x| (x - m) / s).collect(), m, mi, s)
}

/// Paper SSI over `valid` pixels. Returns weight * loss; adds weight * dL/dd into `g`.
pub fn ssi_median_mad(d: &[f64], reference: &[f64], valid: &[usize], weight: f64, g: &mut [f64]) -> f64 {
    let n = valid.len();
    if n < 2 {
        return 0.0;
    }
    let pv: Vec<f64> = valid.iter().map(|&i| d[i]).collect();
    let rv: Vec<f64> = valid.iter().map(|&i| reference[i]).collect();
    let (pn, m, mi, s) = normalise(&pv);
    let (rn, _, _, _) = normalise(&rv);
    let nf = n as f64;
    let mut loss = 0.0;
    let e: Vec<f64> = pn
        .iter()
        .zip(&rn)
        .map(|(a, b)| {
            loss += (a - b).abs() / nf;
            (a - b).signum() / nf
        })
        .collect();
    // dL/dd_i = e_i / s - [i = med] A / s - B / s^2 * ds/dd_i,
    // A = sum e, B = sum e (d - m), ds/dd_i = (sign(d_i - m) - [i = med] sum_j sign(d_j - m)) / n.
    let a: f64 = e.iter().sum();
    let b: f64 = e.iter().zip(&pv).map(|(e, x)| e * (x - m)).sum();
    let ssum: f64 = pv.iter().map(|x| (x - m).signum()).sum();
    for (k, &i) in valid.iter().enumerate() {
        let mut ds = (pv[k] - m).signum() / nf;
        let mut gi = e[k] / s;
        if k == mi {
            gi -= a / s;
            ds -= ssum / nf;
        }
        gi -= b / (s * s) * ds;
        g[i] += weight * gi;
    }
    weight * loss
}

/// Public-code SSI: (s, t) = argmin ||s d + t - ref||^2 in closed form, loss mean |s d + t - ref|.
pub fn ssi_least_squares(d: &[f64], reference: &[f64], valid: &[usize], weight: f64, g: &mut [f64]) -> f64 {
    let n = valid.len();
    if n < 2 {
        return 0.0;
    }
    let nf = n as f64;
    let mu = valid.iter().map(|&i| d[i]).sum::<f64>() / nf;
    let mu0 = valid.iter().map(|&i| reference[i]).sum::<f64>() / nf;
    let c = valid.iter().map(|&i| (d[i] - mu) * (reference[i] - mu0)).sum::<f64>() / nf;
    let v = (valid.iter().map(|&i| (d[i] - mu).powi(2)).sum::<f64>() / nf).max(1e-12);
    let s = c / v;
    let t = mu0 - s * mu;
    let mut loss = 0.0;
    let e: Vec<f64> = valid
        .iter()
        .map(|&i| {
            let r = s * d[i] + t - reference[i];
            loss += r.abs() / nf;
            r.signum() / nf
        })
        .collect();
    let se: f64 = e.iter().sum();
    let sed: f64 = e.iter().zip(valid).map(|(e, &i)| e * d[i]).sum();
    for (k, &i) in valid.iter().enumerate() {
        let dc = (reference[i] - mu0) / nf;
        let dv = 2.0 * (d[i] - mu) / nf;
        let dsd = (dc * v - c * dv) / (v * v);
        // dL/dd_i = e_i s + ds (sum e d - mu sum e) - (s / n) sum e
        g[i] += weight * (e[k] * s + dsd * (sed - mu * se) - s / nf * se);
    }
    weight * loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::fd;

    #[test]
    fn ssi_gradients_and_invariance() {
        let (w, h) = (9, 7);
        let d = fd::bumpy(w, h, 0.1);
        let r: Vec<f64> = fd::bumpy(w, h, 0.9).iter().map(|x| 2.0 * x + 1.0).collect();
        let valid: Vec<usize> = (0..w * h).filter(|i| i % 5 != 0).collect();
        let mut g = vec![0.0; w * h];
        ssi_median_mad(&d, &r, &valid, 1.3, &mut g);
        fd::check("median-mad", &d, &g, &valid, |x| ssi_median_mad(x, &r, &valid, 1.3, &mut vec![0.0; w * h]));
        let mut g = vec![0.0; w * h];
        ssi_least_squares(&d, &r, &valid, 0.7, &mut g);
        fd::check("lsq", &d, &g, &valid, |x| ssi_least_squares(x, &r, &valid, 0.7, &mut vec![0.0; w * h]));
        // Invariance: an affine copy of the reference has zero loss under both variants.
        let aff: Vec<f64> = r.iter().map(|x| 0.3 * x - 2.0).collect();
        assert!(ssi_median_mad(&aff, &r, &valid, 1.0, &mut vec![0.0; w * h]) < 1e-12);
        assert!(ssi_least_squares(&aff, &r, &valid, 1.0, &mut vec![0.0; w * h]) < 1e-9);
    }
}
