//! `unifusion bench ...`: speed benchmarks that print figures (never timed unit tests).

use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use std::time::Instant;
use uf_field::{Adam, AdamConfig, Grid1D, Mlp, MlpCache, MultiGrid2D, ResFieldConfig, Schedule};

#[derive(clap::Args)]
pub struct Args {
    /// What to measure: field (one Stage 1 field training step), splat (2DGS rasteriser).
    what: String,
    /// Point counts to run (comma separated).
    #[arg(long, default_value = "65536,262144", value_delimiter = ',')]
    points: Vec<usize>,
    /// Timed steps per size (after 2 warm-up steps).
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// quality: synth seeds (medium difficulty, 4 cameras, default size).
    #[arg(long, default_value = "0,1,2", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// quality: error families added to the scenes' simulated prior (`synth --prior-errors`).
    #[arg(long, value_delimiter = ',')]
    prior_errors: Vec<String>,
    /// quality: Stage 1 iterations of every ablation row (same for all, so iterations per
    /// frame are equal).
    #[arg(long, default_value_t = 1500)]
    align_iters: usize,
    /// quality: Stage 2 iterations of both variants (0 skips Stage 2).
    #[arg(long, default_value_t = 800)]
    train_iters: usize,
    /// quality: working directory.
    #[arg(long, default_value = "out/bench_quality")]
    dir: std::path::PathBuf,
    /// field: skip the PyTorch peer (bench/field_torch.py, run in the same session when
    /// python3 can import torch).
    #[arg(long)]
    no_peer: bool,
    /// splat: skip the f64 reference (for profiling, and beside a slow --device gpu).
    #[arg(long)]
    f32_only: bool,
}

pub fn run(a: Args) -> Result<()> {
    match a.what.as_str() {
        "field" => bench_field(&a),
        "splat" => bench_splat(&a),
        "quality" => bench_quality(&a),
        w => bail!("unknown benchmark '{w}' (field, splat, quality)"),
    }
}

/// GFLOP/s of sgemm on a large product, one product per thread in parallel (the MLP runs one
/// single-threaded GEMM per block on every core, so this is its ceiling).
fn gemm_peak() -> f64 {
    let n = 512;
    let threads = rayon::current_num_threads();
    let a = vec![1.0f32; n * n];
    let b = vec![0.5f32; n * n];
    let reps = 6;
    // Best of 5 trials: the machine is shared, and a peak is what we compare against.
    (0..5)
        .map(|_| {
            let t0 = Instant::now();
            rayon::broadcast(|_| {
                let mut c = vec![0.0f32; n * n];
                for _ in 0..reps {
                    <f32 as uf_field::Real>::gemm(n, n, n, 1.0, &a, n as isize, 1, &b, n as isize, 1, 0.0, &mut c, n as isize, 1);
                }
                std::hint::black_box(&c);
            });
            2.0 * (n * n * n) as f64 * reps as f64 * threads as f64 / t0.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

/// GFLOP/s (best of 5) of one thread on the MLP's three product shapes for a 1024-point block
/// of a 64-wide layer (forward, dW, dX), with the narrow kernel and with `matrixmultiply`.
fn gemm_shapes() {
    let (m, k, n) = (1024usize, 64usize, 64usize);
    let a: Vec<f32> = (0..m * k).map(|i| (i % 13) as f32 * 0.01).collect();
    let w: Vec<f32> = (0..k * n).map(|i| (i % 7) as f32 * 0.01).collect();
    let mut c = vec![0.0f32; m * n];
    let reps = 400;
    for (name, shape) in [("forward", 0), ("dW", 1), ("dX", 2)] {
        let mut line = format!("gemm shape={name} {m}x{k}x{n}");
        // (m, k, n, A strides, B, B strides, beta, C length) of each product.
        type Shape<'a> = (usize, usize, usize, isize, isize, &'a [f32], isize, isize, f32, usize);
        let (mm, kk, nn, ars, acs, b, brs, bcs, beta, cl): Shape = match shape {
            // out = inp W^T + out
            0 => (m, k, n, k as isize, 1, &w, 1, k as isize, 1.0, m * n),
            // dW = d^T inp
            1 => (n, m, k, 1, n as isize, &a, k as isize, 1, 1.0, n * k),
            // dX = d W
            _ => (m, n, k, n as isize, 1, &w, k as isize, 1, 0.0, m * k),
        };
        for plain in [false, true] {
            let gemm = if plain { uf_field::scalar::sgemm_plain } else { <f32 as uf_field::Real>::gemm };
            let mut best = f64::INFINITY;
            for _trial in 0..5 {
                let t0 = Instant::now();
                for _ in 0..reps {
                    gemm(mm, kk, nn, 1.0, &a, ars, acs, b, brs, bcs, beta, &mut c[..cl], nn as isize, 1);
                }
                best = best.min(t0.elapsed().as_secs_f64());
            }
            let gf = 2.0 * (m * k * n) as f64 * reps as f64 / best / 1e9;
            let label = if plain {
                "matrixmultiply"
            } else if uf_field::gemm_narrow::available() {
                "narrow"
            } else {
                "default(matrixmultiply)"
            };
            line += &format!(" {label}_gflops={gf:.1}");
        }
        println!("{line}");
        std::hint::black_box(&c);
    }
}

/// Runs bench/field_torch.py (the PyTorch CPU peer, 2 threads) for the same sizes; returns
/// ms_per_step by point count, or None when python3 / torch / the script are not available.
fn torch_peer(points: &[usize]) -> Option<Vec<(usize, f64)>> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bench/field_torch.py");
    let out = std::process::Command::new("python3").arg(&script).args(points.iter().map(|p| p.to_string())).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let v: Vec<(usize, f64)> = text
        .lines()
        .filter_map(|l| {
            let get = |key: &str| l.split_whitespace().find_map(|t| t.strip_prefix(key));
            Some((get("points=")?.parse().ok()?, get("ms_per_step=")?.parse().ok()?))
        })
        .collect();
    (!v.is_empty()).then_some(v)
}

fn bench_field(a: &Args) -> Result<()> {
    if uf_splat::fast::gpu::current().is_some() {
        println!("bench field: the Stage 1 field has no GPU kernels yet; these are CPU figures");
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    // Stage 1 field of a 160x120 view with the paper preset's sizes (MAtCha's 4 grid levels x
    // 8 channels, UniFusion's 60 depth bins, the 3 x 64 MLP, rank-8 ResField). The residuals sit
    // on the two 64 x 64 layers as in bench/field_torch.py, the peer, whose shapes are fixed.
    let pc = uf_align::AlignConfig::preset("paper").expect("built-in preset");
    let (w, h) = (160.0, 120.0);
    let sizes: Vec<(usize, usize)> = pc.grid_levels.iter().map(|s: &f64| ((s * w) as usize, (s * h) as usize)).collect();
    let grid: MultiGrid2D<f32> = MultiGrid2D::new(&sizes, pc.grid_channels, 1e-4, &mut rng);
    let width = grid.n_out();
    let zgrid: Grid1D<f32> = Grid1D::new(pc.depth_bins, width, 1e-4, &mut rng);
    let frames = 2;
    let dims: Vec<usize> = std::iter::once(width).chain(pc.hidden.iter().copied()).chain([1]).collect();
    let cfg = ResFieldConfig { rank: pc.rank, frames, layers: (1..dims.len() - 2).collect() };
    let mut mlp: Mlp<f32> = Mlp::new(&dims, Some(&cfg), &mut rng);
    // The peer measures these shapes only.
    let peer_shapes = dims == [32, 64, 64, 64, 1] && pc.rank == 8 && pc.depth_bins == 60;
    let mut grid = grid;
    let mut zgrid = zgrid;
    let peak = gemm_peak();
    println!("bench field: threads={} gemm_peak_gflops={peak:.1} (matrixmultiply, 512^3 per thread)", rayon::current_num_threads());
    gemm_shapes();
    let mut ours = Vec::new();
    for &n in &a.points {
        let uv: Vec<f32> = (0..2 * n).map(|_| rng.gen()).collect();
        let u: Vec<f32> = (0..n).map(|_| rng.gen()).collect();
        let target: Vec<f32> = (0..n).map(|_| rng.gen::<f32>() - 0.5).collect();
        let mut feat = vec![0.0f32; n * width];
        let mut dfeat = vec![0.0f32; n * width];
        let mut dy = vec![0.0f32; n];
        let mut cache = MlpCache::default();
        let mut enc_scratch = uf_field::encoding::EncodingScratch::default();
        let mut g = mlp.zero_grad();
        let mut gg = vec![0.0f32; grid.data.len()];
        let mut gz = vec![0.0f32; zgrid.data.len()];
        let mut adam = Adam::new(AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: pc.adam_eps,
            lr: vec![pc.lr_mlp, pc.lr_encoding],
            schedule: vec![Schedule::Constant; 2],
        });
        let mut mlp_times = Vec::new();
        let mut totals = Vec::new();
        let (mut enc_times, mut adam_times) = (Vec::new(), Vec::new());
        for it in 0..a.steps + 2 {
            let t0 = Instant::now();
            uf_field::encoding::forward(&grid, &zgrid, &uv, &u, &mut feat);
            let t_enc = t0.elapsed().as_secs_f64();
            g.zero();
            gg.iter_mut().for_each(|v| *v = 0.0);
            gz.iter_mut().for_each(|v| *v = 0.0);
            let per = n / frames;
            let mut tm = 0.0;
            for f in 0..frames {
                let r = f * per..if f + 1 == frames { n } else { (f + 1) * per };
                let m = r.len();
                let x = &feat[r.start * width..r.end * width];
                let tm0 = Instant::now();
                let y = mlp.forward(x, m, f, &mut cache);
                for (i, d) in dy[r.clone()].iter_mut().enumerate() {
                    *d = 2.0 * (y[i] - target[r.start + i]) / n as f32;
                }
                mlp.backward(x, &dy[r.clone()], &mut cache, &mut g, Some(&mut dfeat[r.start * width..r.end * width]));
                tm += tm0.elapsed().as_secs_f64();
            }
            let t1 = Instant::now();
            uf_field::encoding::backward(&grid, &zgrid, &uv, &u, &dfeat, &mut gg, &mut gz, &mut enc_scratch);
            let t_enc_back = t1.elapsed().as_secs_f64();
            let t2 = Instant::now();
            let mut ts = mlp.tensors(&g);
            ts.push((&mut grid.data, &gg, 1));
            ts.push((&mut zgrid.data, &gz, 1));
            adam.update(&mut ts, 1.0);
            if it >= 2 {
                totals.push(t0.elapsed().as_secs_f64());
                mlp_times.push(tm);
                enc_times.push(t_enc + t_enc_back);
                adam_times.push(t2.elapsed().as_secs_f64());
            }
        }
        // Medians: robust to other jobs on a shared machine (the PyTorch peer does the same).
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (step_s, mlp_s) = (median(&mut totals), median(&mut mlp_times));
        let ms = 1e3 * step_s;
        let gflops = mlp.flops_per_point() * n as f64 / mlp_s / 1e9;
        println!(
            "field points={n} frames={frames} ms_per_step={ms:.2} mlp_ms={:.2} encodings_ms={:.2} adam_ms={:.2} mlp_gflops={gflops:.1} ({:.0}% of gemm peak)",
            1e3 * mlp_s,
            1e3 * median(&mut enc_times),
            1e3 * median(&mut adam_times),
            100.0 * gflops / peak
        );
        ours.push((n, ms));
    }
    if a.no_peer {
        return Ok(());
    }
    if !peer_shapes {
        println!("peer torch skipped: the paper preset's field shapes differ from bench/field_torch.py's");
        return Ok(());
    }
    match torch_peer(&a.points) {
        Some(peer) => {
            for (n, ms) in ours {
                if let Some(&(_, t)) = peer.iter().find(|(p, _)| *p == n) {
                    println!("peer torch points={n} ms_per_step={t:.2} speedup={:.2}x", t / ms);
                }
            }
        }
        None => println!("peer torch: not run (needs python3 with torch and bench/field_torch.py)"),
    }
    Ok(())
}

/// Forward and forward+backward of the 2DGS rasteriser at 512x288 with random surfels in
/// front of the camera (`--points` gives the splat counts; default 10k, 100k and 300k): the
/// f64 reference and the f32 path in the same run, their ratio, and the GEMM peak of this run
/// so figures from a busy machine can be told apart.
fn bench_splat(a: &Args) -> Result<()> {
    use uf_geom::{Camera, DVec3, Split};
    use uf_splat::{Precision, Settings};
    let counts: Vec<usize> = if a.points == [65536, 262144] { vec![10_000, 100_000, 300_000] } else { a.points.clone() };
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
    for n in counts {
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
            // Median over the timed steps: this machine is shared, and single steps vary by 30 %.
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let mut r = uf_splat::render(&g, &cam, &settings);
            let (mut fwd, mut fb) = (Vec::new(), Vec::new());
            for _ in 0..steps {
                let t0 = Instant::now();
                r = uf_splat::render(&g, &cam, &settings);
                fwd.push(1e3 * t0.elapsed().as_secs_f64());
            }
            let dr = uf_splat::RenderGrad { rgb: vec![1e-3; r.rgb.len()], depth_sum: vec![1e-3; r.alpha.len()], ..Default::default() };
            for _ in 0..steps {
                let t1 = Instant::now();
                let r = uf_splat::render(&g, &cam, &settings);
                std::hint::black_box(uf_splat::backward(&g, &cam, &r, &dr));
                fb.push(1e3 * t1.elapsed().as_secs_f64());
            }
            let (fwd, fb) = (median(fwd), median(fb));
            let cover = r.alpha.iter().filter(|&&x| x > 0.5).count() as f64 / r.alpha.len() as f64;
            let work = r.work().map(|w| format!(" tile_pairs={} tile_rows={}", w.pairs, w.rows)).unwrap_or_default();
            println!("splat splats={n} path={name} forward_ms={fwd:.1} forward_backward_ms={fb:.1} coverage={:.0}%{work}", 100.0 * cover);
            times.push((name, fwd, fb));
        }
        let of = |name: &str| times.iter().find(|t| t.0 == name).map(|t| (t.1, t.2));
        if let (Some(r), Some(f)) = (of("f64-reference"), of("f32")) {
            println!("splat splats={n} speedup_f32_over_f64 forward={:.2}x forward_backward={:.2}x", r.0 / f.0, r.1 / f.1);
        }
        if let (Some(f), Some(g)) = (of("f32"), of("f32-gpu")) {
            println!("splat splats={n} speedup_gpu_over_cpu_f32 forward={:.2}x forward_backward={:.2}x", f.0 / g.0, f.1 / g.1);
        }
    }
    Ok(())
}

/// Ablation rows (a)-(e) of Stage 1 and the two Stage 2 variants over synth seeds; prints the
/// markdown tables that docs/BENCHMARKS.md records.
fn bench_quality(a: &Args) -> Result<()> {
    use uf_align::AlignConfig;
    let rows = ["ablation-a", "ablation-b", "ablation-c", "ablation-d", "ablation-e"];
    let mut table: Vec<Vec<(f64, f64, f64, f64)>> = vec![Vec::new(); rows.len()];
    let mut init_rows = Vec::new();
    let mut stage2 = Vec::new();
    for f in &a.prior_errors {
        uf_synth::prior_errors::Family::named(f).map_err(anyhow::Error::msg)?;
    }
    for &seed in &a.seeds {
        // One scene folder per (seed, families), so cached scenes are never reused across them.
        let fam = if a.prior_errors.is_empty() { String::new() } else { format!("_{}", a.prior_errors.join("+")) };
        let sd = a.dir.join(format!("seed{seed}{fam}"));
        let scene_dir = sd.join("scene");
        if !scene_dir.join("scene.json").exists() {
            let mut cfg = uf_synth::SynthConfig::preset("default").unwrap();
            cfg.seed = seed;
            cfg.prior_errors = a.prior_errors.clone();
            uf_pipeline::synth::run(&cfg, &scene_dir)?;
        }
        for (ri, name) in rows.iter().enumerate() {
            let mut cfg = AlignConfig::preset(name).unwrap();
            cfg.iterations = a.align_iters;
            cfg.checkpoint_every = 0;
            let job = uf_pipeline::align::AlignJob {
                scene: scene_dir.clone(),
                out: sd.join(name),
                config: cfg,
                preset: name.to_string(),
                resume: false,
                force: true,
                config_file: None,
            };
            let o = uf_pipeline::align::run(&job)?;
            let (secs, w) = (o.seconds, o.metrics);
            let (gi, ga) = (w.gt_init.expect("synth scenes have ground truth"), w.gt_aligned.expect("synth scenes have ground truth"));
            if ri == 0 {
                init_rows.push((gi.abs_rel, gi.order_violation, gi.flicker));
            }
            eprintln!(
                "seed {seed} {name}: AbsRel {:.4} violations {:.2}% flicker {:.4} ({secs:.0} s)",
                ga.abs_rel,
                100.0 * ga.order_violation,
                ga.flicker
            );
            table[ri].push((ga.abs_rel, ga.order_violation, ga.flicker, secs));
        }
        if a.train_iters > 0 {
            let mut res = Vec::new();
            // The three variants of issue 16: Def-2DGS, + aligned depth (canonical init), + per-frame surfels.
            let aligned = sd.join("ablation-e");
            for (k, (dir, _)) in uf_io::layout::VARIANTS.iter().enumerate() {
                let mut config = uf_recon::TrainConfig::preset("default").expect("built-in preset");
                config.iterations = a.train_iters;
                config.seed = seed;
                let job = uf_pipeline::train::variant_job(
                    k,
                    &scene_dir,
                    &aligned,
                    sd.join(dir),
                    config,
                    uf_pipeline::train::Background::Black,
                    false,
                );
                let m = uf_pipeline::train::run(&job)?;
                println!("{}", uf_pipeline::train::summary(&m));
                res.push(m);
            }
            stage2.push(res);
        }
    }
    let mean = |v: &[(f64, f64, f64, f64)], k: usize| v.iter().map(|r| [r.0, r.1, r.2, r.3][k]).sum::<f64>() / v.len().max(1) as f64;
    println!("\n| row | AbsRel | order violations | flicker | wall s |\n|---|---|---|---|---|");
    let n = init_rows.len().max(1) as f64;
    println!(
        "| affine init | {:.4} | {:.2}% | {:.4} | - |",
        init_rows.iter().map(|r| r.0).sum::<f64>() / n,
        100.0 * init_rows.iter().map(|r| r.1).sum::<f64>() / n,
        init_rows.iter().map(|r| r.2).sum::<f64>() / n
    );
    let labels = [
        "(a) per-frame MAtCha",
        "(b) shared field + time embedding",
        "(c) shared field + residual weights",
        "(d) (c) + L_order",
        "(e) (d) + L_ssi (full)",
    ];
    for (ri, l) in labels.iter().enumerate() {
        println!(
            "| {l} | {:.4} | {:.2}% | {:.4} | {:.0} |",
            mean(&table[ri], 0),
            100.0 * mean(&table[ri], 1),
            mean(&table[ri], 2),
            mean(&table[ri], 3)
        );
    }
    if !stage2.is_empty() {
        println!("\n| Stage 2 variant | held-out cams PSNR | SSIM | depth AbsRel | held-out frames PSNR | train views PSNR | splats | ms/iter |\n|---|---|---|---|---|---|---|---|");
        for (k, (_, l)) in uf_io::layout::VARIANTS.iter().enumerate() {
            let m = stage2.len() as f64;
            let avg = |f: &dyn Fn(&uf_recon::eval::TrainMetrics) -> f64| stage2.iter().map(|r| f(&r[k])).sum::<f64>() / m;
            println!(
                "| {l} | {:.2} | {:.3} | {:.4} | {} | {:.2} | {:.0} | {:.0} |",
                avg(&|r| r.novel_view.psnr),
                avg(&|r| r.novel_view.ssim),
                avg(&|r| r.novel_view.depth_abs_rel.unwrap_or(f64::NAN)),
                if stage2[0][k].novel_time.is_some() {
                    format!("{:.2}", avg(&|r| r.novel_time.as_ref().map(|m| m.psnr).unwrap_or(f64::NAN)))
                } else {
                    "-".into()
                },
                avg(&|r| r.train_views.psnr),
                avg(&|r| r.splats as f64),
                avg(&|r| r.ms_per_iter)
            );
        }
    }
    Ok(())
}
