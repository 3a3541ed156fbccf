//! Properties of generated scenes: multi-view consistent depth, flow that matches the moved
//! geometry, a prior that is not an affine function of the truth, determinism.

use std::path::Path;
use uf_geom::DVec2;
use uf_io::Scene;
use uf_synth::{generate, SynthConfig};

fn make(dir: &Path, difficulty: &str, seed: u64) -> Scene {
    make_with(dir, difficulty, seed, &[])
}

fn make_with(dir: &Path, difficulty: &str, seed: u64, families: &[&str]) -> Scene {
    let mut cfg = SynthConfig::preset("tiny").unwrap();
    cfg.seed = seed;
    cfg.difficulty = difficulty.into();
    cfg.prior_errors = families.iter().map(|f| f.to_string()).collect();
    generate(&cfg, dir, &|| {}).unwrap();
    Scene::open(dir).unwrap()
}

/// Bilinear sample of a depth map at continuous pixel coordinates; None near invalid pixels.
fn bilinear(d: &ndarray::Array2<f32>, uv: DVec2) -> Option<f64> {
    let (h, w) = d.dim();
    let (x, y) = (uv.x - 0.5, uv.y - 0.5);
    if x < 0.0 || y < 0.0 || x > (w - 1) as f64 || y > (h - 1) as f64 {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (ax, ay) = (x - x0 as f64, y - y0 as f64);
    let v = [d[[y0, x0]], d[[y0, x1]], d[[y1, x0]], d[[y1, x1]]];
    if v.iter().any(|&z| z <= 0.0) {
        return None;
    }
    // Depth edges: neighbours from different surfaces cannot be interpolated.
    let (lo, hi) = v.iter().fold((f32::INFINITY, 0.0f32), |(l, h), &z| (l.min(z), h.max(z)));
    if hi > 1.05 * lo {
        return None;
    }
    // Inverse depth is affine in the image over a plane, so interpolate 1/z.
    let v: Vec<f64> = v.iter().map(|&z| 1.0 / z as f64).collect();
    Some(1.0 / ((v[0] * (1.0 - ax) + v[1] * ax) * (1.0 - ay) + (v[2] * (1.0 - ax) + v[3] * ax) * ay))
}

#[test]
fn gt_depth_is_consistent_across_views() {
    let d = tempfile::tempdir().unwrap();
    let s = make(d.path(), "medium", 3);
    let n = s.cameras.len();
    let (mut agree, mut visible, mut in_front) = (0usize, 0usize, 0usize);
    for f in [0, s.frames() - 1] {
        let depths: Vec<_> = (0..n).map(|c| s.gt_depth(c, f).unwrap().unwrap()).collect();
        for a in 0..n {
            for b in 0..n {
                if a == b {
                    continue;
                }
                let (ca, cb) = (&s.cameras[a], &s.cameras[b]);
                for ((y, x), &z) in depths[a].indexed_iter() {
                    let p = ca.unproject_pixel(x, y, z as f64);
                    let Some((uv, zb)) = cb.project(p) else { continue };
                    let Some(db) = bilinear(&depths[b], uv) else { continue };
                    // Occluded in b: the surface b sees is clearly in front.
                    if db < zb * 0.99 {
                        continue;
                    }
                    visible += 1;
                    if (db - zb).abs() < 0.01 * zb {
                        agree += 1;
                    } else {
                        in_front += 1; // b sees nothing at or behind the point: inconsistent
                    }
                }
            }
        }
    }
    let rate = agree as f64 / visible as f64;
    eprintln!("cross-view GT agreement {agree}/{visible} = {rate:.4}");
    assert!(visible > 5_000);
    // Misses are bilinear sampling across depth edges and grazing surfaces only.
    assert!(rate > 0.98, "GT agreement rate {rate}");
    assert!((in_front as f64) < 0.02 * visible as f64);
}

#[test]
fn gt_flow_matches_the_moved_geometry() {
    // Colour is carried by the surface, so following the flow must land on the same colour in
    // the next frame for non-occluded dynamic pixels, and static pixels have zero flow.
    let d = tempfile::tempdir().unwrap();
    let s = make(d.path(), "easy", 5);
    let (mut dyn_n, mut dyn_ok, mut moving, mut depth_ok) = (0, 0, 0, 0);
    for c in 0..s.cameras.len() {
        for f in 0..s.frames() - 1 {
            let flow = s.gt_flow(c, f).unwrap().unwrap();
            let mask = s.gt_mask(c, f).unwrap().unwrap();
            let (i0, i1) = (s.image(c, f).unwrap(), s.image(c, f + 1).unwrap());
            let (z0, z1) = (s.gt_depth(c, f).unwrap().unwrap(), s.gt_depth(c, f + 1).unwrap().unwrap());
            let w = s.cameras[c].width;
            for ((y, x), _) in z0.indexed_iter() {
                let (fx, fy) = (flow[[y, x, 0]] as f64, flow[[y, x, 1]] as f64);
                if !mask[y * w + x] {
                    assert!(fx.abs() < 1e-4 && fy.abs() < 1e-4, "static pixel with flow");
                    continue;
                }
                if fx.hypot(fy) > 0.3 {
                    moving += 1;
                }
                let (tx, ty) = ((x as f64 + 0.5 + fx).floor(), (y as f64 + 0.5 + fy).floor());
                if tx < 0.0 || ty < 0.0 || tx >= w as f64 || ty >= s.cameras[c].height as f64 {
                    continue;
                }
                let (tx, ty) = (tx as usize, ty as usize);
                // Skip pixels that become occluded (target much nearer than the source).
                if (z1[[ty, tx]] as f64) < 0.9 * z0[[y, x]] as f64 {
                    continue;
                }
                dyn_n += 1;
                let (a, b) = (i0.get(x, y), i1.get(tx, ty));
                if (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max) < 0.2 {
                    dyn_ok += 1;
                }
                // The next-frame depth at the target is the moved point's: the actors move
                // under 0.1 m per frame, so a larger jump means the flow left the surface.
                if (z1[[ty, tx]] - z0[[y, x]]).abs() < 0.15 {
                    depth_ok += 1;
                }
            }
        }
    }
    let rate = dyn_ok as f64 / dyn_n as f64;
    eprintln!("flow-warped colour agreement on dynamic pixels {dyn_ok}/{dyn_n} = {rate:.3}, moving {moving}");
    assert!(dyn_n > 200 && moving > 100);
    assert!(rate > 0.75, "flow colour agreement {rate}");
    let drate = depth_ok as f64 / dyn_n as f64;
    eprintln!("flow-warped depth agreement {drate:.3}");
    assert!(drate > 0.8, "flow depth agreement {drate}");
}

/// RMS of the per-(view, frame) least-squares affine fit of the prior onto GT disparity,
/// relative to the RMS of GT disparity.
fn affine_residual(s: &Scene) -> f64 {
    let mut acc = 0.0;
    let mut n = 0.0;
    for c in s.train_indices() {
        for f in 0..s.frames() {
            let m = s.mono(c, f).unwrap();
            let z = s.gt_depth(c, f).unwrap().unwrap();
            let pairs: Vec<(f64, f64)> =
                m.iter().zip(z.iter()).filter(|(_, &z)| z > 0.0).map(|(&m, &z)| (m as f64, 1.0 / z as f64)).collect();
            let k = pairs.len() as f64;
            let (mx, my) = (pairs.iter().map(|p| p.0).sum::<f64>() / k, pairs.iter().map(|p| p.1).sum::<f64>() / k);
            let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
            let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
            let b = sxy / sxx;
            let a = my - b * mx;
            let res: f64 = pairs.iter().map(|p| (a + b * p.0 - p.1).powi(2)).sum::<f64>() / k;
            let scale: f64 = pairs.iter().map(|p| p.1 * p.1).sum::<f64>() / k;
            acc += (res / scale).sqrt();
            n += 1.0;
        }
    }
    acc / n
}

#[test]
fn prior_is_not_affine_and_error_grows_with_difficulty() {
    let r: Vec<f64> = ["easy", "medium", "hard"]
        .iter()
        .map(|dif| {
            let d = tempfile::tempdir().unwrap();
            affine_residual(&make(d.path(), dif, 11))
        })
        .collect();
    eprintln!("relative affine-fit residual easy/medium/hard: {r:?}");
    // Pixel noise alone is 0.3% at easy; the structured errors must dominate.
    assert!(r[0] > 0.01, "easy prior is nearly affine: {}", r[0]);
    assert!(r[0] < r[1] && r[1] < r[2], "{r:?}");
}

#[test]
fn each_prior_error_family_is_not_affine_and_grows_with_difficulty() {
    // Per family: the per-(view, frame) affine fit leaves more residual than the same scene
    // without it (so the family is not removed by an affine map per image, as the init fits
    // one), and more at each harder difficulty.
    let residual = |dif: &str, fam: &[&str]| {
        let d = tempfile::tempdir().unwrap();
        affine_residual(&make_with(d.path(), dif, 11, fam))
    };
    let base: Vec<f64> = ["easy", "medium", "hard"].iter().map(|dif| residual(dif, &[])).collect();
    for fam in uf_synth::prior_errors::NAMES {
        let r: Vec<f64> = ["easy", "medium", "hard"].iter().map(|dif| residual(dif, &[fam])).collect();
        eprintln!("{fam}: relative affine-fit residual easy/medium/hard {r:?} (without: {base:?})");
        assert!(r.iter().zip(&base).all(|(f, b)| f > &(b * 1.02)), "{fam} leaves no more than the base prior: {r:?} vs {base:?}");
        assert!(r[0] < r[1] && r[1] < r[2], "{fam}: {r:?}");
    }
}

#[test]
fn generation_is_deterministic() {
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    make(a.path(), "medium", 7);
    make(b.path(), "medium", 7);
    make(c.path(), "medium", 8);
    for rel in ["scene.json", "images/cam01/00002.png", "mono/cam00/00003.npy", "reference/cam02/00001.conf.npy", "gt/flow/cam01/00000.npy"]
    {
        let fa = std::fs::read(a.path().join(rel)).unwrap();
        assert_eq!(fa, std::fs::read(b.path().join(rel)).unwrap(), "{rel} differs for the same seed");
        assert_ne!(fa, std::fs::read(c.path().join(rel)).unwrap(), "{rel} identical across seeds");
    }
}

#[test]
fn reference_is_coarse_consistent_and_weak_on_moving_parts() {
    let d = tempfile::tempdir().unwrap();
    let s = make(d.path(), "medium", 2);
    let (mut n_static, mut n_dyn, mut v_static, mut v_dyn, mut err_static, mut conf_dyn, mut conf_static) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for c in s.train_indices() {
        for f in 0..s.frames() {
            let r = s.reference(c, f).unwrap().unwrap();
            let z = s.gt_depth(c, f).unwrap().unwrap();
            let m = s.gt_mask(c, f).unwrap().unwrap();
            for (i, ((&rz, &rc), &gz)) in r.depth.iter().zip(r.conf.iter()).zip(z.iter()).enumerate() {
                let dynamic = m[i];
                if dynamic {
                    n_dyn += 1.0;
                } else {
                    n_static += 1.0;
                }
                if rz > 0.0 {
                    if dynamic {
                        v_dyn += 1.0;
                        conf_dyn += rc as f64;
                    } else {
                        v_static += 1.0;
                        conf_static += rc as f64;
                        err_static += ((rz - gz).abs() / gz) as f64;
                    }
                }
            }
        }
    }
    let (cov_s, cov_d) = (v_static / n_static, v_dyn / n_dyn);
    let mean_err = err_static / v_static;
    eprintln!("reference coverage static {cov_s:.3} dynamic {cov_d:.3}, static AbsRel {mean_err:.4}");
    assert!(cov_s > 0.5 && cov_s < 0.97, "static coverage {cov_s}");
    assert!(cov_d < 0.7 * cov_s, "moving parts not weaker: {cov_d}");
    assert!(conf_dyn / v_dyn < 0.6 * conf_static / v_static);
    // Coarse but close: error well above zero (not GT) and well below the prior's.
    assert!(mean_err > 0.003 && mean_err < 0.08, "static reference AbsRel {mean_err}");
}

#[test]
fn prior_error_families_change_only_the_prior() {
    // The families draw from streams of their own: with them the images, ground truth and
    // reference are byte for byte those of the same seed without them; the prior is not.
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    make(a.path(), "medium", 3);
    let mut cfg = SynthConfig::preset("tiny").unwrap();
    cfg.seed = 3;
    cfg.prior_errors = vec!["scale".into(), "bleed".into(), "drift".into(), "dynamic".into()];
    generate(&cfg, b.path(), &|| {}).unwrap();
    let s = Scene::open(b.path()).unwrap();
    for rel in ["images/cam01/00002.png", "gt/depth/cam00/00001.npy", "reference/cam02/00001.npy", "gt/flow/cam01/00000.npy"] {
        assert_eq!(std::fs::read(a.path().join(rel)).unwrap(), std::fs::read(b.path().join(rel)).unwrap(), "{rel} changed");
    }
    for c in s.train_indices() {
        let name = &s.cameras[c].name;
        let rel = format!("mono/{name}/00001.npy");
        assert_ne!(std::fs::read(a.path().join(&rel)).unwrap(), std::fs::read(b.path().join(&rel)).unwrap(), "{rel} unchanged");
    }
    cfg.prior_errors = vec!["warp".into()];
    let err = generate(&cfg, tempfile::tempdir().unwrap().path(), &|| {}).err().unwrap();
    assert!(err.contains("unknown prior error family"), "{err}");
}
