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
    let mut maps = vec![0.0f32; MAP_WORDS * np];
    for i in 0..np {
        maps[3 * np + i] = alpha[i] as f32;
        maps[4 * np + i] = depth_sum[i] as f32;
    }
    maps[6 * np..9 * np].iter_mut().zip(&normal_sum).for_each(|(m, &v)| *m = v as f32);
    let flat: Vec<f32> = rays.iter().flat_map(|r| r.to_array().map(|x| x as f32)).collect();
    let losses = Losses::new(&g).unwrap();
    let slots = g.zeros("slots", SLOT).unwrap();
    let (mb, rb) = (g.upload("maps", &maps).unwrap(), g.upload("rays", &flat).unwrap());
    let dmaps = g.zeros("dmaps", MAP_WORDS * np).unwrap();
    losses.normal_consistency(&g, (w, h), &mb, &dmaps, &rb, cam.rotation(), weight, (&slots, 0)).unwrap();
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
