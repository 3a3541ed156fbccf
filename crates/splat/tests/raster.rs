//! The rasteriser against an independent brute-force renderer (ray-plane intersection in world
//! space, global depth order, no tiles, no bounding boxes), finite differences for every
//! parameter and output channel, and degenerate splats.

use rand::{Rng, SeedableRng};
use uf_geom::{Camera, DVec2, DVec3, Split};
use uf_splat::project::{normalize_quat, project, rotation, RCam, ALPHA_MIN};
use uf_splat::{backward, render, Gaussians, Render, RenderGrad, Settings};

fn cam(w: usize, h: usize) -> Camera {
    Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.3, -4.0, 1.2), DVec3::new(0.0, 0.0, 0.3), DVec3::Z)
}

fn random_scene(n: usize, seed: u64, degree: usize, spread: f64) -> Gaussians {
    let mut r = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut g = Gaussians { sh_degree: degree, ..Default::default() };
    for _ in 0..n {
        g.push(
            [r.gen_range(-spread..spread), r.gen_range(-spread..spread), r.gen_range(-spread..spread) + 0.3],
            [r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0)],
            [r.gen_range(-2.0..-0.5), r.gen_range(-2.0..-0.5)],
            r.gen_range(-1.0..2.0),
            [r.gen(), r.gen(), r.gen()],
        );
        let last = g.sh.len() - 1;
        for k in 1..16 {
            for c in 0..3 {
                g.sh[last][k][c] = if k < (degree + 1) * (degree + 1) { r.gen_range(-0.3..0.3) } else { 0.0 };
            }
        }
    }
    g
}

/// Independent per-pixel renderer: world-space ray / splat-plane intersection.
/// The output maps of the brute-force renderer.
struct Maps {
    rgb: Vec<f64>,
    alpha: Vec<f64>,
    depth_sum: Vec<f64>,
    median: Vec<f64>,
    normal_sum: Vec<f64>,
    distortion: Vec<f64>,
}

fn brute(g: &Gaussians, c: &Camera, bg: [f64; 3]) -> Maps {
    let rc = RCam::new(c);
    let (w, h) = (c.width, c.height);
    let proj: Vec<_> = (0..g.len()).map(|i| project(g, i, &rc)).collect();
    let mut order: Vec<usize> = (0..g.len()).filter(|&i| proj[i].projectable && proj[i].alpha0 >= ALPHA_MIN).collect();
    order.sort_by(|&a, &b| proj[a].depth.total_cmp(&proj[b].depth).then(a.cmp(&b)));
    let mut out = Maps { rgb: vec![0.0; 3 * w * h], alpha: vec![0.0; w * h], depth_sum: vec![0.0; w * h], median: vec![0.0; w * h], normal_sum: vec![0.0; 3 * w * h], distortion: vec![0.0; w * h] };
    for py in 0..h {
        for px in 0..w {
            let i = py * w + px;
            let (o, d) = c.ray(DVec2::new(px as f64 + 0.5, py as f64 + 0.5));
            let (mut t, mut acc, mut s1, mut s2) = (1.0, [0.0; 8], 0.0, 0.0);
            for &s in &order {
                let p = &proj[s];
                let (q, _) = normalize_quat(g.quat[s]);
                let r = rotation(q);
                let col = |k: usize| DVec3::new(r[0][k], r[1][k], r[2][k]);
                let mu = DVec3::from_array(g.mean[s]);
                let n = col(2);
                let su = g.log_scale[s][0].exp();
                let sv = g.log_scale[s][1].exp();
                let denom = n.dot(d);
                let (rho3d, zhit) = if denom.abs() > 1e-14 {
                    let tt = n.dot(mu - o) / denom;
                    let x = o + d * tt;
                    let (u, v) = ((x - mu).dot(col(0)) / su, (x - mu).dot(col(1)) / sv);
                    (u * u + v * v, tt)
                } else {
                    (f64::INFINITY, 0.0)
                };
                let (dx, dy) = (px as f64 + 0.5 - p.c2d[0], py as f64 + 0.5 - p.c2d[1]);
                let rho2d = 2.0 * (dx * dx + dy * dy);
                let (rho, z) = if rho3d <= rho2d { (rho3d, zhit) } else { (rho2d, p.depth) };
                let a = (p.alpha0 * (-0.5 * rho).exp()).min(0.99);
                if a < ALPHA_MIN {
                    continue;
                }
                if t * (1.0 - a) < 1e-4 {
                    break;
                }
                let wgt = a * t;
                let m = 100.0 / 99.8 * (1.0 - 0.2 / z);
                let f = [p.color[0], p.color[1], p.color[2], 1.0, z, p.normal[0], p.normal[1], p.normal[2]];
                for k in 0..8 {
                    acc[k] += wgt * f[k];
                }
                s1 += wgt * m;
                s2 += wgt * m * m;
                if t > 0.5 {
                    out.median[i] = z;
                }
                t *= 1.0 - a;
            }
            for k in 0..3 {
                out.rgb[3 * i + k] = (acc[k] + t * bg[k]).clamp(0.0, 1.0);
                out.normal_sum[3 * i + k] = acc[5 + k];
            }
            out.alpha[i] = acc[3];
            out.depth_sum[i] = acc[4];
            out.distortion[i] = acc[3] * s2 - s1 * s1;
        }
    }
    out
}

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
        g.push([0.1, 0.0, 0.4], [0.7071, 0.7071, 0.0, 0.0], [-0.5, -0.6], 1.5, [0.9, 0.1, 0.1]);
        // Behind the near plane and behind the camera.
        g.push([0.3, -3.9, 1.2], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.1, 0.9, 0.1]);
        g.push([0.3, -6.0, 1.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0], 2.0, [0.1, 0.9, 0.1]);
        // Large, covering many tiles; and far off-screen.
        g.push([0.0, 1.0, 0.3], [0.9, 0.1, 0.3, 0.0], [0.8, 0.5], 0.5, [0.5, 0.5, 0.1]);
        g.push([30.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.5, 0.5, 0.1]);
        let c = cam(70, 45);
        let s = Settings { background: bg };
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
    d(&r.rgb, &wg.rgb) + d(&r.alpha, &wg.alpha) + d(&r.depth_sum, &wg.depth_sum) + d(&r.median, &wg.median) + d(&r.normal_sum, &wg.normal_sum) + d(&r.distortion, &wg.distortion)
}

#[test]
fn gradients_match_finite_differences_for_every_parameter() {
    let c = cam(28, 20);
    let s = Settings { background: [0.3, 0.2, 0.1] };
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
    let s = Settings { background: [0.0; 3] };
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
    g.push([0.2, 0.1, 0.3], [1.0, 0.2, 0.0, 0.0], [-1.0, -1.0], -1000.0, [0.5; 3]); // opacity 0
    g.push([-0.2, 0.1, 0.3], [1.0, 0.0, 0.2, 0.0], [-1.0, -1.0], 1000.0, [0.5; 3]); // opacity 1
    let r = render(&g, &c, &Settings::default());
    for v in r.rgb.iter().chain(&r.alpha).chain(&r.depth_sum).chain(&r.median).chain(&r.normal_sum).chain(&r.distortion) {
        assert!(v.is_finite());
    }
    let grads = backward(&g, &c, &r, &weights(&r, 1));
    for gr in &grads {
        let vals = gr.mean.iter().chain(&gr.quat).chain(&gr.log_scale).chain(std::iter::once(&gr.opacity)).chain(gr.sh.iter().flatten());
        for v in vals {
            assert!(v.is_finite(), "{gr:?}");
        }
    }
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
    let s = Settings { background: [0.3, 0.2, 0.1] };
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
                assert!((fd - an).abs() <= 1e-5 * fd.abs().max(an.abs()).max(1e-2), "seed {seed} splat {i} axis {axis}: analytic {an} vs fd {fd}");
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
