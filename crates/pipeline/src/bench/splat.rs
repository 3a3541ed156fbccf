//! The 2DGS rasteriser, forward and forward + backward, on random surfels: the f64 reference,
//! the f32 path, and on the `--device` GPU when one is open the f32 path's tile kernels
//! (`f32-gpu`, splats uploaded and state read back per view) and the resident path
//! (`f32-resident`: set-up, forward and backward on the device, nothing read back but the
//! pair count).

use super::{gemm_peak, median};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use std::time::Instant;

pub struct SplatBench {
    /// Splat counts to time (the sizes: 10,000, 100,000 and 300,000).
    pub points: Vec<usize>,
    /// Timed steps per count and path.
    pub steps: usize,
    /// Skip the f64 reference (for profiling, and beside a slow GPU).
    pub f32_only: bool,
}

/// Forward and forward+backward of the 2DGS rasteriser at 512x288 with random surfels in
/// front of the camera (`--points` gives the splat counts; default 10k, 100k and 300k): the
/// f64 reference and the f32 path in the same run, their ratio, and the GEMM peak of this run
/// so figures from a busy machine can be told apart.
pub fn run(a: &SplatBench) -> Result<()> {
    use uf_geom::{Camera, DVec3, Split};
    use uf_splat::{Precision, Settings};
    let cam = Camera::look_at("bench", Split::Train, 512, 288, 60.0, DVec3::new(0.0, -4.0, 1.0), DVec3::new(0.0, 0.0, 0.5), DVec3::Z);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let simd = uf_splat::Simd::detect();
    let device = uf_splat::fast::gpu::current().map_or("none".to_string(), |g| g.gpu.name.clone());
    println!(
        "bench splat: 512x288, threads={} simd={} gemm_peak_gflops={:.1} gpu={device}",
        rayon::current_num_threads(),
        simd.name(),
        gemm_peak()
    );
    for &n in &a.points {
        let mut g = uf_splat::Gaussians { sh_degree: 1, ..Default::default() };
        // Surfels spread through a 3 m cube, sized so that the image is well covered.
        let s = (0.02 * (100_000.0 / n as f64).sqrt()).ln();
        for _ in 0..n {
            g.push(
                [rng.gen_range(-1.5..1.5), rng.gen_range(-1.5..1.5), rng.gen_range(-1.0..2.0)],
                [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)],
                [s, s],
                rng.gen_range(-1.0..2.0),
                [rng.gen(), rng.gen(), rng.gen()],
            );
        }
        let steps = a.steps.max(1);
        let mut times = Vec::new();
        // The f64 reference, the f32 path on the CPU, and on the `--device` GPU when one is open.
        let cpu = Settings { gpu: None, ..Settings::new([0.0; 3]) };
        let mut paths = vec![("f64-reference", Settings { precision: Precision::F64, ..cpu.clone() }), ("f32", cpu.clone())];
        if a.f32_only {
            paths.remove(0);
        }
        if let Some(g) = uf_splat::fast::gpu::current() {
            paths.push(("f32-gpu", Settings { gpu: Some(g), ..cpu.clone() }));
        }
        for (name, settings) in paths {
            // Medians over the timed steps: this machine is shared, and single steps vary by 30 %.
            // One render and one gradient buffer reused across steps, as `train` reuses them
            // (a fresh render per step adds ~25 ms of page faults at 100,000 splats).
            let mut r = uf_splat::render(&g, &cam, &settings);
            let mut grads = Vec::new();
            let (mut fwd, mut fb) = (Vec::new(), Vec::new());
            for _ in 0..steps {
                let t0 = Instant::now();
                uf_splat::render_into(&g, &cam, &settings, &mut r);
                fwd.push(1e3 * t0.elapsed().as_secs_f64());
            }
            let dr = uf_splat::RenderGrad { rgb: vec![1e-3; r.rgb.len()], depth_sum: vec![1e-3; r.alpha.len()], ..Default::default() };
            for _ in 0..steps {
                let t1 = Instant::now();
                uf_splat::render_into(&g, &cam, &settings, &mut r);
                uf_splat::backward_into(&g, &cam, &r, &dr, &mut grads);
                std::hint::black_box(&grads);
                fb.push(1e3 * t1.elapsed().as_secs_f64());
            }
            let (fwd, fb) = (median(fwd), median(fb));
            let cover = r.alpha.iter().filter(|&&x| x > 0.5).count() as f64 / r.alpha.len() as f64;
            let work = r.work().map(|w| format!(" tile_pairs={} tile_rows={}", w.pairs, w.rows)).unwrap_or_default();
            println!("splat splats={n} path={name} forward_ms={fwd:.1} forward_backward_ms={fb:.1} coverage={:.0}%{work}", 100.0 * cover);
            times.push((name, fwd, fb));
        }
        if let Some(r) = uf_splat::fast::gpu::current() {
            let (fwd, fb, pairs) = time_resident(r, &g, &cam, steps).map_err(anyhow::Error::msg)?;
            println!("splat splats={n} path=f32-resident forward_ms={fwd:.1} forward_backward_ms={fb:.1} tile_pairs={pairs}");
            times.push(("f32-resident", fwd, fb));
        }
        let of = |name: &str| times.iter().find(|t| t.0 == name).map(|t| (t.1, t.2));
        if let (Some(r), Some(f)) = (of("f64-reference"), of("f32")) {
            println!("splat splats={n} speedup_f32_over_f64 forward={:.2}x forward_backward={:.2}x", r.0 / f.0, r.1 / f.1);
        }
        if let (Some(f), Some(g)) = (of("f32"), of("f32-gpu")) {
            println!("splat splats={n} speedup_gpu_over_cpu_f32 forward={:.2}x forward_backward={:.2}x", f.0 / g.0, f.1 / g.1);
        }
        if let (Some(f), Some(g)) = (of("f32"), of("f32-resident")) {
            println!("splat splats={n} speedup_resident_over_cpu_f32 forward={:.2}x forward_backward={:.2}x", f.0 / g.0, f.1 / g.1);
        }
    }
    Ok(())
}

/// The resident path (`uf_splat::fast::gpu::resident`): medians in ms of the view's set-up and
/// forward, and of set-up, forward and backward (the same map gradients as the CPU paths),
/// each finished on the device before the clock stops; and the view's pair count.
fn time_resident(
    raster: std::sync::Arc<uf_splat::fast::gpu::Raster>,
    g: &uf_splat::Gaussians,
    cam: &uf_geom::Camera,
    steps: usize,
) -> Result<(f64, f64, usize), String> {
    use uf_splat::fast::gpu::resident::{DeviceModel, Resident, MAP_WORDS, STRIDE};
    let gpu = raster.gpu.clone();
    let res = Resident::new(raster)?;
    let model = DeviceModel::upload(&gpu, g)?;
    let np = cam.width * cam.height;
    // rgb and depth gradients of 1e-3, as the CPU paths' `dr`.
    let mut dm = vec![0.0f32; MAP_WORDS * np];
    dm[..3 * np].iter_mut().for_each(|v| *v = 1e-3);
    dm[4 * np..5 * np].iter_mut().for_each(|v| *v = 1e-3);
    let dmaps = gpu.upload("dmaps", &dm)?;
    let (pgrad, stats) = (gpu.zeros("grads", g.len() * STRIDE)?, gpu.zeros("stats", 3 * g.len())?);
    let (mut fwd, mut fb, mut pairs) = (Vec::new(), Vec::new(), 0);
    for k in 0..steps + 1 {
        let t0 = Instant::now();
        let v = res.view(&model, cam, false)?;
        let _ = res.forward(&v, [0.0; 3], false, false)?;
        gpu.wait()?;
        let t1 = Instant::now();
        let v = res.view(&model, cam, false)?;
        let r = res.forward(&v, [0.0; 3], false, false)?;
        res.backward(&model, &v, &r, &dmaps, &pgrad, &stats)?;
        gpu.wait()?;
        // The first round compiles and warms the pipelines.
        if k > 0 {
            fwd.push(1e3 * (t1 - t0).as_secs_f64());
            fb.push(1e3 * t1.elapsed().as_secs_f64());
        }
        pairs = v.pairs;
    }
    Ok((median(fwd), median(fb), pairs))
}
