//! Inputs of Stage 1 in the normalised scene (E = target extent): per-(view, frame) reference
//! depth with confidence (dense maps, or sparse points splatted with a z-buffer), and the
//! closed-form affine initialisation of the monocular prior (docs/METHOD.md §1): weighted least
//! squares in disparity space (1/z_ref = a + b disp) or depth space, with guards.

use uf_geom::Camera;
use uf_io::MonoKind;

/// Depth clamp for the initial depth, in normalised units.
pub const MIN_DEPTH: f64 = 0.01;

/// Result of one affine fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    pub a: f64,
    pub b: f64,
    /// Reference pixels used.
    pub n: usize,
    /// True when the full fit was degenerate and a scale-only fit was used.
    pub scale_only: bool,
}

/// A slope within this many standard errors of zero is not determined by the samples.
const SLOPE_SIGMAS: f64 = 2.0;

/// The reduced-major-axis slope divides by max(r, this): b / r grows without bound as the
/// samples decorrelate, and a floor (rather than a switch back to b) keeps the slope
/// continuous in r.
const RMA_MIN_R: f64 = 0.5;

/// Weighted least squares of target = a + b x over the given samples; falls back to a
/// scale-only fit (a = 0) when the system is degenerate, gives a non-positive slope, or a
/// slope within [`SLOPE_SIGMAS`] standard errors of zero. That last case is a handful of
/// points at similar disparity (a sparse reference on one wall or floor): the full fit then
/// flattens the prior to a near-constant depth, which discards its structure and, measured on
/// a 3-camera triangulated suite scene, sent Stage 1 into collapse (AbsRel 0.21 -> 0.35);
/// the scale-only fit keeps the prior's shape.
///
/// With `rma` a determined slope is replaced by the reduced-major-axis one, sign(s_xy)
/// sqrt(s_yy / s_xx) = b / r, with r floored at [`RMA_MIN_R`]: with a triangulated reference
/// the least-squares slope comes out flattened (medians 0.43-0.82 of the chart's best), from
/// reference errors that move with the prior's disparity (points across depth edges), and
/// b = r sqrt(s_yy / s_xx) undoes a flattening by r (docs/BENCHMARKS.md, sessions 26 and 29).
/// Until session 33 samples under the floor kept b itself, a jump by 2x at r = 0.5 that moved
/// whole charts when a filter shifted r by 0.015 (session 32).
fn wls(xs: &[f64], ys: &[f64], ws: &[f64], rma: bool) -> Option<(f64, f64, bool)> {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for ((&x, &y), &w) in xs.iter().zip(ys).zip(ws) {
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
        syy += w * y * y;
    }
    if sw <= 0.0 {
        return None;
    }
    let den = sw * sxx - sx * sx;
    if den.abs() > 1e-12 * sw * sxx.max(1e-300) {
        let b = (sw * sxy - sx * sy) / den;
        let a = (sy - b * sx) / sw;
        if b > 0.0 && a.is_finite() && b.is_finite() && b > SLOPE_SIGMAS * slope_se(xs, ys, ws, a, b, den / sw) {
            let vy = sw * syy - sy * sy;
            let r = (sw * sxy - sx * sy) / (den * vy.max(0.0)).sqrt();
            if rma && r.is_finite() && r > 0.0 {
                let b = b / r.max(RMA_MIN_R);
                return Some(((sy - b * sx) / sw, b, false));
            }
            return Some((a, b, false));
        }
    }
    if sxx > 0.0 {
        let b = sxy / sxx;
        if b > 0.0 && b.is_finite() {
            return Some((0.0, b, true));
        }
    }
    None
}

/// Standard error of the WLS slope: residual variance sum(w r^2) / (n - 2) over the weighted
/// spread of x, `sxx_c` = sum(w (x - mean_w x)^2); n counts the samples of positive weight.
fn slope_se(xs: &[f64], ys: &[f64], ws: &[f64], a: f64, b: f64, sxx_c: f64) -> f64 {
    let n = ws.iter().filter(|&&w| w > 0.0).count();
    if n <= 2 || sxx_c <= 0.0 {
        return f64::INFINITY;
    }
    let rss: f64 = xs.iter().zip(ys).zip(ws).map(|((&x, &y), &w)| w * (y - a - b * x).powi(2)).sum();
    (rss / (n - 2) as f64 / sxx_c).sqrt()
}

fn sanitise(mono: &[f32]) -> Option<Vec<f64>> {
    // Guard: zero (or negative) disparity becomes half the smallest positive value.
    let min_pos = mono.iter().filter(|&&v| v > 0.0).fold(f64::INFINITY, |m, &v| m.min(v as f64));
    min_pos.is_finite().then(|| mono.iter().map(|&v| if v > 0.0 { v as f64 } else { 0.5 * min_pos }).collect())
}

/// The reference samples of one chart: (prior value, fit target, weight), the target being
/// 1 / z_ref for a disparity prior and z_ref for a depth prior. None when the prior is nowhere
/// positive.
pub fn samples(mono: &[f32], kind: MonoKind, dref: &[f64], wref: &[f64]) -> Option<Samples> {
    let m = sanitise(mono)?;
    let mut s = Samples::default();
    for i in 0..m.len() {
        if dref[i] > MIN_DEPTH && wref[i] > 0.0 {
            s.x.push(m[i]);
            s.y.push(if kind == MonoKind::Disparity { 1.0 / dref[i] } else { dref[i] });
            s.w.push(wref[i]);
        }
    }
    Some(s)
}

/// What an affine fit sees of one chart (`samples`).
#[derive(Clone, Debug, Default)]
pub struct Samples {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub w: Vec<f64>,
}

/// Fits the prior to the reference (weighted by `wref`; `dref` is 0 where there is none).
/// None when fewer than 10 reference pixels or no positive fit exists. `rma`: the
/// reduced-major-axis slope (`wls`; the `fast` preset's `init_rma`), else the paper's least
/// squares.
pub fn fit_affine(mono: &[f32], kind: MonoKind, dref: &[f64], wref: &[f64], rma: bool) -> Option<Affine> {
    let s = samples(mono, kind, dref, wref)?;
    fit_samples(&s.x, &s.y, &s.w, rma)
}

/// `fit_affine` on a chart's samples (`Samples`' x, y, w).
pub fn fit_samples(xs: &[f64], ys: &[f64], ws: &[f64], rma: bool) -> Option<Affine> {
    if xs.len() < 10 {
        return None;
    }
    let (mut a, mut b, mut scale_only) = wls(xs, ys, ws, rma)?;
    // Trimmed refits: samples more than TRIM robust sigmas (1.4826 MAD) off the fit get weight
    // 0. Still the paper's weighted least squares, minus gross outliers: triangulated references
    // hold some wrong matches and one of them can swing the fit (measured on the default synth
    // scene: initial AbsRel 0.21 -> 0.07 with triangulated points, 0.0509 -> 0.0507 with the
    // simulated reference).
    const TRIM: f64 = 2.5;
    for _ in 0..2 {
        let res: Vec<f64> = xs.iter().zip(ys).map(|(x, y)| (a + b * x - y).abs()).collect();
        let mut sorted: Vec<f64> = res.iter().zip(ws).filter(|(_, &w)| w > 0.0).map(|(r, _)| *r).collect();
        sorted.sort_by(f64::total_cmp);
        let sigma = 1.4826 * sorted[sorted.len() / 2];
        let wt: Vec<f64> = ws.iter().zip(&res).map(|(&w, &r)| if r <= TRIM * sigma.max(1e-12) { w } else { 0.0 }).collect();
        if wt.iter().filter(|&&w| w > 0.0).count() < (xs.len() / 2).max(10) {
            break;
        }
        match wls(xs, ys, &wt, rma) {
            Some(f) => (a, b, scale_only) = f,
            None => break,
        }
    }
    Some(Affine { a, b, n: xs.len(), scale_only })
}

/// The relative residual scale of `response_exponent`'s robust loss: the init's Cauchy scale
/// (`init_smooth`, `fit_init_cauchy`).
const EXPONENT_CAUCHY: f64 = 0.03;

/// The prior's value raised to `p` (positive values only; the rest stay for `sanitise`).
pub fn power(mono: &[f32], p: f64) -> Vec<f32> {
    mono.iter().map(|&v| if v > 0.0 { (v as f64).powf(p) as f32 } else { v }).collect()
}

/// One view's response exponent (`init_exponent`, ours): the p in [1 - range, 1 + range]
/// (steps of 0.05) whose affine fits of x^p, one per frame, leave the smallest robust
/// residual sum_i w_i log(1 + (r_i / 0.03)^2), r_i the relative residual of the fit target,
/// over all the view's frames. A monocular prior's error is partly a nonlinear function of
/// depth (a compressed far range): an affine map fitted to points at the depths two cameras
/// see then extrapolates wrongly to the depths only one sees. Ties keep the p nearest 1.
pub fn response_exponent(frames: &[Samples], rma: bool, range: f64) -> f64 {
    let steps = (range / 0.05).round() as i64;
    let cost = |p: f64| -> f64 {
        let mut c = 0.0;
        for s in frames {
            let xp: Vec<f64> = s.x.iter().map(|&x| x.powf(p)).collect();
            let Some(f) = fit_samples(&xp, &s.y, &s.w, rma) else { continue };
            for ((&x, &y), &w) in xp.iter().zip(&s.y).zip(&s.w) {
                let r = (f.a + f.b * x - y) / y;
                c += w * (r / EXPONENT_CAUCHY).powi(2).ln_1p();
            }
        }
        c
    };
    // Candidates ordered by distance from 1: `min_by` keeps the first of equal costs, so a tie
    // keeps the smaller change.
    let mut ps: Vec<f64> = (-steps..=steps).map(|k| 1.0 + 0.05 * k as f64).collect();
    ps.sort_by(|a, b| (a - 1.0).abs().total_cmp(&(b - 1.0).abs()));
    ps.into_iter().map(|p| (p, cost(p))).min_by(|a, b| a.1.total_cmp(&b.1)).map_or(1.0, |(p, _)| p)
}

/// Applies a fit: depth = 1 / (a + b disp) (or a + b depth), clamped to [MIN_DEPTH, max_depth].
pub fn apply_affine(mono: &[f32], kind: MonoKind, f: &Affine, max_depth: f64) -> Vec<f64> {
    let m = sanitise(mono).unwrap_or_else(|| vec![1.0; mono.len()]);
    m.iter()
        .map(|&x| {
            let v = f.a + f.b * x;
            let z = if kind == MonoKind::Disparity {
                if v > 1.0 / max_depth {
                    1.0 / v
                } else {
                    max_depth
                }
            } else {
                v
            };
            z.clamp(MIN_DEPTH, max_depth)
        })
        .collect()
}

/// Fit and apply in one go.
pub fn affine_init(mono: &[f32], kind: MonoKind, dref: &[f64], wref: &[f64], max_depth: f64) -> Option<(Vec<f64>, Affine)> {
    let f = fit_affine(mono, kind, dref, wref, false)?;
    Some((apply_affine(mono, kind, &f, max_depth), f))
}

/// Splats sparse world points into a camera with a z-buffer: per-pixel nearest depth, 0 where
/// no point lands.
pub fn splat_points(cam: &Camera, points: &[[f64; 3]]) -> Vec<f64> {
    let (w, h) = (cam.width, cam.height);
    let mut d = vec![0.0; w * h];
    for p in points {
        if let Some((uv, z)) = cam.project(glam::DVec3::from_array(*p)) {
            if cam.contains(uv) {
                let i = (uv.y as usize).min(h - 1) * w + (uv.x as usize).min(w - 1);
                if d[i] == 0.0 || z < d[i] {
                    d[i] = z;
                }
            }
        }
    }
    d
}

/// Quantiles of a set of depths at probabilities i / (n - 1), i = 0..n.
pub fn quantiles(values: &[f64], n: usize) -> Vec<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return vec![0.0; n];
    }
    (0..n).map(|i| v[((i as f64 / (n - 1) as f64) * (v.len() - 1) as f64).round() as usize]).collect()
}

/// Quantile-normalised coordinate in [0, 1]: u = (i + (d - q_i) / (q_{i+1} - q_i)) / (n - 1)
/// for q_i <= d < q_{i+1} (docs/METHOD.md §1), clamped at the ends.
pub fn quantile_coord(q: &[f64], d: f64) -> f64 {
    let n = q.len();
    if d <= q[0] {
        return 0.0;
    }
    if d >= q[n - 1] {
        return 1.0;
    }
    let i = q.partition_point(|&x| x <= d) - 1;
    let span = q[i + 1] - q[i];
    let f = if span > 0.0 { (d - q[i]) / span } else { 0.0 };
    (i as f64 + f) / (n - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn affine_fit_recovers_an_exact_disparity_map_and_guards() {
        // Reference depth z, prior disparity = 3 / z + 0.2 (unknown scale and shift).
        let z: Vec<f64> = (0..200).map(|i| 1.0 + i as f64 * 0.05).collect();
        let mono: Vec<f32> = z.iter().map(|z| (3.0 / z + 0.2) as f32).collect();
        let w = vec![1.0; 200];
        let (d, fit) = affine_init(&mono, MonoKind::Disparity, &z, &w, 100.0).unwrap();
        assert!(!fit.scale_only && fit.n == 200);
        for (a, b) in d.iter().zip(&z) {
            assert!((a - b).abs() < 1e-4 * b, "{a} vs {b}");
        }
        // Depth priors are fitted in depth space.
        let mono_d: Vec<f32> = z.iter().map(|z| (0.5 * z + 1.0) as f32).collect();
        let (d, _) = affine_init(&mono_d, MonoKind::Depth, &z, &w, 100.0).unwrap();
        assert!(d.iter().zip(&z).all(|(a, b)| (a - b).abs() < 1e-4));
        // All-zero reference: no fit.
        assert!(affine_init(&mono, MonoKind::Disparity, &vec![0.0; 200], &w, 100.0).is_none());
        // Constant prior: degenerate, scale-only fallback, finite output.
        let flat = vec![0.5f32; 200];
        let (d, fit) = affine_init(&flat, MonoKind::Disparity, &z, &w, 100.0).unwrap();
        assert!(fit.scale_only && d.iter().all(|v| v.is_finite() && *v > 0.0));
        // Zero disparity (sky) maps to a finite far depth.
        let mut m2 = mono.clone();
        m2[5] = 0.0;
        let (d, _) = affine_init(&m2, MonoKind::Disparity, &z, &w, 100.0).unwrap();
        assert!(d[5].is_finite() && d[5] > d[4]);
    }

    #[test]
    fn the_response_exponent_finds_a_power_law_prior_and_keeps_an_affine_one() {
        // Three frames of one view, reference depths 1..4, each frame with its own scale and
        // shift: prior = s (1 / z)^(1 / 1.2) + o, so x^1.2 is affine in 1 / z only up to the
        // shift; with o = 0 it is exact, and p = 1.2 recovers the depths.
        let z: Vec<f64> = (0..120).map(|i| 1.0 + i as f64 * 0.025).collect();
        let w = vec![1.0; z.len()];
        let frames = |gamma: f64| -> Vec<Samples> {
            [0.7, 1.0, 1.6]
                .iter()
                .map(|&s| {
                    let mono: Vec<f32> = z.iter().map(|z| (s * (1.0 / z).powf(gamma)) as f32).collect();
                    samples(&mono, MonoKind::Disparity, &z, &w).unwrap()
                })
                .collect()
        };
        for rma in [false, true] {
            let p = response_exponent(&frames(1.0 / 1.2), rma, 0.4);
            assert!((p - 1.2).abs() < 1e-9, "power law: p = {p} (rma {rma})");
            assert_eq!(response_exponent(&frames(1.0), rma, 0.4), 1.0, "affine prior (rma {rma})");
            // An exponent outside the range ends at the range's edge, never beyond it.
            assert!((response_exponent(&frames(1.0 / 1.3), rma, 0.2) - 1.2).abs() < 1e-9);
        }
        // Applied: the affine fit of the powered prior gives the reference depth back.
        let mono: Vec<f32> = z.iter().map(|z| (2.0 * (1.0 / z).powf(1.0 / 1.2)) as f32).collect();
        let mono_p = power(&mono, 1.2);
        let fit = fit_affine(&mono_p, MonoKind::Disparity, &z, &w, false).unwrap();
        let d = apply_affine(&mono_p, MonoKind::Disparity, &fit, 100.0);
        assert!(d.iter().zip(&z).all(|(a, b)| (a - b).abs() < 1e-4 * b));
        let d1 = apply_affine(&mono, MonoKind::Disparity, &fit_affine(&mono, MonoKind::Disparity, &z, &w, false).unwrap(), 100.0);
        let err = |d: &[f64]| d.iter().zip(&z).map(|(a, b)| (a - b).abs() / b).fold(0.0, f64::max);
        assert!(err(&d1) > 0.01, "the unpowered fit is visibly off: {}", err(&d1));
        // No samples with spread (one depth): every candidate fails alike and p stays 1.
        let flat = vec![Samples { x: vec![0.5; 20], y: vec![1.0; 20], w: vec![1.0; 20] }];
        assert_eq!(response_exponent(&flat, false, 0.4), 1.0);
        // Non-positive prior values are left for `sanitise`, never NaN.
        assert_eq!(power(&[0.0, -1.0, 4.0], 0.5), vec![0.0, -1.0, 2.0]);
    }

    #[test]
    fn the_reduced_major_axis_undoes_the_dilution_of_an_error_in_the_prior() {
        // True disparity t uniform on [0.2, 1.2] (variance 1/12); the prior x = t + e1 and the
        // reference y = 0.5 + 2 t + 2 e2, e1 and e2 independent, uniform on +-0.25 (variance
        // 1/48): the same error on both sides in the units of the true map y = 0.5 + 2 x.
        // Least squares shrinks the slope by var t / (var t + var e1) = 0.8; the reduced major
        // axis sqrt(var y / var x) is exact for this ratio of error variances.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut u = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = 20_000;
        let t: Vec<f64> = (0..n).map(|_| 0.2 + u()).collect();
        let xs: Vec<f64> = t.iter().map(|&t| t + 0.5 * u() - 0.25).collect();
        let ys: Vec<f64> = t.iter().map(|&t| 0.5 + 2.0 * t + 2.0 * (0.5 * u() - 0.25)).collect();
        let ws = vec![1.0; n];
        // Sampling error of either slope at n = 20,000: ~0.006; the bounds leave 0.02.
        let (_, b_ls, _) = wls(&xs, &ys, &ws, false).unwrap();
        assert!((b_ls - 1.6).abs() < 0.02, "least squares {b_ls}");
        let (a, b, scale_only) = wls(&xs, &ys, &ws, true).unwrap();
        assert!(!scale_only && (b - 2.0).abs() < 0.02 && (a - 0.5).abs() < 0.02, "reduced major axis {a} + {b} x");
        // Samples that barely correlate (r < 0.5) take b / 0.5: b / r would grow without bound.
        let ys: Vec<f64> = t.iter().map(|&t| 0.5 + 0.2 * t + (u() - 0.5)).collect();
        let (_, b_ls, _) = wls(&xs, &ys, &ws, false).unwrap();
        let (_, b, _) = wls(&xs, &ys, &ws, true).unwrap();
        assert!((b - b_ls / RMA_MIN_R).abs() <= 1e-12 * b, "{b} vs {b_ls}");
    }

    #[test]
    fn the_reduced_major_axis_slope_is_continuous_where_the_correlation_crosses_its_floor() {
        // y = x + c z with z orthogonal to x and to the constant (weighted, unit weights):
        // the least-squares slope is exactly 1 and r = 1 / sqrt(1 + c^2 var z / var x), so c
        // sets r. Either side of r = 0.5 the slope is 1 / max(r, 0.5), within 0.4 % of 2 at
        // r = 0.5 +- 0.001; a switch back to least squares below the floor would give 1 there.
        let n = 400;
        let xs: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
        let mx = xs.iter().sum::<f64>() / n as f64;
        let zr: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 / 101.0).collect();
        // Gram-Schmidt against 1 and x.
        let mz = zr.iter().sum::<f64>() / n as f64;
        let z0: Vec<f64> = zr.iter().map(|z| z - mz).collect();
        let xc: Vec<f64> = xs.iter().map(|x| x - mx).collect();
        let vx: f64 = xc.iter().map(|x| x * x).sum();
        let k = z0.iter().zip(&xc).map(|(z, x)| z * x).sum::<f64>() / vx;
        let z: Vec<f64> = z0.iter().zip(&xc).map(|(z, x)| z - k * x).collect();
        let vz: f64 = z.iter().map(|z| z * z).sum();
        let ws = vec![1.0; n];
        let slope = |r: f64| {
            let c = ((1.0 / (r * r) - 1.0) * vx / vz).sqrt();
            let ys: Vec<f64> = xs.iter().zip(&z).map(|(x, z)| 1.0 + x + c * z).collect();
            let (_, b_ls, _) = wls(&xs, &ys, &ws, false).unwrap();
            assert!((b_ls - 1.0).abs() < 1e-9, "least squares {b_ls}");
            wls(&xs, &ys, &ws, true).unwrap().1
        };
        let (above, below) = (slope(0.501), slope(0.499));
        assert!((above - 1.0 / 0.501).abs() < 1e-6 && (below - 2.0).abs() < 1e-6, "{above} {below}");
        assert!((above / below - 1.0).abs() < 0.004);
    }

    #[test]
    fn an_undetermined_slope_falls_back_to_scale_only() {
        // 16 points at similar disparity (0.7-1.0) whose depths follow the prior only up to
        // noise as large as their spread: the full fit's slope is within two standard errors
        // of zero and would flatten the prior; the scale-only fit keeps its shape.
        let mono: Vec<f32> = (0..16).map(|i| 0.7 + 0.02 * i as f32).collect();
        let noise = [0.06, -0.05, 0.04, -0.06, 0.05, -0.04, 0.06, -0.05, 0.04, -0.06, 0.05, -0.04, 0.06, -0.05, 0.04, -0.06];
        let z: Vec<f64> = mono.iter().zip(noise).map(|(&m, e)| 1.0 / (0.3 * m as f64 + e)).collect();
        let w = vec![1.0; 16];
        let f = fit_affine(&mono, MonoKind::Disparity, &z, &w, false).unwrap();
        assert!(f.scale_only && f.a == 0.0 && (f.b - 0.3).abs() < 0.03, "{f:?}");
        // The same points with the noise at a tenth: the slope is determined, the fit affine.
        let z: Vec<f64> = mono.iter().zip(noise).map(|(&m, e)| 1.0 / (0.1 + 0.3 * m as f64 + 0.1 * e)).collect();
        let f = fit_affine(&mono, MonoKind::Disparity, &z, &w, false).unwrap();
        assert!(!f.scale_only && (f.b - 0.3).abs() < 0.1, "{f:?}");
    }

    #[test]
    fn affine_fit_ignores_gross_outliers() {
        // 200 exact samples plus 30 wrong matches at a third of the true depth.
        let mut z: Vec<f64> = (0..230).map(|i| 1.0 + (i % 200) as f64 * 0.05).collect();
        let mono: Vec<f32> = z.iter().map(|z| (3.0 / z + 0.2) as f32).collect();
        for v in z.iter_mut().skip(200) {
            *v /= 3.0;
        }
        let w = vec![1.0; 230];
        let f = fit_affine(&mono, MonoKind::Disparity, &z, &w, false).unwrap();
        // Exact samples give 1/z = (disp - 0.2) / 3: a = -0.2/3, b = 1/3 (f32 prior: ~1e-6).
        assert!((f.b - 1.0 / 3.0).abs() < 1e-5 && (f.a + 0.2 / 3.0).abs() < 1e-5, "{f:?}");
        // Plain least squares is pulled far off by them.
        let xs: Vec<f64> = mono.iter().map(|&m| m as f64).collect();
        let ys: Vec<f64> = z.iter().map(|z| 1.0 / z).collect();
        let (_, b, _) = wls(&xs, &ys, &w, false).unwrap();
        assert!((b - 1.0 / 3.0).abs() > 0.05, "{b}");
    }

    #[test]
    fn quantile_coordinates_are_monotone_and_hit_the_knots() {
        let v: Vec<f64> = (0..1000).map(|i| (i as f64 / 100.0).exp()).collect();
        let q = quantiles(&v, 11);
        assert!((quantile_coord(&q, q[3]) - 0.3).abs() < 1e-12);
        let mut prev = -1.0;
        for x in &v {
            let u = quantile_coord(&q, *x);
            assert!(u >= prev && (0.0..=1.0).contains(&u));
            prev = u;
        }
    }
}
