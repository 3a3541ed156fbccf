//! The f32 rasteriser against the f64 reference and the brute-force renderer: outputs and
//! every parameter gradient within bounds set by f32 rounding, exact tile culling that never
//! drops a touched pixel, and results independent of thread count and instruction set.

mod common;

use common::{brute, cam, random_scene};
use rand::{Rng, SeedableRng};
use std::f64::consts::FRAC_1_SQRT_2;
use uf_geom::{Camera, DVec2, DVec3};
use uf_splat::fast::tiles_touched;
use uf_splat::project::{normalize_quat, project, rotation, RCam, ALPHA_MIN};
use uf_splat::raster::TILE;
use uf_splat::{backward, render, Gaussians, ParamGrad, Render, RenderGrad, Settings, Simd};

/// A scene with the cases the kernels must get right: many overlapping splats (saturating
/// pixels), edge-on and oblique surfels, splats behind the camera, large and off-screen ones.
fn hard_scene(seed: u64, n: usize) -> Gaussians {
    let mut g = random_scene(n, seed, 3, 1.4);
    g.push([0.1, 0.0, 0.4], [FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0, 0.0], [-0.5, -0.6], 1.5, [0.9, 0.1, 0.1]);
    g.push([0.3, -3.9, 1.2], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.1, 0.9, 0.1]);
    g.push([0.0, 1.0, 0.3], [0.9, 0.1, 0.3, 0.0], [0.8, 0.5], 0.5, [0.5, 0.5, 0.1]);
    g.push([30.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0], [-1.0, -1.0], 2.0, [0.5, 0.5, 0.1]);
    g
}

fn weights(r: &Render, seed: u64) -> RenderGrad {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut v = |n: usize| (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect::<Vec<f64>>();
    let n = r.width * r.height;
    RenderGrad { rgb: v(3 * n), alpha: v(n), depth_sum: v(n), median: v(n), normal_sum: v(3 * n), distortion: v(n) }
}

fn maps(r: &Render) -> [(&'static str, &Vec<f64>); 6] {
    [
        ("rgb", &r.rgb),
        ("alpha", &r.alpha),
        ("depth", &r.depth_sum),
        ("median", &r.median),
        ("normal", &r.normal_sum),
        ("distortion", &r.distortion),
    ]
}

#[test]
fn f32_outputs_match_the_f64_reference() {
    // Where both paths take the same per-pixel decisions the difference is rounding: inputs
    // rounded to f32 (relative 6e-8), amplified by the ray-splat solve, the exp polynomial
    // (2e-7) and ~100 compositing steps: a few 1e-7 on values of order 1 (measured: <= 5e-7;
    // depth ~ 4 is scaled by 5; distortion W S2 - S1^2 is a difference of terms of order 1,
    // so its error is absolute), so 1e-5 leaves a margin of 20.
    // Where a contribution sits within rounding of the alpha >= 1/255 or the transmittance
    // cut, the two may decide differently; the pixel then moves by about one contribution,
    // alpha T f <= 2/255 f. Such pixels must be rare (< 0.2 %; none in these scenes today).
    let bg = [0.2, 0.4, 0.9];
    for seed in 0..3 {
        let g = hard_scene(seed, 400);
        let c = cam(97, 61);
        let a = render(&g, &c, &Settings::reference(bg));
        let b = render(&g, &c, &Settings::new(bg));
        for ((name, x), (_, y)) in maps(&a).into_iter().zip(maps(&b)) {
            let scale = if matches!(name, "depth" | "median") { 5.0 } else { 1.0 };
            let diffs: Vec<f64> = x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs() / scale).collect();
            let off = diffs.iter().filter(|&&d| d > 1e-5).count();
            let worst = diffs.iter().cloned().fold(0.0, f64::max);
            assert!(
                (off as f64) < 2e-3 * diffs.len() as f64,
                "seed {seed} {name}: {off} of {} values differ by > 1e-5 x {scale}",
                diffs.len()
            );
            let bound = if name == "median" { 1.0 } else { 0.05 };
            assert!(worst < bound, "seed {seed} {name}: worst difference {worst} x {scale}");
        }
        assert!(b.alpha.iter().filter(|&&v| v > 0.9).count() > b.alpha.len() / 4, "scene too sparse to test saturation");
    }
}

#[test]
fn f32_matches_the_brute_force_renderer() {
    // Independent of both implementations; same bounds as against the f64 reference.
    let bg = [0.1, 0.1, 0.1];
    let g = hard_scene(7, 150);
    let c = cam(70, 45);
    let r = render(&g, &c, &Settings::new(bg));
    let b = brute(&g, &c, bg);
    for (name, x, y) in [("rgb", &r.rgb, &b.rgb), ("alpha", &r.alpha, &b.alpha), ("normal", &r.normal_sum, &b.normal_sum)] {
        let off = x.iter().zip(y).filter(|(p, q)| (*p - *q).abs() > 1e-4).count();
        assert!((off as f64) < 5e-3 * x.len() as f64, "{name}: {off} of {} values differ", x.len());
    }
}

/// Parameter gradients flattened per group (mean, quat, scale, opacity, sh).
fn groups(gr: &[ParamGrad]) -> [(&'static str, Vec<f64>); 7] {
    [
        ("mean2d", gr.iter().flat_map(|p| p.mean2d).collect()),
        ("mean2d_abs", gr.iter().flat_map(|p| p.mean2d_abs).collect()),
        ("mean", gr.iter().flat_map(|p| p.mean).collect()),
        ("quat", gr.iter().flat_map(|p| p.quat).collect()),
        ("scale", gr.iter().flat_map(|p| p.log_scale).collect()),
        ("opacity", gr.iter().map(|p| p.opacity).collect()),
        ("sh", gr.iter().flat_map(|p| p.sh.into_iter().flatten()).collect()),
    ]
}

#[test]
fn f32_gradients_match_the_f64_reference() {
    // Per parameter group, |g32 - g64| / |g64| over all splats. Rounding alone gives ~1e-6
    // (f32 per-pixel terms, up to 256 summed per tile, per-tile sums added in f64; measured
    // 2e-7 to 2e-6); a threshold decision taken differently (see the forward test) would add
    // one pixel's contribution out of thousands. Bounds: 1e-4 per group, and 1e-3 for each
    // splat whose mean gradient is above 1 % of the largest.
    for seed in 0..3 {
        let g = hard_scene(10 + seed, 300);
        let c = cam(80, 56);
        let a = render(&g, &c, &Settings::reference([0.3, 0.2, 0.1]));
        let b = render(&g, &c, &Settings { absgrad: true, ..Settings::new([0.3, 0.2, 0.1]) });
        let wg = weights(&a, seed);
        let (ga, gb) = (backward(&g, &c, &a, &wg), backward(&g, &c, &b, &wg));
        // Without the AbsGS sums (the kernel variant training uses by default) every other
        // gradient is the same to the bit, and mean2d_abs is zero.
        let plain = backward(&g, &c, &render(&g, &c, &Settings::new([0.3, 0.2, 0.1])), &wg);
        for (p, q) in gb.iter().zip(&plain) {
            assert_eq!(q.mean2d_abs, [0.0; 2]);
            assert_eq!(ParamGrad { mean2d_abs: [0.0; 2], ..*p }, *q);
        }
        for ((name, x), (_, y)) in groups(&ga).into_iter().zip(groups(&gb)) {
            let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            let err = x.iter().zip(&y).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt();
            assert!(norm > 0.0 && err < 1e-4 * norm, "seed {seed} {name}: relative error {}", err / norm);
        }
        let mean = |p: &ParamGrad| p.mean.iter().map(|v| v * v).sum::<f64>().sqrt();
        let top = ga.iter().map(mean).fold(0.0, f64::max);
        let mut checked = 0;
        for (p, q) in ga.iter().zip(&gb) {
            if mean(p) > 1e-2 * top {
                let d = (0..3).map(|k| (p.mean[k] - q.mean[k]).powi(2)).sum::<f64>().sqrt();
                assert!(d < 1e-3 * mean(p), "seed {seed}: splat mean gradient {:?} vs {:?}", p.mean, q.mean);
                checked += 1;
            }
        }
        assert!(checked > 50, "only {checked} splats checked");
    }
}

#[test]
fn the_absolute_centre_gradient_bounds_the_centre_gradient_and_equals_it_on_one_pixel() {
    // mean2d sums the pixels' parts of the centre gradient, mean2d_abs their absolute values:
    // |mean2d| <= mean2d_abs per axis (equal when all parts share a sign, as on a one-pixel
    // image), and a splat over detail has mean2d_abs far above |mean2d|.
    let g = hard_scene(21, 300);
    for (c, one) in [(cam(80, 56), false), (cam(1, 1), true)] {
        let r = render(&g, &c, &Settings::reference([0.3, 0.2, 0.1]));
        let gr = backward(&g, &c, &r, &weights(&r, 3));
        let (mut cancelled, mut seen) = (0, 0);
        for p in &gr {
            for k in 0..2 {
                let (m, a) = (p.mean2d[k].abs(), p.mean2d_abs[k]);
                seen += usize::from(a > 0.0);
                assert!(m <= a * (1.0 + 1e-9) + 1e-15, "|{m}| > {a}");
                if one {
                    assert!((m - a).abs() <= 1e-9 * a + 1e-15, "one pixel: {m} vs {a}");
                } else if a > 2.0 * m {
                    cancelled += 1;
                }
            }
        }
        assert!(seen > 5, "only {seen} splats with a centre gradient");
        assert!(one || cancelled > 10, "only {cancelled} splats with cancelling pixel gradients");
    }
}

/// alpha of splat i at pixel (px, py) from the world-space ray (as `common::brute`).
fn brute_alpha(g: &Gaussians, c: &Camera, rc: &RCam, i: usize, px: usize, py: usize) -> f64 {
    let p = project(g, i, rc);
    if !p.projectable {
        return 0.0;
    }
    let (o, d) = c.ray(DVec2::new(px as f64 + 0.5, py as f64 + 0.5));
    let r = rotation(normalize_quat(g.quat[i]).0);
    let col = |k: usize| DVec3::new(r[0][k], r[1][k], r[2][k]);
    let mu = DVec3::from_array(g.mean[i]);
    let denom = col(2).dot(d);
    let ahead = |x: DVec3| c.to_camera(x).z > uf_splat::project::NEAR;
    let rho3d = if denom.abs() > 1e-14 && ahead(o + d * (col(2).dot(mu - o) / denom)) {
        let x = o + d * (col(2).dot(mu - o) / denom);
        let (u, v) = ((x - mu).dot(col(0)) / g.log_scale[i][0].exp(), (x - mu).dot(col(1)) / g.log_scale[i][1].exp());
        u * u + v * v
    } else {
        f64::INFINITY
    };
    let (dx, dy) = (px as f64 + 0.5 - p.c2d[0], py as f64 + 0.5 - p.c2d[1]);
    let rho = rho3d.min(2.0 * (dx * dx + dy * dy));
    (p.alpha0 * (-0.5 * rho).exp()).min(0.99)
}

#[test]
fn exact_tile_culling_never_drops_a_touched_pixel() {
    let (w, h) = (90, 70);
    let c = cam(w, h);
    let rc = RCam::new(&c);
    let tw = w.div_ceil(TILE);
    let mut g = hard_scene(3, 120);
    // Long thin and steeply oblique surfels, where a box is loose and the conic is not an
    // axis-aligned shape.
    g.push([0.0, 0.0, 0.3], [0.92, 0.0, 0.0, 0.38], [0.2, -3.0], 2.0, [0.5; 3]);
    g.push([-0.4, 0.5, 0.5], [0.6, 0.6, 0.2, 0.1], [-0.3, -2.5], 2.0, [0.5; 3]);
    let (mut touched_tiles, mut box_tiles) = (0, 0);
    for i in 0..g.len() {
        let p = project(&g, i, &rc);
        let mut kept = Vec::new();
        tiles_touched(&p, w, h, &mut kept);
        if p.visible {
            let [x0, x1, y0, y1] = p.bbox;
            box_tiles += ((x1 - 1) / TILE - x0 / TILE + 1) * ((y1 - 1) / TILE - y0 / TILE + 1);
        }
        touched_tiles += kept.len();
        for py in 0..h {
            for px in 0..w {
                if brute_alpha(&g, &c, &rc, i, px, py) >= ALPHA_MIN {
                    let tile = (py / TILE * tw + px / TILE) as u32;
                    assert!(kept.contains(&tile), "splat {i} touches pixel ({px}, {py}) but its tile {tile} was culled");
                }
            }
        }
    }
    assert!(touched_tiles < box_tiles, "exact culling kept {touched_tiles} of {box_tiles} box tiles");
}

fn run(g: &Gaussians, c: &Camera, s: &Settings, threads: usize) -> (Render, Vec<ParamGrad>) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let r = render(g, c, s);
        let gr = backward(g, c, &r, &weights(&r, 5));
        (r, gr)
    })
}

#[test]
fn same_results_for_any_thread_count_and_instruction_set() {
    let g = hard_scene(4, 500);
    let c = cam(100, 70);
    for absgrad in [false, true] {
        let (r1, g1) = run(&g, &c, &Settings { absgrad, ..Settings::new([0.1; 3]) }, 1);
        for (threads, simd) in [(2, None), (3, None), (2, Some(Simd::Avx2)), (1, Some(Simd::Baseline))] {
            let s = Settings { simd, absgrad, ..Settings::new([0.1; 3]) };
            let (r2, g2) = run(&g, &c, &s, threads);
            for ((name, x), (_, y)) in maps(&r1).into_iter().zip(maps(&r2)) {
                assert!(x == y, "{name} differs with {threads} threads, {simd:?}");
            }
            assert!(g1 == g2, "gradients differ with {threads} threads, {simd:?}, absgrad {absgrad}");
        }
    }
}

#[test]
fn gpu_kernels_match_the_cpu_f32_path() {
    // The same f32 arithmetic per pixel on both sides, so the bounds are the f32-vs-f64 ones:
    // outputs to 1e-5 except at rare threshold decisions taken on the other side of rounding
    // (the GPU may contract a * b + c into one FMA, and its division rounds to 2.5 ulp), and
    // every gradient group to 1e-4 relative (the per-tile sums run in another order: a tree
    // over the tile's 256 pixels, where the CPU sums lanes across rows first).
    let Some(gpu) = uf_gpu::open(uf_gpu::Choice::Gpu).ok().flatten() else {
        println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
        return;
    };
    println!("adapter: {}", gpu.name);
    // Both reductions of the backward: one tree of all 20 terms, and two of 10 (devices with
    // only WebGPU's 16 KiB of workgroup memory).
    let whole = std::sync::Arc::new(uf_splat::fast::gpu::Raster::with_reduction(gpu.clone(), true).unwrap());
    let halves = std::sync::Arc::new(uf_splat::fast::gpu::Raster::with_reduction(gpu, false).unwrap());
    let bg = [0.2, 0.4, 0.9];
    for (seed, absgrad, raster) in [(0, false, &whole), (1, true, &halves)] {
        let g = hard_scene(30 + seed, 400);
        let c = cam(97, 61);
        let cpu = Settings { absgrad, ..Settings::new(bg) };
        let on_gpu = Settings { gpu: Some(raster.clone()), ..cpu.clone() };
        let (a, b) = (render(&g, &c, &cpu), render(&g, &c, &on_gpu));
        assert!(b.on_gpu() && !a.on_gpu());
        for ((name, x), (_, y)) in maps(&a).into_iter().zip(maps(&b)) {
            let scale = if matches!(name, "depth" | "median") { 5.0 } else { 1.0 };
            let off = x.iter().zip(y).filter(|(p, q)| (*p - *q).abs() / scale > 1e-5).count();
            assert!((off as f64) < 2e-3 * x.len() as f64, "seed {seed} {name}: {off} of {} values differ by > 1e-5", x.len());
        }
        let wg = weights(&a, seed);
        let (ga, gb) = (backward(&g, &c, &a, &wg), backward(&g, &c, &b, &wg));
        for ((name, x), (_, y)) in groups(&ga).into_iter().zip(groups(&gb)) {
            if name == "mean2d_abs" && !absgrad {
                assert!(y.iter().all(|&v| v == 0.0));
                continue;
            }
            let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            let err = x.iter().zip(&y).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt();
            assert!(norm > 0.0 && err < 1e-4 * norm, "seed {seed} {name}: relative error {}", err / norm);
            println!("seed {seed} {name}: relative error {:.1e}", err / norm);
        }
    }
    assert_eq!(uf_splat::fast::gpu::FAILURES.load(std::sync::atomic::Ordering::Relaxed), 0, "a GPU pass fell back to the CPU");
}

#[test]
fn resident_view_forward_and_backward_match_the_cpu() {
    // The device projects in f32 what the CPU projects in f64, so the records differ by f32
    // rounding of the homography (relative ~1e-6 of each row; its centre-shifted form keeps
    // whole pixel coordinates out of the products), and a tile test or an alpha threshold
    // can fall the other way only for a pixel within rounding of its threshold. The tile
    // lists must agree except for such pairs (bounded at 0.5 %), the maps as in
    // `gpu_kernels_match_the_cpu_f32_path` (to 1e-4), and the backward's parameter gradients
    // and densification statistic (plain and AbsGS) within 1e-4 relative per group: f32
    // sums over a splat's pairs against the CPU's f64 ones, on f32 projections (measured
    // 1e-6 - 5e-5). Views counted and screen radii as the CPU's.
    use uf_splat::fast::gpu::resident::{DeviceModel, Resident, MAP_WORDS, STRIDE};
    let Some(gpu) = uf_gpu::open(uf_gpu::Choice::Gpu).ok().flatten() else {
        println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
        return;
    };
    println!("adapter: {}", gpu.name);
    let raster = std::sync::Arc::new(uf_splat::fast::gpu::Raster::new(gpu.clone()).unwrap());
    let res = Resident::new(raster.clone()).unwrap();
    let bg = [0.2, 0.4, 0.9];
    for (seed, w, h, absgrad) in [(40u64, 97usize, 61usize, false), (41, 160, 33, true)] {
        let g = hard_scene(seed, 500);
        let c = cam(w, h);
        let rc = RCam::new(&c);
        let proj: Vec<_> = (0..g.len()).map(|i| project(&g, i, &rc)).collect();
        let model = DeviceModel::upload(&gpu, &g).unwrap();
        let v = res.view(&model, &c, absgrad).unwrap();
        // Tile lists: the CPU's, sorted by (f32 depth, index) as `cull::bin` sorts them.
        let tiles = w.div_ceil(TILE) * h.div_ceil(TILE);
        let mut want: Vec<Vec<u32>> = vec![Vec::new(); tiles];
        let mut touched = Vec::new();
        for (i, p) in proj.iter().enumerate() {
            touched.clear();
            tiles_touched(p, w, h, &mut touched);
            touched.iter().for_each(|&t| want[t as usize].push(i as u32));
        }
        want.iter_mut().for_each(|l| l.sort_by_key(|&i| ((proj[i as usize].depth as f32).to_bits(), i)));
        let pairs: Vec<u32> = gpu.read(&v.pair_splats, v.pairs).unwrap();
        let rec: Vec<f32> = gpu.read(&v.rec, g.len() * 24).unwrap();
        let ranges: Vec<u32> = gpu.read(&v.ranges, 2 * tiles).unwrap();
        let total: usize = want.iter().map(|l| l.len()).sum();
        let mut differ = 0;
        for (t, l) in want.iter().enumerate() {
            let got = &pairs[ranges[2 * t] as usize..ranges[2 * t + 1] as usize];
            if got != l.as_slice() {
                differ += got.len().abs_diff(l.len()).max(1);
            }
        }
        println!("seed {seed}: {} pairs on the device, {total} on the CPU, {differ} in tiles whose lists differ", v.pairs);
        assert!(total > 1000 && (differ as f64) <= 5e-3 * total as f64, "seed {seed}: {differ} of {total} pairs differ");
        // Records of the visible splats.
        let mut worst = [0.0f64; 4];
        for (i, p) in proj.iter().enumerate().filter(|(_, p)| p.visible) {
            let r = &rec[i * 24..i * 24 + 24];
            let (cx, cy) = (p.c2d[0], p.c2d[1]);
            let rows = [
                [p.t[0][0] - cx * p.t[2][0], p.t[0][1] - cx * p.t[2][1], p.t[0][2] - cx * p.t[2][2]],
                [p.t[1][0] - cy * p.t[2][0], p.t[1][1] - cy * p.t[2][1], p.t[1][2] - cy * p.t[2][2]],
                p.t[2],
            ];
            for (k, row) in rows.iter().enumerate() {
                let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
                let err = (0..3).map(|j| (r[3 * k + j] as f64 - row[j]).powi(2)).sum::<f64>().sqrt();
                worst[0] = worst[0].max(err / norm);
            }
            worst[1] = worst[1].max((r[9] as f64 - cx).abs().max((r[10] as f64 - cy).abs()));
            worst[2] = worst[2].max((r[11] as f64 - p.alpha0).abs());
            let colour_err = (0..3).map(|k| (r[12 + k] as f64 - p.color[k]).abs()).fold(0.0, f64::max);
            let normal_err = (0..3).map(|k| (r[15 + k] as f64 - p.normal[k]).abs()).fold(0.0, f64::max);
            worst[3] = worst[3].max(colour_err.max(normal_err));
        }
        println!(
            "seed {seed}: record errors: rows {:.1e} (relative), centre {:.1e} px, alpha {:.1e}, colour/normal {:.1e}",
            worst[0], worst[1], worst[2], worst[3]
        );
        assert!(worst[0] < 1e-4 && worst[1] < 1e-3 && worst[2] < 1e-6 && worst[3] < 1e-5, "seed {seed}: {worst:?}");
        // The forward over the resident view against the CPU's render.
        let dr = res.forward(&v, bg, absgrad, false).unwrap();
        let a = render(&g, &c, &Settings { gpu: None, absgrad, ..Settings::new(bg) });
        let np = w * h;
        let words: Vec<f32> = gpu.read(&dr.maps, MAP_WORDS * np).unwrap();
        let dev: Vec<f64> = words.iter().map(|&x| x as f64).collect();
        let parts = [("rgb", 0, 3), ("alpha", 3, 1), ("depth", 4, 1), ("median", 5, 1), ("normal", 6, 3), ("distortion", 9, 1)];
        for ((name, x), (_, at, k)) in maps(&a).into_iter().zip(parts) {
            let y = &dev[at * np..(at + k) * np];
            let scale = if matches!(name, "depth" | "median") { 5.0 } else { 1.0 };
            let big = x.iter().zip(y).map(|(p, q)| (p - q).abs() / scale).fold(0.0, f64::max);
            let off = x.iter().zip(y).filter(|(p, q)| (*p - *q).abs() / scale > 1e-4).count();
            println!("seed {seed} {name}: largest difference {big:.1e}, {off} values beyond 1e-4");
            assert!((off as f64) < 2e-3 * x.len() as f64, "seed {seed} {name}: {off} of {} values differ by > 1e-4", x.len());
        }
        // The backward from random map gradients against the CPU's, per parameter group, and
        // the density statistics of the view.
        let wg = weights(&a, seed);
        let mut dm = Vec::with_capacity(MAP_WORDS * np);
        for m in [&wg.rgb, &wg.alpha, &wg.depth_sum, &wg.median, &wg.normal_sum, &wg.distortion] {
            dm.extend(m.iter().map(|&x| x as f32));
        }
        let dmaps = gpu.upload("dmaps", &dm).unwrap();
        let pgrad = gpu.zeros("pgrad", g.len() * STRIDE).unwrap();
        let stats = gpu.zeros("stats", 3 * g.len()).unwrap();
        res.backward(&model, &v, &dr, &dmaps, &pgrad, &stats).unwrap();
        let pg: Vec<f32> = gpu.read(&pgrad, g.len() * STRIDE).unwrap();
        let st: Vec<f32> = gpu.read(&stats, 3 * g.len()).unwrap();
        let ga = backward(&g, &c, &a, &wg);
        let cols: [(&str, std::ops::Range<usize>); 5] =
            [("mean", 0..3), ("quat", 3..7), ("log_scale", 7..9), ("opacity", 9..10), ("sh", 10..58)];
        for (name, cr) in cols {
            let x: Vec<f64> = ga
                .iter()
                .flat_map(|p| {
                    let row: Vec<f64> =
                        p.mean.iter().chain(&p.quat).chain(&p.log_scale).chain([&p.opacity]).chain(p.sh.as_flattened()).copied().collect();
                    row[cr.clone()].to_vec()
                })
                .collect();
            let y: Vec<f64> = pg.chunks_exact(STRIDE).flat_map(|r| r[cr.clone()].iter().map(|&v| v as f64)).collect();
            let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            let err = x.iter().zip(&y).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt();
            println!("seed {seed} {name}: relative error {:.1e}", err / norm);
            assert!(norm > 0.0 && err < 1e-4 * norm, "seed {seed} {name}: relative error {}", err / norm);
        }
        let (sx, sy) = (0.5 * w as f64, 0.5 * h as f64);
        let want: Vec<f64> = ga
            .iter()
            .zip(&proj)
            .map(|(p, pr)| {
                let m = if absgrad { p.mean2d_abs } else { p.mean2d };
                if pr.visible {
                    (m[0] * sx).hypot(m[1] * sy)
                } else {
                    0.0
                }
            })
            .collect();
        let got: Vec<f64> = st.chunks_exact(3).map(|s| s[0] as f64).collect();
        let norm = want.iter().map(|v| v * v).sum::<f64>().sqrt();
        let err = want.iter().zip(&got).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt();
        println!("seed {seed} densification statistic (absgrad {absgrad}): relative error {:.1e}", err / norm);
        assert!(norm > 0.0 && err < 1e-4 * norm, "seed {seed}: statistic relative error {}", err / norm);
        for (i, (s, pr)) in st.chunks_exact(3).zip(&proj).enumerate() {
            assert_eq!(s[1], pr.visible as u8 as f32, "splat {i}: views");
            // The screen radius of a splat the view does not see is not recorded.
            let want = if pr.visible { pr.radius } else { 0.0 };
            assert!((s[2] as f64 - want).abs() <= 1e-4 * want.max(1.0), "splat {i}: radius {} vs {want}", s[2]);
        }
    }
}
