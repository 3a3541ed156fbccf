//! Stage 1's regulariser on a GPU (`FieldKernels::reg_l2` / `reg_tv`, used by
//! `uf_align::device`) against `DepthField::regularise` on the CPU, on whatever adapter is
//! present (lavapipe in CI); skipped, saying so, without one.
//!
//! Tolerances. Each gradient element is one or two products of f32 values and the weight, so
//! it differs from the CPU's (f64 arithmetic rounded to f32) by a few f32 roundings: 4 eps
//! relative to the largest gradient term. The loss is a sum of n terms, in f32 on the device
//! (a 64-term tree per workgroup, then one addition per workgroup in device order): its error
//! is at most (6 + n / 64 + 2) eps of the sum of the (non-negative) terms.

use rand::{Rng, SeedableRng};
use std::sync::Arc;
use uf_align::model::DepthField;
use uf_align::AlignConfig;
use uf_field::gpu::{DeviceGrid, DeviceZGrid, FieldKernels};

#[test]
fn device_regulariser_agrees_with_the_cpu() {
    let gpu = match uf_gpu::open(uf_gpu::Choice::Gpu) {
        Ok(Some(g)) => g,
        _ => {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            return;
        }
    };
    println!("adapter: {}", gpu.name);
    let k = Arc::new(FieldKernels::new(gpu.clone()).unwrap());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    // Several workgroups' worth of grid values and a depth grid whose length is not a multiple of 64.
    let cfg = AlignConfig { depth_bins: 37, grid_levels: vec![0.3, 0.6], grid_channels: 3, hidden: vec![8], ..Default::default() };
    let mut f = DepthField::new(&cfg, 40, 30, 2, &mut rng);
    for v in f.grid.data.iter_mut().chain(f.zgrid.data.iter_mut()) {
        *v = rng.gen_range(-1.0..1.0);
    }
    let (w_l2, w_tv) = (0.7, 1.9);
    let mut g = f.zero_grad();
    let cpu = f.regularise(w_l2, w_tv, &mut g);
    // The two terms apart, for the per-slot comparison.
    let cpu_l2 = f.regularise(w_l2, 0.0, &mut f.zero_grad());
    let cpu_tv = cpu - cpu_l2;

    let grid = DeviceGrid::new(k.clone(), &f.grid).unwrap();
    let zgrid = DeviceZGrid::new(k.clone(), &f.zgrid).unwrap();
    let reg = k.loss_slots(2).unwrap();
    k.reg_l2(&grid.data, w_l2, &reg, 0).unwrap();
    k.reg_tv(&zgrid.data, f.zgrid.n, f.zgrid.c, w_tv, &reg, 1).unwrap();
    let dev = reg.values(&k).unwrap();
    let eps = f32::EPSILON as f64;
    for (name, d, c, n) in [("l2", dev[0] as f64, cpu_l2, f.grid.data.len()), ("tv", dev[1] as f64, cpu_tv, f.zgrid.data.len())] {
        let tol = (8.0 + n as f64 / 64.0) * eps * c.abs();
        assert!((d - c).abs() <= tol, "{name}: device {d} cpu {c} (n {n}, tolerance {tol:e})");
    }
    for (name, dv, cv) in [
        ("grid", gpu.read::<f32>(&grid.data.grad, f.grid.data.len()).unwrap(), &g.grid),
        ("depth grid", gpu.read::<f32>(&zgrid.data.grad, f.zgrid.data.len()).unwrap(), &g.zgrid),
    ] {
        let scale = cv.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
        assert!(scale > 0.0);
        for (i, (&d, &c)) in dv.iter().zip(cv.iter()).enumerate() {
            assert!(((d - c) as f64).abs() <= 4.0 * eps * scale, "{name} gradient {i}: device {d} cpu {c}");
        }
    }
    // A wrong shape is refused, not read out of bounds.
    assert!(k.reg_tv(&zgrid.data, f.zgrid.n + 1, f.zgrid.c, w_tv, &reg, 1).is_err());
    assert!(k.reg_l2(&grid.data, w_l2, &reg, 2).is_err());
}
