//! The device losses against the CPU's on hand-built maps (lavapipe in CI): values and every
//! gradient within f32 rounding of the f64 reference.

use super::losses::Losses;
use super::SLOT;
use crate::loss::photometric;
use crate::normals::{normal_terms, Maps, NormalWeights, View};
use uf_geom::depth_normals::pixel_rays;
use uf_geom::{Camera, DVec3, Split};
use uf_splat::fast::gpu::resident::MAP_WORDS;

fn device() -> Option<std::sync::Arc<uf_gpu::Gpu>> {
    let g = uf_gpu::open(uf_gpu::Choice::Gpu).ok().flatten();
    if g.is_none() {
        println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
    }
    g
}

fn wave(i: usize, a: f64, b: f64) -> f64 {
    (a * i as f64 + b * (i as f64).sqrt()).sin()
}

/// Rendered maps in the resident layout with the given alpha, depth sum and normal sum (the
/// colour and the rest zero).
fn packed_maps(alpha: &[f64], depth_sum: &[f64], normal_sum: &[f64]) -> Vec<f32> {
    let np = alpha.len();
    let mut maps = vec![0.0f32; MAP_WORDS * np];
    for i in 0..np {
        maps[3 * np + i] = alpha[i] as f32;
        maps[4 * np + i] = depth_sum[i] as f32;
    }
    maps[6 * np..9 * np].iter_mut().zip(normal_sum).for_each(|(m, &v)| *m = v as f32);
    maps
}

/// Largest difference over the largest magnitude of the reference.
fn rel(x: &[f64], y: &[f64]) -> f64 {
    let big = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max) / big
}

#[test]
fn photometric_loss_and_gradient_match_the_cpu() {
    // f32 sums of 3N terms of order 1 (N = 391) against f64: relative ~1e-6 on the value;
    // the gradient per pixel is a few f32 operations on the filtered maps: 1e-5 of the
    // largest entry covers them (measured below).
    let Some(g) = device() else { return };
    let (w, h) = (23usize, 17usize);
    let np = w * h;
    let render: Vec<f64> = (0..3 * np).map(|i| 0.5 + 0.45 * wave(i, 0.37, 1.3)).collect();
    let target: Vec<f32> = (0..3 * np).map(|i| (0.5 + 0.4 * wave(i, 0.11, -0.7)) as f32).collect();
    let lambda = 0.2;
    let (want, gw) = photometric(&render, &target, w, h, lambda);
    let mut maps = vec![0.0f32; MAP_WORDS * np];
    maps[..3 * np].iter_mut().zip(&render).for_each(|(m, &r)| *m = r as f32);
    let losses = Losses::new(&g).unwrap();
    let slots = g.zeros("slots", SLOT).unwrap();
    let (mb, tb) = (g.upload("maps", &maps).unwrap(), g.upload("target", &target).unwrap());
    let dmaps = losses.photometric(&g, (w, h), &mb, &tb, lambda, (&slots, 0)).unwrap();
    let d: Vec<f32> = g.read(&dmaps, MAP_WORDS * np).unwrap();
    let s: Vec<f32> = g.read(&slots, SLOT).unwrap();
    let n3 = 3.0 * np as f64;
    let got = (1.0 - lambda) * s[0] as f64 / n3 + lambda * (1.0 - s[1] as f64 / n3);
    let grad: Vec<f64> = d[..3 * np].iter().map(|&v| v as f64).collect();
    println!("loss {want} vs {got}; gradient relative error {:.1e}", rel(&gw, &grad));
    assert!((want - got).abs() < 1e-6 * want.abs().max(1.0), "loss {want} vs {got}");
    assert!(rel(&gw, &grad) < 1e-5, "gradient relative error {}", rel(&gw, &grad));
    assert!(d[3 * np..].iter().all(|&v| v == 0.0), "only the colour part has a gradient");
}

#[test]
fn normal_consistency_and_its_gradient_match_the_cpu() {
    // The stencil normal of the expected depth in f32 (central differences of depths ~3
    // over neighbouring rays: relative ~1e-6), then a handful of products: 1e-4 of the
    // largest gradient entry and 1e-5 of the value (measured below).
    let Some(g) = device() else { return };
    let (w, h) = (19usize, 14usize);
    let np = w * h;
    let cam = Camera::look_at("c", Split::Train, w, h, 60.0, DVec3::new(0.5, -3.0, 1.2), DVec3::ZERO, DVec3::Z);
    let rays = pixel_rays(&cam);
    // Some pixels below the alpha threshold (no expected depth there).
    let alpha: Vec<f64> = (0..np).map(|i| if i % 13 == 5 { 0.01 } else { 0.6 + 0.3 * wave(i, 0.7, 0.4) }).collect();
    let depth_sum: Vec<f64> = (0..np).map(|i| alpha[i] * (3.0 + 0.3 * wave(i, 0.5, 0.9))).collect();
    let normal_sum: Vec<f64> = (0..3 * np).map(|j| 0.5 * wave(j, 0.37, 0.11) - 0.2).collect();
    let weight = 0.7;
    let m = Maps { normal_sum: &normal_sum, depth_sum: &depth_sum, alpha: &alpha, alpha_weight: &alpha };
    let wt = NormalWeights { consistency: weight, rendered_prior: 0.0, depth_prior: 0.0 };
    let (want, gw) = normal_terms(&m, None, &View { rot: cam.rotation(), rays: &rays, w, h }, wt);
    let maps = packed_maps(&alpha, &depth_sum, &normal_sum);
    let flat: Vec<f32> = rays.iter().flat_map(|r| r.to_array().map(|x| x as f32)).collect();
    let losses = Losses::new(&g).unwrap();
    let slots = g.zeros("slots", SLOT).unwrap();
    let (mb, rb) = (g.upload("maps", &maps).unwrap(), g.upload("rays", &flat).unwrap());
    let dmaps = g.zeros("dmaps", MAP_WORDS * np).unwrap();
    losses.normal_terms(&g, (w, h), &mb, &dmaps, &rb, cam.rotation(), wt, None, (&slots, 0)).unwrap();
    let d: Vec<f64> = g.read::<f32>(&dmaps, MAP_WORDS * np).unwrap().iter().map(|&v| v as f64).collect();
    let got = g.read::<f32>(&slots, SLOT).unwrap()[2] as f64;
    let parts = [
        ("normal_sum", &gw.normal_sum, &d[6 * np..9 * np]),
        ("depth_sum", &gw.depth_sum, &d[4 * np..5 * np]),
        ("alpha", &gw.alpha, &d[3 * np..4 * np]),
    ];
    println!("loss {want} vs {got}");
    assert!((want - got).abs() < 1e-5 * want.abs(), "loss {want} vs {got}");
    for (name, x, y) in parts {
        println!("{name}: gradient relative error {:.1e}", rel(x, y));
        assert!(rel(x, y) < 1e-4, "{name}: gradient relative error {}", rel(x, y));
    }
    assert!(d[..3 * np].iter().all(|&v| v == 0.0), "no colour gradient");
}

#[test]
fn the_deformation_field_on_the_device_matches_the_cpu() {
    // The deformed model, the canonical gradients, the field's gradients and one Adam step
    // against `Deformation::apply` / `backward` and `Adam::update`. Both sides keep the
    // field in f32; the CPU takes the planes' taps in f64 and the device in f32 (2 x 2 W eps
    // per value, W = 48 here, x 6 planes in a product: 1.4e-4 of the largest feature), and
    // the MLP's sums of 64 products run in another order (1e-6). So 2e-4 of each tensor's
    // largest entry, for values and gradients alike.
    use super::deform::DeviceDeform;
    use crate::deformation::{DeformCache, DeformSizes, Deformation};
    use rand::{Rng, SeedableRng};
    use uf_splat::fast::gpu::resident::{pack, DeviceModel, STRIDE};
    use uf_splat::{Gaussians, ParamGrad};
    let Some(g) = device() else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let mut d: Deformation = Deformation::new([-1.0; 3], [1.0, 1.5, 1.0], 5, &DeformSizes::default(), &mut rng);
    for v in d.mlp.w.last_mut().unwrap().iter_mut() {
        *v = rng.gen_range(-0.3..0.3);
    }
    for v in d.planes.data.iter_mut() {
        *v += rng.gen_range(-0.2..0.2);
    }
    let n = 300;
    let mut gs = Gaussians { sh_degree: 3, ..Default::default() };
    for _ in 0..n {
        // Some centres outside the box: clamped, no gradient through the field's input.
        let m = [0, 1, 2].map(|_| rng.gen_range(-1.1..1.6));
        gs.push(m, [1.0, 0.1, -0.2, 0.05], [-2.0, -2.5], 0.3, [0.4, 0.5, 0.6]);
    }
    let frame = 3;
    let mut c = DeformCache::default();
    let want = pack(&d.apply(&gs, frame, &mut c));
    let model = DeviceModel::upload(&g, &gs).unwrap();
    let mut dd = DeviceDeform::new(g.clone(), &d, None).unwrap();
    dd.forward(&model, frame).unwrap();
    let got: Vec<f32> = g.read(&dd.shown().unwrap().buf, n * STRIDE).unwrap();
    let f64s = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<_>>();
    println!("deformed model: relative error {:.1e}", rel(&f64s(&want), &f64s(&got)));
    assert!(rel(&f64s(&want), &f64s(&got)) < 2e-4);
    assert!(want.chunks(STRIDE).zip(gs.mean.iter()).any(|(r, m)| (r[0] as f64 - m[0]).abs() > 1e-3), "the field moves splats");

    let pg: Vec<f32> = (0..n * STRIDE).map(|i| wave(i, 0.31, 0.7) as f32).collect();
    let pb = g.upload("splat grads", &pg).unwrap();
    dd.backward(&model, &pb).unwrap();
    let mut dg: Vec<ParamGrad> = pg
        .chunks(STRIDE)
        .map(|r| {
            let f = |k: usize| r[k] as f64;
            ParamGrad { mean: [f(0), f(1), f(2)], quat: [f(3), f(4), f(5), f(6)], log_scale: [f(7), f(8)], ..Default::default() }
        })
        .collect();
    let mut grad = d.zero_grad();
    d.backward(&gs, &mut dg, &mut c, &mut grad);
    let back: Vec<f32> = g.read(&pb, n * STRIDE).unwrap();
    let mean_cpu: Vec<f64> = dg.iter().flat_map(|p| p.mean).collect();
    let mean_gpu: Vec<f64> = back.chunks(STRIDE).flat_map(|r| [r[0], r[1], r[2]].map(|v| v as f64)).collect();
    println!("canonical centre gradient: relative error {:.1e}", rel(&mean_cpu, &mean_gpu));
    assert!(rel(&mean_cpu, &mean_gpu) < 2e-4);
    assert!(back.chunks(STRIDE).zip(pg.chunks(STRIDE)).all(|(b, p)| b[3..] == p[3..]), "only the centres' gradients change");
    let mut cpu_grads: Vec<Vec<f32>> = vec![grad.planes.clone()];
    cpu_grads.extend(grad.mlp.w.iter().chain(&grad.mlp.b).cloned());
    let gpu_grads = dd.gradients().unwrap();
    assert_eq!(cpu_grads.len(), gpu_grads.len());
    for (j, (a, b)) in cpu_grads.iter().zip(&gpu_grads).enumerate() {
        let e = rel(&f64s(a), &f64s(b));
        println!("field tensor {j}: gradient relative error {e:.1e}");
        assert!(e < 2e-4, "field tensor {j}: gradient relative error {e}");
    }

    // One Adam step at two rates from zero moments; its first moment is (1 - beta1) g, so
    // it checks the gradient's scale as well as the update.
    let (b1, b2, eps) = (0.9, 0.999, 1e-15);
    let step = |lr: f64| uf_field::gpu::AdamStep { lr, beta1: b1, beta2: b2, eps, t: 1, grad_scale: 1.0 };
    dd.adam(step(1e-3), step(2e-3)).unwrap();
    let (after, m, _) = dd.read(&d).unwrap();
    let cfg = uf_field::AdamConfig { beta1: b1, beta2: b2, eps, lr: vec![1e-3, 2e-3], schedule: vec![uf_field::Schedule::Constant; 2] };
    let mut adam = uf_field::Adam::new(cfg);
    let mut host = d.clone();
    let mut tensors: Vec<(&mut [f32], &[f32], usize)> = vec![(host.planes.data.as_mut_slice(), &grad.planes, 0)];
    tensors.extend(host.mlp.tensors(&grad.mlp).into_iter().map(|(p, gr, _)| (p, gr, 1)));
    adam.update(&mut tensors, 1.0);
    let pairs = [(&after.planes.data, &host.planes.data)].into_iter().chain(after.mlp.w.iter().zip(&host.mlp.w));
    for (j, (a, b)) in pairs.enumerate() {
        let e = rel(&f64s(b), &f64s(a));
        assert!(e < 1e-5, "field tensor {j} after Adam: relative error {e}");
    }
    for (j, (a, b)) in m.iter().zip(&adam.m).enumerate() {
        assert!(rel(b, a) < 2e-4, "field tensor {j}: first moment relative error {}", rel(b, a));
    }
}

#[test]
fn depth_l1_and_the_normal_priors_match_the_cpu() {
    // The depth L1: per pixel a few f32 operations on depths ~3 (relative ~1e-6), the value a
    // sum of N terms (1e-6); the normal terms with both priors: as the consistency test
    // above, 1e-4 of the largest gradient entry and 1e-5 of the value.
    use crate::loss::depth_l1_into;
    use crate::normals::Prior;
    let Some(g) = device() else { return };
    let (w, h) = (21usize, 15usize);
    let np = w * h;
    let cam = Camera::look_at("c", Split::Train, w, h, 55.0, DVec3::new(-0.7, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
    let rays = pixel_rays(&cam);
    let alpha: Vec<f64> = (0..np).map(|i| if i % 11 == 3 { 0.02 } else { 0.55 + 0.4 * wave(i, 0.3, 0.8) }).collect();
    let depth_sum: Vec<f64> = (0..np).map(|i| alpha[i] * (3.0 + 0.4 * wave(i, 0.21, 0.5))).collect();
    let normal_sum: Vec<f64> = (0..3 * np).map(|j| 0.6 * wave(j, 0.41, 0.3) - 0.1).collect();
    // Aligned depth with holes (0 = none), its confidence, and its normals.
    let target: Vec<f32> = (0..np).map(|i| if i % 17 == 4 { 0.0 } else { (3.0 + 0.3 * wave(i, 0.13, 0.2)) as f32 }).collect();
    let conf: Vec<f32> = (0..np).map(|i| (0.5 + 0.5 * wave(i, 0.07, 1.1).abs()) as f32).collect();
    let normals = crate::normals::prior_normals(&target, cam.rotation(), &rays, w, h);
    assert!(normals.iter().filter(|n| n.is_some()).count() > np / 2, "most pixels have a prior normal");

    let weight = 0.37;
    let (mut gd, mut ga) = (Vec::new(), Vec::new());
    let want_depth = depth_l1_into(&depth_sum, &alpha, &target, &conf, weight, &mut gd, &mut ga);
    let wt = NormalWeights { consistency: 0.05, rendered_prior: 0.3, depth_prior: 0.2 };
    let m = Maps { normal_sum: &normal_sum, depth_sum: &depth_sum, alpha: &alpha, alpha_weight: &alpha };
    let prior = Prior { normals: &normals, conf: &conf };
    let (want_normal, gn) = normal_terms(&m, Some(prior), &View { rot: cam.rotation(), rays: &rays, w, h }, wt);

    let maps = packed_maps(&alpha, &depth_sum, &normal_sum);
    let flat: Vec<f32> = rays.iter().flat_map(|r| r.to_array().map(|x| x as f32)).collect();
    let pw = super::losses::prior_words(&normals);
    let losses = Losses::new(&g).unwrap();
    let slots = g.zeros("slots", SLOT).unwrap();
    let up = |name: &str, v: &[f32]| g.upload(name, v).unwrap();
    let (mb, rb, tb, cb, pb) = (up("maps", &maps), up("rays", &flat), up("depth", &target), up("conf", &conf), up("prior", &pw));
    let dmaps = g.zeros("dmaps", MAP_WORDS * np).unwrap();
    losses.depth_l1(&g, (w, h), &mb, &dmaps, (&tb, &cb), weight, (&slots, 0)).unwrap();
    let d: Vec<f64> = g.read::<f32>(&dmaps, MAP_WORDS * np).unwrap().iter().map(|&v| v as f64).collect();
    let got_depth = g.read::<f32>(&slots, SLOT).unwrap()[3] as f64;
    println!("depth loss {want_depth} vs {got_depth}");
    assert!((want_depth - got_depth).abs() < 1e-5 * want_depth, "depth loss {want_depth} vs {got_depth}");
    for (name, x, y) in [("depth_sum", &gd, &d[4 * np..5 * np]), ("alpha", &ga, &d[3 * np..4 * np])] {
        println!("depth {name}: gradient relative error {:.1e}", rel(x, y));
        assert!(rel(x, y) < 1e-5, "depth {name}: gradient relative error {}", rel(x, y));
    }

    let dmaps = g.zeros("dmaps", MAP_WORDS * np).unwrap();
    losses.normal_terms(&g, (w, h), &mb, &dmaps, &rb, cam.rotation(), wt, Some((&pb, &cb)), (&slots, 0)).unwrap();
    let d: Vec<f64> = g.read::<f32>(&dmaps, MAP_WORDS * np).unwrap().iter().map(|&v| v as f64).collect();
    let got_normal = g.read::<f32>(&slots, SLOT).unwrap()[2] as f64;
    println!("normal terms {want_normal} vs {got_normal}");
    assert!((want_normal - got_normal).abs() < 1e-5 * want_normal, "normal terms {want_normal} vs {got_normal}");
    let parts = [
        ("normal_sum", &gn.normal_sum, &d[6 * np..9 * np]),
        ("depth_sum", &gn.depth_sum, &d[4 * np..5 * np]),
        ("alpha", &gn.alpha, &d[3 * np..4 * np]),
    ];
    for (name, x, y) in parts {
        println!("normal {name}: gradient relative error {:.1e}", rel(x, y));
        assert!(rel(x, y) < 1e-4, "normal {name}: gradient relative error {}", rel(x, y));
    }
}
