//! The device losses against `losses::*` on the same inputs, on whatever adapter is present
//! (lavapipe in CI). The depths enter as the pipeline forms them: a field output in f32 and
//! D = max(D0 + E out / |r|, 1e-3), on the host in f64 and on the device in f32.
//!
//! Tolerances. Values are f32 sums of positive terms: a few eps per term plus the summation's
//! depth (log2 n levels), so 1e-5 relative is loose by 10x (measured: <= 7e-8). Gradients are
//! compared against their map's largest entry. Each term is a short chain of f32 operations
//! on depths of ~3 whose differences (the tangents, the residuals) are ~0.1-0.3, so the
//! cancellation costs |p| / |t| ~ 30 eps ~ 4e-6: 2e-5 of the scale (measured: <= 2.1e-6).
//! L_struct's curvatures are differences of 1 - n.n' at ~1e-2 and lose another ~10x: 1e-4
//! (measured: 3.4e-6). The inputs keep each sign decision (k - k0, the hinge, SSI's
//! residuals) away from zero, so no term flips between the two.

use super::*;
use crate::config::SsiKind;
use crate::losses::{consistency, fd, matching, order, ssi, structure, ViewGeom};
use uf_field::gpu::FieldKernels;

fn gpu() -> Option<Arc<Gpu>> {
    match uf_gpu::open(uf_gpu::Choice::Gpu) {
        Ok(Some(g)) => Some(g),
        _ => {
            println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
            None
        }
    }
}

const E: f64 = 0.8;

/// A chart whose depth is `target` as the pipeline forms it: (field output, geo, host depth).
fn chart_inputs(g: &ViewGeom, target: &[f64], d0: &[f64]) -> (Vec<f32>, Vec<f32>, Vec<f64>) {
    let ir: Vec<f64> = g.rays.iter().map(|r| 1.0 / r.length()).collect();
    let out: Vec<f32> = (0..target.len()).map(|i| ((target[i] - d0[i]) / (E * ir[i])) as f32).collect();
    let d = (0..target.len()).map(|i| (d0[i] + E * out[i] as f64 * ir[i]).max(1e-3)).collect();
    let geo = (0..target.len()).flat_map(|i| [d0[i] as f32, ir[i] as f32, 0.0, 0.0]).collect();
    (out, geo, d)
}

struct Dev {
    gpu: Arc<Gpu>,
    fk: FieldKernels,
    dl: DeviceLosses,
}

impl Dev {
    fn new(gpu: Arc<Gpu>, views: &[&ViewGeom], matches: &[Vec<Matches>]) -> Dev {
        let geoms: Vec<ViewGeom> = views.iter().map(|v| (*v).clone()).collect();
        let dl = DeviceLosses::new(gpu.clone(), &geoms, matches).unwrap();
        Dev { fk: FieldKernels::new(gpu.clone()).unwrap(), gpu, dl }
    }

    /// A chart on the device with its depth formed; (buffers, geo).
    fn chart(&self, out: &[f32], geo: &[f32]) -> (ChartBuffers, wgpu::Buffer) {
        let c = self.dl.chart(out.len()).unwrap();
        let (ob, gb) = (self.gpu.upload("out", out).unwrap(), self.gpu.upload("geo", geo).unwrap());
        self.dl.depth(&c, &ob, &gb, E).unwrap();
        (c, gb)
    }

    fn grad(&self, c: &ChartBuffers) -> Vec<f64> {
        self.gpu.read::<f32>(&c.gd, c.n).unwrap().into_iter().map(f64::from).collect()
    }
}

fn scale(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn assert_close(name: &str, dev: &[f64], cpu: &[f64], rel: f64) {
    let s = scale(cpu);
    assert!(s > 0.0, "{name}: the test needs a gradient");
    for (i, (a, b)) in dev.iter().zip(cpu).enumerate() {
        assert!((a - b).abs() <= rel * s, "{name}[{i}]: device {a} vs cpu {b} (scale {s})");
    }
}

fn assert_value(name: &str, dev: f32, cpu: f64) {
    assert!(cpu > 0.0, "{name}: the test needs a loss");
    assert!((dev as f64 - cpu).abs() <= 1e-5 * cpu, "{name}: device {dev} vs cpu {cpu}");
}

fn view(w: usize, h: usize) -> ViewGeom {
    let cam = uf_geom::Camera::look_at("c", uf_geom::Split::Train, w, h, 60.0, DVec3::new(0.0, -3.0, 1.0), DVec3::ZERO, DVec3::Z);
    ViewGeom::new(&cam)
}

/// L_struct with all three terms, the depth and the output gradient. The prior is a
/// fronto-parallel plane (curvature exactly 0), so k - k0 = k keeps its sign on both sides.
#[test]
fn structure_agrees_with_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let (w, h) = (24, 18);
    let g = view(w, h);
    let d0 = vec![3.0; w * h];
    let (out, geo, d) = chart_inputs(&g, &fd::bumpy(w, h, 0.3), &d0);
    let dev = Dev::new(gpu.clone(), &[&g], &[]);
    let (c, gb) = dev.chart(&out, &geo);
    let dep: Vec<f32> = gpu.read(&c.dep, c.n).unwrap();
    for i in 0..c.n {
        assert!((dep[i] as f64 - d[i]).abs() <= 2.0 * f32::EPSILON as f64 * d[i], "depth {i}: {} vs {}", dep[i], d[i]);
    }
    let sw = structure::StructWeights { normal: 1.0, curvature: 0.8, depth_grad: 0.5 };
    let sums = dev.fk.loss_slots(2).unwrap();
    dev.dl.structure(0, &c, &gb, &sw, 1.7, &sums, 1).unwrap();
    let mut gcpu = vec![0.0; w * h];
    let cpu = structure::structure(&d, &d0, &g.rays, w, h, sw, 1.7, &mut gcpu);
    let v = sums.values(&dev.fk).unwrap();
    assert_eq!(v[0], 0.0);
    assert_value("L_struct", v[1], cpu);
    assert_close("dL_struct/dD", &dev.grad(&c), &gcpu, 1e-4);
    // The output gradient through the depth map (nothing where the clamp holds).
    let dout = gpu.zeros("dout", c.n).unwrap();
    dev.dl.to_output(&c, &gb, &dout, E).unwrap();
    let want: Vec<f64> = (0..c.n).map(|i| if d[i] > 1e-3 { gcpu[i] * E * geo[4 * i + 1] as f64 } else { 0.0 }).collect();
    let got: Vec<f64> = gpu.read::<f32>(&dout, c.n).unwrap().into_iter().map(f64::from).collect();
    assert_close("dL/dout", &got, &want, 1e-4);
}

/// Both SSI variants: the median by radix selection, the MAD and the least-squares fit.
#[test]
fn ssi_agrees_with_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let (w, h) = (24, 18);
    let g = view(w, h);
    let d0: Vec<f64> = fd::bumpy(w, h, 1.9).iter().map(|x| 0.5 * x * x).collect();
    let (out, geo, d) = chart_inputs(&g, &fd::bumpy(w, h, 0.3), &d0);
    let dev = Dev::new(gpu.clone(), &[&g], &[]);
    let all: Vec<usize> = (0..w * h).collect();
    for kind in [SsiKind::MedianMad, SsiKind::LeastSquares] {
        let (c, gb) = dev.chart(&out, &geo);
        let sums = dev.fk.loss_slots(1).unwrap();
        dev.dl.ssi(kind, ssi_prior(kind, &d0), &c, &gb, 1.3, &sums, 0).unwrap();
        let mut gcpu = vec![0.0; w * h];
        let cpu = match kind {
            SsiKind::MedianMad => ssi::ssi_median_mad(&d, &d0, &all, 1.3, &mut gcpu),
            SsiKind::LeastSquares => ssi::ssi_least_squares(&d, &d0, &all, 1.3, &mut gcpu),
        };
        assert_value(&format!("{kind:?}"), sums.values(&dev.fk).unwrap()[0], cpu);
        assert_close(&format!("{kind:?} gradient"), &dev.grad(&c), &gcpu, 2e-5);
    }
}

/// The two views of `order::tests` with bumpy depths, one surface 5 % farther, as device
/// charts and as the f64 depths the device's f32 charts hold.
fn two_bumpy_views(gpu: Arc<Gpu>) -> (ViewGeom, ViewGeom, Dev, ChartBuffers, ChartBuffers, Vec<f64>, Vec<f64>) {
    let (a, b) = order::tests::two_views();
    let da = fd::bumpy(14, 10, 0.4);
    let db: Vec<f64> = fd::bumpy(14, 10, 2.0).iter().map(|v| v * 1.05).collect();
    let d0 = vec![2.5; a.len()];
    let (oa, ga, ha) = chart_inputs(&a, &da, &d0);
    let (ob, gbv, hb) = chart_inputs(&b, &db, &d0);
    let dev = Dev::new(gpu, &[&a, &b], &[]);
    let (ca, _) = dev.chart(&oa, &ga);
    let (cb, _) = dev.chart(&ob, &gbv);
    (a, b, dev, ca, cb, ha, hb)
}

/// L_order on two views with violations, some above the cap, half the surface share.
#[test]
fn order_agrees_with_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let (a, b, dev, ca, cb, ha, hb) = two_bumpy_views(gpu);
    let n = a.len();
    let terms = order::Terms { surface_share: 0.5, max_violation: 0.2 };
    let sums = dev.fk.loss_slots(1).unwrap();
    dev.dl.order(&[a.clone(), b.clone()], &[&ca, &cb], &terms, 1.5, &sums, 0).unwrap();
    let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
    let cpu = order::order(&[&a, &b], &[&ha, &hb], 1.5, terms, &mut [&mut g1, &mut g2]);
    let capped = order::order(&[&a, &b], &[&ha, &hb], 1.5, order::Terms::EXACT, &mut [&mut vec![0.0; n], &mut vec![0.0; n]]);
    assert!(capped > cpu, "the test needs violations above the cap");
    assert_value("L_order", sums.values(&dev.fk).unwrap()[0], cpu);
    assert_close("dL_order/dD_a", &dev.grad(&ca), &g1, 2e-5);
    assert_close("dL_order/dD_b", &dev.grad(&cb), &g2, 2e-5);
}

/// L_consist between two bumpy views, some pixels inside the band and some out: the device
/// agrees with the CPU (`losses::consistency`).
#[test]
fn consistency_agrees_with_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let (a, b, dev, ca, cb, ha, hb) = two_bumpy_views(gpu);
    let n = a.len();
    let sums = dev.fk.loss_slots(1).unwrap();
    dev.dl.consistency(&[a.clone(), b.clone()], &[&ca, &cb], 0.15, 1.5, &sums, 0).unwrap();
    let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
    let cpu = consistency::consistency(&[&a, &b], &[&ha, &hb], 1.5, 0.15, &mut [&mut g1, &mut g2]);
    let inside = g1.iter().filter(|&&g| g != 0.0).count();
    assert!(inside > 0 && inside < n, "the test needs pixels in and out of the band: {inside} of {n}");
    assert_value("L_consist", sums.values(&dev.fk).unwrap()[0], cpu);
    assert_close("dL_consist/dD_a", &dev.grad(&ca), &g1, 2e-5);
    assert_close("dL_consist/dD_b", &dev.grad(&cb), &g2, 2e-5);
}

/// L_match both ways between two views that see a plane, one of them moved off it.
#[test]
fn matching_agrees_with_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let (a, b) = order::tests::two_views();
    let n = a.len();
    let (pa, pb) = (matching::tests::plane(&a), matching::tests::plane(&b));
    let sets = vec![
        Matches { i: 0, j: 1, pix: matching::build(&a, &b, &pa, &pb, 0.05, 1000) },
        Matches { i: 1, j: 0, pix: matching::build(&b, &a, &pb, &pa, 0.05, 1000) },
    ];
    assert!(sets.iter().all(|s| s.pix.len() > 20), "the test needs matches");
    let moved: Vec<f64> = pa.iter().zip(fd::bumpy(14, 10, 0.1)).map(|(p, q)| if *p > 0.0 { p * (0.9 + 0.05 * q) } else { 2.0 }).collect();
    let pb2: Vec<f64> = pb.iter().map(|&p| if p > 0.0 { p } else { 2.0 }).collect();
    let d0 = vec![2.5; n];
    let (oa, ga, ha) = chart_inputs(&a, &moved, &d0);
    let (ob, gbv, hb) = chart_inputs(&b, &pb2, &d0);
    let dev = Dev::new(gpu.clone(), &[&a, &b], std::slice::from_ref(&sets));
    let (ca, _) = dev.chart(&oa, &ga);
    let (cb, _) = dev.chart(&ob, &gbv);
    let sums = dev.fk.loss_slots(1).unwrap();
    dev.dl.matching(0, &[&ca, &cb], 5.0, 2.0, &sums, 0).unwrap();
    let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
    let cpu = matching::matching(&[&a, &b], &[&ha, &hb], &sets, 5.0, 2.0, &mut [&mut g1, &mut g2]);
    assert_value("L_match", sums.values(&dev.fk).unwrap()[0], cpu);
    assert_close("dL_match/dD_a", &dev.grad(&ca), &g1, 2e-5);
    assert_close("dL_match/dD_b", &dev.grad(&cb), &g2, 2e-5);
}
