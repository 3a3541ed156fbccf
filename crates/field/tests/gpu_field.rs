//! The feature grid, the MLP and their Adam step on a GPU against the CPU code (issue 22), on whatever
//! adapter is present (lavapipe in CI); skipped, saying so, without one.
//!
//! Tolerances. The CPU places a point on a level (x = u w - 0.5) and takes its cell fractions
//! in f64, the device in f32: two roundings of values up to the level size W, so a fraction
//! differs by up to W eps (eps = f32 epsilon), each bilinear weight by up to 2 W eps, and a
//! feature by up to 2 x 2 W eps x max |d| (two axes, differences of values), plus the 4-term
//! sum's own rounding (1e-6 of max |d|). A gradient value is a sum of w dout terms: each term
//! differs by up to 2 W eps |dout| through its weight, and the sums run in another order (1e-6
//! of sum |terms|). Adam's update from equal gradients differs by the f32 against f64
//! arithmetic of one step: under 1e-5 of the learning rate, plus the value's own rounding.

use rand::{Rng, SeedableRng};
use uf_field::gpu::{AdamStep, DeviceField, DeviceGrid, DeviceMlp, FieldKernels};
use uf_field::{Adam, AdamConfig, Mlp, MlpCache, MultiGrid2D, ResFieldConfig, Schedule};

fn kernels() -> Option<std::sync::Arc<FieldKernels>> {
    match uf_gpu::open(uf_gpu::Choice::Gpu) {
        Ok(Some(g)) => {
            println!("adapter: {}", g.name);
            Some(std::sync::Arc::new(FieldKernels::new(g).unwrap()))
        }
        _ => {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            None
        }
    }
}

#[test]
fn grid_forward_backward_and_adam_match_the_cpu() {
    let Some(k) = kernels() else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    let grid = MultiGrid2D::<f32>::new(&[(16, 12), (33, 20), (64, 48)], 4, 1.0, &mut rng);
    let n = 5_000;
    // Inside and a little outside [0, 1] (border padding clamps), and exact cell centres.
    let mut uv: Vec<f32> = (0..2 * n).map(|_| rng.gen_range(-0.1f32..1.1)).collect();
    uv[0] = 0.5 / 16.0;
    uv[1] = 0.5 / 12.0;
    let no = grid.n_out();
    let dev = DeviceGrid::new(k.clone(), &grid).unwrap();
    let gpu = &k.gpu;
    let (uv_b, out_b) = (gpu.upload("uv", &uv).unwrap(), gpu.zeros("out", n * no).unwrap());
    dev.forward(&uv_b, n, &out_b).unwrap();
    let got: Vec<f32> = gpu.read(&out_b, n * no).unwrap();
    let mut want = vec![0.0f32; n * no];
    grid.forward(&uv, &mut want);
    let scale = grid.data.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    let w_eps = 64.0 * f32::EPSILON;
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert!((a - b).abs() <= (4.0 * w_eps + 1e-6) * scale, "feature {i}: gpu {a} cpu {b}");
    }

    // Backward twice: the resident gradient accumulates.
    let dout: Vec<f32> = (0..n * no).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let dout_b = gpu.upload("dout", &dout).unwrap();
    dev.backward(&uv_b, &dout_b, n).unwrap();
    dev.backward(&uv_b, &dout_b, n).unwrap();
    let g_gpu = dev.gradient().unwrap();
    let mut g_cpu = vec![0.0f32; grid.data.len()];
    grid.backward(&uv, &dout, &mut g_cpu, None);
    // Per value, sum |dout| over the points whose taps reach it (the cells as grid_sample
    // picks them, derived here independently) for the weights' error, and sum |w dout| (the
    // same scatter of |dout|: weights are non-negative) for the order of the sums.
    let mut reach = vec![0.0f32; grid.data.len()];
    for p in 0..n {
        for (li, l) in grid.levels.iter().enumerate() {
            let cell = |v: f32, size: usize| {
                let x = (v as f64 * size as f64 - 0.5).clamp(0.0, (size - 1) as f64).floor() as usize;
                [x, (x + 1).min(size - 1)]
            };
            let ([x0, x1], [y0, y1]) = (cell(uv[2 * p], l.w), cell(uv[2 * p + 1], l.h));
            for idx in [y0 * l.w + x0, y0 * l.w + x1, y1 * l.w + x0, y1 * l.w + x1] {
                for ch in 0..grid.c {
                    reach[l.offset + idx * grid.c + ch] += dout[p * no + li * grid.c + ch].abs();
                }
            }
        }
    }
    let mut mag = vec![0.0f32; grid.data.len()];
    let adout: Vec<f32> = dout.iter().map(|v| v.abs()).collect();
    grid.backward(&uv, &adout, &mut mag, None);
    for i in 0..g_cpu.len() {
        let (a, b) = (g_gpu[i], 2.0 * g_cpu[i]);
        let tol = 2.0 * (2.0 * w_eps * reach[i] + 1e-6 * mag[i]) + 1e-12;
        assert!((a - b).abs() <= tol, "gradient {i}: gpu {a} cpu {b} (|dout| {}, |terms| {})", reach[i], mag[i]);
    }
    assert!(g_cpu.iter().filter(|v| **v != 0.0).count() > grid.data.len() / 2, "the points touch most cells");

    // One Adam step from zero moments on both sides, on the accumulated gradient.
    let cfg = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-15, lr: vec![1e-2], schedule: vec![Schedule::Constant] };
    let mut cpu = grid.data.clone();
    let mut adam = Adam::new(cfg.clone());
    let gsum: Vec<f32> = g_gpu.clone();
    adam.update::<f32>(&mut [(&mut cpu, &gsum, 0)], 0.5);
    dev.adam(AdamStep { lr: 1e-2, beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.eps, t: 1, grad_scale: 0.5 }).unwrap();
    let after = dev.values().unwrap();
    for i in 0..cpu.len() {
        assert!((after[i] - cpu[i]).abs() <= 1e-5 * 1e-2 + 1e-6 * cpu[i].abs(), "value {i}: gpu {} cpu {}", after[i], cpu[i]);
    }
    // The step zeroed the resident gradient for the next accumulation.
    assert!(dev.gradient().unwrap().iter().all(|&v| v == 0.0));
}

/// |a - b| <= tol x max |b| over a tensor, with the index of the first miss.
fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-30);
    if let Some(i) = (0..a.len()).find(|&i| (a[i] - b[i]).abs() > tol * scale) {
        panic!("{what}[{i}]: gpu {} cpu {} (largest {scale})", a[i], b[i]);
    }
}

#[test]
fn mlp_with_resfield_forward_backward_and_adam_match_the_cpu() {
    // Tolerance: every value is at most three f32 dot products deep (forward: 3 layers of
    // <= 32 terms; weight gradients: sums over the 700 points); a dot product of K terms
    // rounds by at most K eps of the sum of its |terms| (700 x 6e-8 = 4e-5), and for these
    // inputs (unit-scale, Xavier weights) the sum of |terms| stays within a few times the
    // tensor's largest value: 2e-4 of it.
    let Some(k) = kernels() else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    let res = ResFieldConfig { rank: 4, frames: 5, layers: vec![1, 2] };
    let mut mlp = Mlp::<f32>::new(&[8, 32, 32, 3], Some(&res), &mut rng);
    // Non-zero biases, so that the bias path is tested.
    for b in mlp.b.iter_mut() {
        b.iter_mut().for_each(|v| *v = rng.gen_range(-0.2f32..0.2));
    }
    let (n, frame) = (700, 2);
    let x: Vec<f32> = (0..n * 8).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let dy: Vec<f32> = (0..n * 3).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let mut cache = MlpCache::default();
    let y = mlp.forward(&x, n, frame, &mut cache).to_vec();
    let mut grad = mlp.zero_grad();
    let mut dx = vec![0.0f32; n * 8];
    mlp.backward(&x, &dy, &mut cache, &mut grad, Some(&mut dx));

    let gpu = &k.gpu;
    let mut dev = DeviceMlp::new(k.clone(), &mlp).unwrap();
    let (xb, dyb, dxb) = (gpu.upload("x", &x).unwrap(), gpu.upload("dy", &dy).unwrap(), gpu.zeros("dx", n * 8).unwrap());
    let yb = dev.forward(&xb, n, frame).unwrap();
    let y_gpu: Vec<f32> = gpu.read(yb, n * 3).unwrap();
    close("output", &y_gpu, &y, 2e-4);
    dev.backward(&xb, &dyb, Some(&dxb)).unwrap();
    close("dx", &gpu.read::<f32>(&dxb, n * 8).unwrap(), &dx, 2e-4);
    let [gw, gb, gc, gm] = dev.read(true).unwrap();
    for l in 0..3 {
        close(&format!("dW{l}"), &gw[l], &grad.w[l], 2e-4);
        close(&format!("db{l}"), &gb[l], &grad.b[l], 2e-4);
        close(&format!("dc{l}"), &gc[l], &grad.c[l], 2e-4);
        close(&format!("dM{l}"), &gm[l], &grad.m[l], 2e-4);
    }
    assert!(grad.c[1][frame * 4..(frame + 1) * 4].iter().all(|v| *v != 0.0) && grad.c[1][..frame * 4].iter().all(|v| *v == 0.0));

    // One Adam step of every tensor from the gradients the device holds.
    let s = AdamStep { lr: 1e-3, beta1: 0.9, beta2: 0.99, eps: 1e-15, t: 1, grad_scale: 1.0 };
    dev.adam(s, 2e-3).unwrap();
    let [w1, b1, c1, m1] = dev.read(false).unwrap();
    let [zw, ..] = dev.read(true).unwrap();
    assert!(zw.iter().flatten().all(|v| *v == 0.0), "the step zeroes the gradients");
    for l in 0..3 {
        // A first Adam step moves each value by lr x sign(gradient) (to f32 rounding).
        let step = |before: &[f32], after: &[f32], g: &[f32], lr: f32, what: &str| {
            for i in 0..before.len() {
                let want = before[i] - if g[i] == 0.0 { 0.0 } else { lr * g[i].signum() };
                assert!((after[i] - want).abs() <= 1e-6 * lr + 1e-6 * want.abs(), "{what}{l}[{i}]: {} against {want}", after[i]);
            }
        };
        step(&mlp.w[l], &w1[l], &gw[l], 1e-3, "W");
        step(&mlp.b[l], &b1[l], &gb[l], 1e-3, "b");
        if let Some(r) = &mlp.res[l] {
            step(&r.c, &c1[l], &gc[l], 2e-3, "c");
            step(&r.m, &m1[l], &gm[l], 2e-3, "M");
        }
    }
}

#[test]
fn a_whole_field_step_on_the_device_trains_as_the_cpu_does() {
    // The composition: features = grid(uv) + zgrid(u), the MLP per frame, the L2 gradient
    // 2 (y - t) / n, its way back into both grids, Adam. Gradients against the CPU step with
    // the tolerances of the tests above (2e-4 of each tensor's largest value), then 30 steps
    // of both: the losses stay within 2 % of each other, and both fall.
    let Some(k) = kernels() else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
    let mut grid = MultiGrid2D::<f32>::new(&[(8, 6), (16, 12)], 4, 0.1, &mut rng);
    let mut zgrid = uf_field::Grid1D::<f32>::new(10, 8, 0.1, &mut rng);
    let res = ResFieldConfig { rank: 2, frames: 2, layers: vec![1] };
    let mut mlp = Mlp::<f32>::new(&[8, 16, 16, 1], Some(&res), &mut rng);
    let n = 400;
    let uv: Vec<f32> = (0..2 * n).map(|_| rng.gen()).collect();
    let u: Vec<f32> = (0..n).map(|_| rng.gen()).collect();
    let target: Vec<f32> = (0..n).map(|i| (uv[2 * i] * 6.0).sin() * 0.3 + u[i] * 0.2).collect();
    let half = n / 2;
    let mut dev = DeviceField::new(k.clone(), &grid, &zgrid, &mlp).unwrap();
    let batches: Vec<_> = (0..2)
        .map(|f| {
            let r = f * half..(f + 1) * half;
            dev.batch(f, &uv[2 * r.start..2 * r.end], &u[r.clone()], &target[r]).unwrap()
        })
        .collect();
    let (lr_mlp, lr_enc) = (1e-2, 3e-2);
    let cfg = AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-15, lr: vec![lr_mlp, lr_enc], schedule: vec![Schedule::Constant; 2] };
    let mut adam = Adam::new(cfg);
    let (mut cache, mut scratch) = (MlpCache::default(), uf_field::encoding::EncodingScratch::default());
    let mut feat = vec![0.0f32; n * 8];
    let mut dfeat = vec![0.0f32; n * 8];
    let (mut cpu_loss, mut gpu_loss) = (Vec::new(), Vec::new());
    for it in 0..30 {
        let y_gpu: Vec<f32> = batches.iter().flat_map(|b| dev.predict(b).unwrap()).collect();
        gpu_loss.push(y_gpu.iter().zip(&target).map(|(y, t)| (y - t).powi(2)).sum::<f32>() / n as f32);
        // The CPU step.
        uf_field::encoding::forward(&grid, &zgrid, &uv, &u, &mut feat);
        let mut g = mlp.zero_grad();
        let mut loss = 0.0;
        for f in 0..2 {
            let r = f * half..(f + 1) * half;
            let x = &feat[r.start * 8..r.end * 8];
            let y = mlp.forward(x, half, f, &mut cache).to_vec();
            loss += y.iter().zip(&target[r.clone()]).map(|(y, t)| (y - t).powi(2)).sum::<f32>() / n as f32;
            let dy: Vec<f32> = y.iter().zip(&target[r.clone()]).map(|(y, t)| 2.0 * (y - t) / n as f32).collect();
            mlp.backward(x, &dy, &mut cache, &mut g, Some(&mut dfeat[r.start * 8..r.end * 8]));
        }
        cpu_loss.push(loss);
        let (mut gg, mut gz) = (vec![0.0f32; grid.data.len()], vec![0.0f32; zgrid.data.len()]);
        uf_field::encoding::backward(&grid, &zgrid, &uv, &u, &dfeat, &mut gg, &mut gz, &mut scratch);
        dev.accumulate(&batches).unwrap();
        if it == 0 {
            close("grid gradient", &dev.grid.gradient().unwrap(), &gg, 2e-4);
            close("depth grid gradient", &k.gpu.read::<f32>(&dev.zgrid.data.grad, gz.len()).unwrap(), &gz, 2e-4);
            let [gw, _, gc, _] = dev.mlp.read(true).unwrap();
            close("dW0", &gw[0], &g.w[0], 2e-4);
            close("dc1", &gc[1], &g.c[1], 2e-4);
        }
        dev.adam(lr_mlp, lr_enc, (0.9, 0.99), 1e-15).unwrap();
        let mut ts = mlp.tensors(&g);
        ts.push((&mut grid.data, &gg, 1));
        ts.push((&mut zgrid.data, &gz, 1));
        adam.update(&mut ts, 1.0);
    }
    for (i, (c, g)) in cpu_loss.iter().zip(&gpu_loss).enumerate() {
        assert!((c - g).abs() <= 0.02 * c, "step {i}: cpu loss {c}, gpu loss {g}");
    }
    assert!(gpu_loss[29] < 0.5 * gpu_loss[0], "the device step does not train: {gpu_loss:?}");
}

/// The deformation field's encoding on the device. Tolerances: a bilinear value differs from
/// the CPU's (fractions in f64) by up to 2 x 2 W eps of the values (W <= 33 here, as in the
/// grid test), and a feature is a product of six of them, so 6 x that relative to the
/// largest; a gradient term carries the same relative error, summed in device order (1e-6),
/// and dL/d(coords) is the slope (v1 - v0)(W - 1), whose own rounding is another W eps.
#[test]
fn hexplane_forward_and_backward_match_the_cpu() {
    let Some(k) = kernels() else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
    let mut hp = uf_field::HexPlane::<f32>::new(5, &[(17, 9), (33, 9)], &mut rng);
    for v in hp.data.iter_mut() {
        *v += rng.gen_range(-0.3f32..0.3);
    }
    let n = 3_000;
    // Inside the box and a little outside (clamped: no coordinate gradient along that axis).
    let coords: Vec<f32> =
        (0..4 * n).map(|i| if i % 4 == 3 { rng.gen_range(0.0f32..1.0) } else { rng.gen_range(-0.05f32..1.05) }).collect();
    let no = hp.n_out();
    let dev = uf_field::gpu::DeviceHexPlane::new(k.clone(), &hp).unwrap();
    let gpu = &k.gpu;
    let (cb, ob) = (gpu.upload("coords", &coords).unwrap(), gpu.zeros("feat", n * no).unwrap());
    dev.forward(&cb, n, &ob).unwrap();
    let got: Vec<f32> = gpu.read(&ob, n * no).unwrap();
    let mut want = vec![0.0f32; n * no];
    hp.forward(&coords, &mut want);
    let eps = 33.0 * f32::EPSILON;
    close("features", &got, &want, 6.0 * 4.0 * eps + 1e-6);

    let dout: Vec<f32> = (0..n * no).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let (db, dcb) = (gpu.upload("dout", &dout).unwrap(), gpu.zeros("dcoords", 4 * n).unwrap());
    dev.backward(&cb, &db, n, &dcb).unwrap();
    let g_gpu: Vec<f32> = gpu.read(&dev.data.grad, hp.data.len()).unwrap();
    let dc_gpu: Vec<f32> = gpu.read(&dcb, 4 * n).unwrap();
    let mut g_cpu = vec![0.0f32; hp.data.len()];
    let mut dc_cpu = vec![0.0f32; 4 * n];
    hp.backward(&coords, &dout, &mut g_cpu, Some(&mut dc_cpu));
    close("plane gradient", &g_gpu, &g_cpu, 6.0 * 4.0 * eps + 1e-6);
    close("coordinate gradient", &dc_gpu, &dc_cpu, 6.0 * 4.0 * eps + eps + 1e-6);
    assert!(g_cpu.iter().filter(|v| **v != 0.0).count() > hp.data.len() / 2, "the points touch most cells");
    let clamped = (0..4 * n).filter(|&i| i % 4 < 3 && !(0.0..=1.0).contains(&coords[i])).collect::<Vec<_>>();
    assert!(!clamped.is_empty() && clamped.iter().all(|&i| dc_gpu[i] == 0.0), "no gradient along a clamped axis");
}
