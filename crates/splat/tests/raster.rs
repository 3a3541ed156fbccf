//! The rasteriser against an independent brute-force renderer (ray-plane intersection in world
//! space, global depth order, no tiles, no bounding boxes), finite differences for every
//! parameter and output channel, and degenerate splats.

mod common;

use common::{brute, cam, random_scene, Maps};
use rand::{Rng, SeedableRng};
use uf_splat::project::{project, RCam};
use uf_splat::{backward, render, Gaussians, Render, RenderGrad, Settings};

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn assert_match(a: &Render, b: &Maps, what: &str) {
    for (name, x, y) in [
        ("rgb", &a.rgb, &b.rgb),
        ("alpha", &a.alpha, &b.alpha),
        ("depth", &a.depth_sum, &b.depth_sum),
        ("median", &a.median, &b.median),
        ("normal", &a.normal_sum, &b.normal_sum),
        ("distortion", &a.distortion, &b.distortion),
    ] {
        let d = max_diff(x, y);
        assert!(d < 1e-5, "{what}: {name} differs by {d}");
    }
}

#[test]
fn tiled_renderer_matches_brute_force() {
    let bg = [0.2, 0.4, 0.9];
    for seed in 0..4 {
        // Many splats overlapping several tiles, some partly off-screen.
        let mut g = random_scene(60, seed, 3, 1.6);
        // Edge-on: normal perpendicular to the viewing direction.
        g.push(
            [0.1, 0.0, 0.4],
            [std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0],
            [-0.5, -0.6],
            1.5,
            [0.9, 0.1, 0.1],
        );
        // Behind the near plane and behind the camera.
        g.push([0.3, -3.9, 1.2], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.1, 0.9, 0.1]);
        g.push([0.3, -6.0, 1.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0], 2.0, [0.1, 0.9, 0.1]);
        // Large, covering many tiles; and far off-screen.
        g.push([0.0, 1.0, 0.3], [0.9, 0.1, 0.3, 0.0], [0.8, 0.5], 0.5, [0.5, 0.5, 0.1]);
        g.push([30.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.5, 0.5, 0.1]);
        let c = cam(70, 45);
        let s = Settings::reference(bg);
        let t = render(&g, &c, &s);
        let b = brute(&g, &c, bg);
        assert_match(&t, &b, &format!("seed {seed}"));
        assert!(t.alpha.iter().any(|&a| a > 0.5));
    }
}

/// Random weights for every output channel; L = sum of weighted outputs.
fn weights(r: &Render, seed: u64) -> RenderGrad {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut v = |n: usize| (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect::<Vec<f64>>();
    let n = r.width * r.height;
    RenderGrad { rgb: v(3 * n), alpha: v(n), depth_sum: v(n), median: v(n), normal_sum: v(3 * n), distortion: v(n) }
}

fn loss(r: &Render, wg: &RenderGrad) -> f64 {
    let d = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    d(&r.rgb, &wg.rgb)
        + d(&r.alpha, &wg.alpha)
        + d(&r.depth_sum, &wg.depth_sum)
        + d(&r.median, &wg.median)
        + d(&r.normal_sum, &wg.normal_sum)
        + d(&r.distortion, &wg.distortion)
}

#[test]
fn gradients_match_finite_differences_for_every_parameter() {
    let c = cam(28, 20);
    let s = Settings::reference([0.3, 0.2, 0.1]);
    for seed in [11, 12] {
        let g = random_scene(5, seed, 3, 0.6);
        let r = render(&g, &c, &s);
        let wg = weights(&r, seed);
        let grads = backward(&g, &c, &r, &wg);
        let f = |g2: &Gaussians| loss(&render(g2, &c, &s), &wg);
        let h = 1e-6;
        let mut checked = 0;
        let mut check = |name: String, analytic: f64, mut set: Box<dyn FnMut(&mut Gaussians, f64)>| {
            let mut p = g.clone();
            set(&mut p, h);
            let mut m = g.clone();
            set(&mut m, -h);
            let fd = (f(&p) - f(&m)) / (2.0 * h);
            let err = (fd - analytic).abs() / fd.abs().max(analytic.abs()).max(1e-3);
            assert!(err < 1e-4, "seed {seed} {name}: analytic {analytic} vs fd {fd}");
            checked += 1;
        };
        for i in 0..g.len() {
            for k in 0..3 {
                check(format!("mean[{i}][{k}]"), grads[i].mean[k], Box::new(move |g: &mut Gaussians, d| g.mean[i][k] += d));
            }
            for k in 0..4 {
                check(format!("quat[{i}][{k}]"), grads[i].quat[k], Box::new(move |g: &mut Gaussians, d| g.quat[i][k] += d));
            }
            for k in 0..2 {
                check(format!("scale[{i}][{k}]"), grads[i].log_scale[k], Box::new(move |g: &mut Gaussians, d| g.log_scale[i][k] += d));
            }
            check(format!("opacity[{i}]"), grads[i].opacity, Box::new(move |g: &mut Gaussians, d| g.opacity[i] += d));
            for k in [0, 1, 3, 5, 8, 9, 12, 15] {
                for ch in 0..3 {
                    check(format!("sh[{i}][{k}][{ch}]"), grads[i].sh[k][ch], Box::new(move |g: &mut Gaussians, d| g.sh[i][k][ch] += d));
                }
            }
        }
        assert!(checked > 100);
    }
}

#[test]
fn each_output_channel_has_correct_gradients() {
    // One channel at a time, so a wrong channel cannot hide behind the others.
    let c = cam(24, 18);
    let s = Settings::reference([0.0; 3]);
    let g = random_scene(4, 21, 1, 0.5);
    let r = render(&g, &c, &s);
    let full = weights(&r, 3);
    let n = r.width * r.height;
    let only = |k: usize| -> RenderGrad {
        let z = |len: usize| vec![0.0; len];
        let mut wg = RenderGrad { rgb: z(3 * n), alpha: z(n), depth_sum: z(n), median: z(n), normal_sum: z(3 * n), distortion: z(n) };
        match k {
            0 => wg.rgb = full.rgb.clone(),
            1 => wg.alpha = full.alpha.clone(),
            2 => wg.depth_sum = full.depth_sum.clone(),
            3 => wg.median = full.median.clone(),
            4 => wg.normal_sum = full.normal_sum.clone(),
            _ => wg.distortion = full.distortion.clone(),
        }
        wg
    };
    for k in 0..6 {
        let wg = only(k);
        let grads = backward(&g, &c, &r, &wg);
        let h = 1e-6;
        for i in 0..g.len() {
            for a in 0..3 {
                let mut p = g.clone();
                p.mean[i][a] += h;
                let mut m = g.clone();
                m.mean[i][a] -= h;
                let fd = (loss(&render(&p, &c, &s), &wg) - loss(&render(&m, &c, &s), &wg)) / (2.0 * h);
                let an = grads[i].mean[a];
                assert!((fd - an).abs() <= 1e-4 * fd.abs().max(an.abs()).max(1e-3), "channel {k} mean[{i}][{a}]: {an} vs {fd}");
            }
        }
    }
}

#[test]
fn degenerate_splats_give_finite_outputs_and_gradients() {
    let c = cam(32, 24);
    let mut g = random_scene(3, 5, 2, 0.5);
    g.push([0.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], [-200.0, -200.0], 1.0, [0.5; 3]); // zero scale
    g.push([0.1, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 1.0, [0.5; 3]); // zero quaternion
    g.push([0.0, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0], [40.0, 40.0], 1.0, [0.5; 3]); // huge scale
    g.push([0.05, 0.2, 0.3], [1.0, 0.1, 0.0, 0.0], [100.0, 100.0], 1.0, [0.5; 3]); // past f32's range
    g.push([0.2, 0.1, 0.3], [1.0, 0.2, 0.0, 0.0], [-1.0, -1.0], -1000.0, [0.5; 3]); // opacity 0
    g.push([-0.2, 0.1, 0.3], [1.0, 0.0, 0.2, 0.0], [-1.0, -1.0], 1000.0, [0.5; 3]); // opacity 1
    for s in [Settings::reference([0.0; 3]), Settings::default()] {
        let r = render(&g, &c, &s);
        for v in r.rgb.iter().chain(&r.alpha).chain(&r.depth_sum).chain(&r.median).chain(&r.normal_sum).chain(&r.distortion) {
            assert!(v.is_finite());
        }
        let grads = backward(&g, &c, &r, &weights(&r, 1));
        for gr in &grads {
            let vals =
                gr.mean.iter().chain(&gr.quat).chain(&gr.log_scale).chain(std::iter::once(&gr.opacity)).chain(gr.sh.iter().flatten());
            for v in vals {
                assert!(v.is_finite(), "{gr:?}");
            }
        }
    }
}

#[test]
fn a_large_surfel_never_gives_depths_behind_the_near_plane() {
    // A 20 m horizontal surfel 0.33 m below the camera: the rays of the upper rows go upwards
    // and meet its plane only behind the camera, well inside its 3-sigma disc. Those are no
    // intersections (the low-pass disc stands in), so every depth is beyond the near plane.
    let c = cam(70, 45);
    let mut g = Gaussians { sh_degree: 0, ..Default::default() };
    g.push([0.19, -2.54, 0.87], [1.0, 0.0, 0.0, 0.0], [20f64.ln(), 20f64.ln()], 3.0, [0.8, 0.3, 0.2]);
    let behind = (0..c.height * c.width)
        .filter(|&i| {
            let (o, d) = c.ray(uf_geom::DVec2::new((i % c.width) as f64 + 0.5, (i / c.width) as f64 + 0.5));
            let t = (0.87 - o.z) / d.z;
            let x = o + d * t;
            t < 0.0 && (x.x - 0.19).hypot(x.y + 2.54) < 3.0 * 20.0
        })
        .count();
    assert!(behind > 100, "only {behind} rays meet the plane behind the camera");
    let near = uf_splat::project::NEAR;
    for s in [Settings::reference([0.0; 3]), Settings::default()] {
        let r = render(&g, &c, &s);
        assert!(r.alpha.iter().filter(|&&a| a > 0.5).count() > 100, "the surfel is not drawn");
        for i in 0..r.alpha.len() {
            if r.alpha[i] > 1e-3 {
                let z = r.depth_sum[i] / r.alpha[i];
                assert!(z > 0.99 * near, "pixel {i}: depth {z} at alpha {}", r.alpha[i]);
            }
            assert!(r.median[i] == 0.0 || r.median[i] > 0.99 * near, "pixel {i}: median depth {}", r.median[i]);
        }
    }
}

#[test]
fn ply_with_a_nan_colour_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let mut g = random_scene(3, 4, 1, 1.0);
    g.sh[1][0][2] = f64::NAN;
    let p = d.path().join("g.ply");
    g.write_ply(&p).unwrap();
    let e = Gaussians::read_ply(&p).unwrap_err().to_string();
    assert!(e.contains("g.ply") && e.contains("non-finite"), "{e}");
}

#[test]
fn ply_round_trip_keeps_every_parameter() {
    let d = tempfile::tempdir().unwrap();
    let g = random_scene(7, 2, 3, 1.0);
    let p = d.path().join("g.ply");
    g.write_ply(&p).unwrap();
    let back = Gaussians::read_ply(&p).unwrap();
    assert_eq!(back.len(), 7);
    assert_eq!(back.sh_degree, 3);
    for i in 0..7 {
        for k in 0..3 {
            assert!((back.mean[i][k] - g.mean[i][k]).abs() < 1e-6);
        }
        for k in 0..16 {
            for c in 0..3 {
                assert!((back.sh[i][k][c] - g.sh[i][k][c]).abs() < 1e-6);
            }
        }
        assert!((back.opacity[i] - g.opacity[i]).abs() < 1e-6);
    }
}

#[test]
fn screen_space_gradient_matches_finite_differences() {
    // The densification statistic `mean2d`: dL / d(projected centre, pixels) at fixed depth.
    // Moving the mean by (dx z / fx) along the camera's x axis moves T's third column by
    // (dx z, 0, 0), i.e. the projected centre by dx pixels at depth z (likewise y). SH degree 0,
    // so the colour does not depend on the view direction the move also changes.
    let c = cam(28, 20);
    let rc = RCam::new(&c);
    let s = Settings::reference([0.3, 0.2, 0.1]);
    let mut checked = 0;
    for seed in [21, 22, 23] {
        let g = random_scene(6, seed, 0, 0.6);
        let r = render(&g, &c, &s);
        let wg = weights(&r, seed);
        let grads = backward(&g, &c, &r, &wg);
        let f = |g2: &Gaussians| loss(&render(g2, &c, &s), &wg);
        let h = 1e-5;
        for i in 0..g.len() {
            if !r.visible(i) {
                assert_eq!(grads[i].mean2d, [0.0, 0.0]);
                continue;
            }
            let m = g.mean[i];
            let z = (0..3).map(|k| rc.r_wc[2][k] * m[k]).sum::<f64>() + rc.t_wc[2];
            for (axis, focal) in [(0, c.fx), (1, c.fy)] {
                let moved = |d: f64| {
                    let mut p = g.clone();
                    (0..3).for_each(|k| p.mean[i][k] += rc.r_wc[axis][k] * d * z / focal);
                    f(&p)
                };
                let fd = (moved(h) - moved(-h)) / (2.0 * h);
                let an = grads[i].mean2d[axis];
                assert!(
                    (fd - an).abs() <= 1e-5 * fd.abs().max(an.abs()).max(1e-2),
                    "seed {seed} splat {i} axis {axis}: analytic {an} vs fd {fd}"
                );
                checked += 1;
            }
            assert!(r.radius(i) > 0.0);
        }
    }
    assert!(checked >= 12, "only {checked} visible splats checked");
}

#[test]
fn low_pass_centre_follows_the_2dgs_formula() {
    // 2DGS `compute_aabb`: with T's rows T0, T1, T2 and temp = (1, 1, -1),
    // point_image = (sum(f T0 T2), sum(f T1 T2)), f = temp / sum(T2 T2 temp). Written from the
    // formula, not from the code under test.
    let c = cam(64, 48);
    let rc = RCam::new(&c);
    let g = random_scene(200, 31, 1, 1.0);
    let mut checked = 0;
    for i in 0..g.len() {
        let p = project(&g, i, &rc);
        if !p.projectable {
            continue;
        }
        let t = p.t;
        let temp = [1.0, 1.0, -1.0];
        let dist: f64 = (0..3).map(|k| t[2][k] * t[2][k] * temp[k]).sum();
        let cx: f64 = (0..3).map(|k| temp[k] / dist * t[0][k] * t[2][k]).sum();
        let cy: f64 = (0..3).map(|k| temp[k] / dist * t[1][k] * t[2][k]).sum();
        let scale = cx.abs().max(cy.abs()).max(1.0);
        assert!((p.c2d[0] - cx).abs() < 1e-9 * scale && (p.c2d[1] - cy).abs() < 1e-9 * scale, "splat {i}: {:?} vs ({cx}, {cy})", p.c2d);
        checked += 1;
    }
    assert!(checked > 150);
}

#[test]
fn unclamped_colour_overshoots_and_passes_its_gradient() {
    // Bright splats (colour 0.5 + C0 * 1.5 ~ 0.92 plus the higher bands) over a white
    // background: the composited colour exceeds 1 where they are semi-transparent. 3DGS trains
    // on that unclamped colour; its gradient must match finite differences there too.
    let c = cam(28, 20);
    let g0 = random_scene(5, 21, 3, 0.6);
    let mut g = g0.clone();
    g.sh.iter_mut().for_each(|s| s[0] = [1.5; 3]);
    for precision in [uf_splat::Precision::F64, uf_splat::Precision::F32] {
        let s = Settings { unclamped: true, precision, ..Settings::reference([1.0; 3]) };
        let r = render(&g, &c, &s);
        assert!(r.rgb.iter().any(|&v| v > 1.0 + 1e-3), "{precision:?}: no overshoot to test");
        let clamped = render(&g, &c, &Settings { unclamped: false, ..s.clone() });
        assert!(clamped.rgb.iter().all(|&v| (0.0..=1.0).contains(&v)));
        // L = sum of rgb: every overshooting pixel contributes.
        let n = r.width * r.height;
        let wg = RenderGrad { rgb: vec![1.0; 3 * n], ..Default::default() };
        let grads = backward(&g, &c, &r, &wg);
        let f = |g2: &Gaussians| render(g2, &c, &s).rgb.iter().sum::<f64>();
        // f32 path: central differences of its own f32 forward need a larger step and bound.
        let (h, tol) = if precision == uf_splat::Precision::F64 { (1e-6, 1e-4) } else { (1e-3, 2e-2) };
        for i in 0..g.len() {
            for (name, analytic, set) in [
                (
                    "opacity",
                    grads[i].opacity,
                    Box::new(move |g: &mut Gaussians, d: f64| g.opacity[i] += d) as Box<dyn Fn(&mut Gaussians, f64)>,
                ),
                ("sh dc", grads[i].sh[0][1], Box::new(move |g: &mut Gaussians, d: f64| g.sh[i][0][1] += d)),
            ] {
                let (mut p, mut m) = (g.clone(), g.clone());
                set(&mut p, h);
                set(&mut m, -h);
                let fd = (f(&p) - f(&m)) / (2.0 * h);
                let err = (fd - analytic).abs() / fd.abs().max(analytic.abs()).max(1e-2);
                assert!(err < tol, "{precision:?} {name}[{i}]: analytic {analytic} vs fd {fd}");
            }
        }
        // Clamped, the same sum passes less gradient to the colour: the clipped pixels pass none.
        let gc = backward(&g, &c, &clamped, &wg);
        let total = |gs: &[uf_splat::ParamGrad]| gs.iter().map(|p| p.sh[0][1].abs()).sum::<f64>();
        assert!(total(&gc) < total(&grads), "{precision:?}");
    }
}
