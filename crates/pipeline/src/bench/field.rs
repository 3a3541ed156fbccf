//! One Stage 1 field training step (encodings, MLP with ResField residuals, Adam) at the paper
//! preset's sizes, timed per point count, beside the PyTorch peer (bench/field_torch.py) run in
//! the same session, and resident on the `--device` GPU when one is open (issue 22).

use super::{gemm_peak, gemm_shapes, median};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use std::time::Instant;
use uf_field::encoding::EncodingScratch;
use uf_field::{Adam, AdamConfig, Grid1D, Mlp, MlpCache, MultiGrid2D, ResFieldConfig, Schedule};

pub struct FieldBench {
    /// Point counts to time.
    pub points: Vec<usize>,
    /// Timed steps per count (after 2 warm-up steps).
    pub steps: usize,
    /// Run the PyTorch peer when python3 can import torch.
    pub peer: bool,
}

/// Frames the points are split over (each frame its own ResField weights).
const FRAMES: usize = 2;

/// The field of a 160x120 view with the paper preset's sizes (MAtCha's 4 grid levels x 8
/// channels, UniFusion's 60 depth bins, the 3 x 64 MLP, rank-8 ResField). The residuals sit on
/// the two 64 x 64 layers as in bench/field_torch.py, the peer, whose shapes are fixed.
struct Field {
    grid: MultiGrid2D<f32>,
    zgrid: Grid1D<f32>,
    mlp: Mlp<f32>,
    adam: AdamConfig,
    /// Whether the peer measures these shapes.
    peer_shapes: bool,
}

impl Field {
    fn paper(rng: &mut impl Rng) -> Field {
        let pc = uf_align::AlignConfig::preset("paper").expect("built-in preset");
        let (w, h) = (160.0, 120.0);
        let sizes: Vec<(usize, usize)> = pc.grid_levels.iter().map(|s: &f64| ((s * w) as usize, (s * h) as usize)).collect();
        let grid = MultiGrid2D::new(&sizes, pc.grid_channels, 1e-4, rng);
        let width = grid.n_out();
        let zgrid = Grid1D::new(pc.depth_bins, width, 1e-4, rng);
        let dims: Vec<usize> = std::iter::once(width).chain(pc.hidden.iter().copied()).chain([1]).collect();
        let cfg = ResFieldConfig { rank: pc.rank, frames: FRAMES, layers: (1..dims.len() - 2).collect() };
        let mlp = Mlp::new(&dims, Some(&cfg), rng);
        let adam = AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: pc.adam_eps,
            lr: vec![pc.lr_mlp, pc.lr_encoding],
            schedule: vec![Schedule::Constant; 2],
        };
        let peer_shapes = dims == [32, 64, 64, 64, 1] && pc.rank == 8 && pc.depth_bins == 60;
        Field { grid, zgrid, mlp, adam, peer_shapes }
    }
}

/// Median seconds of one step's parts over the timed steps.
struct StepTimes {
    total: f64,
    mlp: f64,
    encodings: f64,
    adam: f64,
}

/// Times `steps` training steps (after 2 warm-up steps) on `n` random points with an L2 loss.
fn time_steps(f: &mut Field, n: usize, steps: usize, rng: &mut impl Rng) -> StepTimes {
    let width = f.grid.n_out();
    let uv: Vec<f32> = (0..2 * n).map(|_| rng.gen()).collect();
    let u: Vec<f32> = (0..n).map(|_| rng.gen()).collect();
    let target: Vec<f32> = (0..n).map(|_| rng.gen::<f32>() - 0.5).collect();
    let mut feat = vec![0.0f32; n * width];
    let mut dfeat = vec![0.0f32; n * width];
    let mut dy = vec![0.0f32; n];
    let mut cache = MlpCache::default();
    let mut scratch = EncodingScratch::default();
    let mut g = f.mlp.zero_grad();
    let mut gg = vec![0.0f32; f.grid.data.len()];
    let mut gz = vec![0.0f32; f.zgrid.data.len()];
    let mut adam = Adam::new(f.adam.clone());
    let (mut totals, mut mlps, mut encs, mut adams) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for it in 0..steps + 2 {
        let t0 = Instant::now();
        uf_field::encoding::forward(&f.grid, &f.zgrid, &uv, &u, &mut feat);
        let t_enc = t0.elapsed().as_secs_f64();
        g.zero();
        gg.iter_mut().for_each(|v| *v = 0.0);
        gz.iter_mut().for_each(|v| *v = 0.0);
        let per = n / FRAMES;
        let mut tm = 0.0;
        for fr in 0..FRAMES {
            let r = fr * per..if fr + 1 == FRAMES { n } else { (fr + 1) * per };
            let x = &feat[r.start * width..r.end * width];
            let tm0 = Instant::now();
            let y = f.mlp.forward(x, r.len(), fr, &mut cache);
            for (i, d) in dy[r.clone()].iter_mut().enumerate() {
                *d = 2.0 * (y[i] - target[r.start + i]) / n as f32;
            }
            f.mlp.backward(x, &dy[r.clone()], &mut cache, &mut g, Some(&mut dfeat[r.start * width..r.end * width]));
            tm += tm0.elapsed().as_secs_f64();
        }
        let t1 = Instant::now();
        uf_field::encoding::backward(&f.grid, &f.zgrid, &uv, &u, &dfeat, &mut gg, &mut gz, &mut scratch);
        let t_enc_back = t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let mut ts = f.mlp.tensors(&g);
        ts.push((&mut f.grid.data, &gg, 1));
        ts.push((&mut f.zgrid.data, &gz, 1));
        adam.update(&mut ts, 1.0);
        if it >= 2 {
            totals.push(t0.elapsed().as_secs_f64());
            mlps.push(tm);
            encs.push(t_enc + t_enc_back);
            adams.push(t2.elapsed().as_secs_f64());
        }
    }
    StepTimes { total: median(totals), mlp: median(mlps), encodings: median(encs), adam: median(adams) }
}

/// The same step resident on the device (`uf_field::gpu::DeviceField`): median seconds over
/// `steps` timed steps after 2 warm-up steps, each waited for.
fn time_device_steps(
    f: &Field,
    k: &std::sync::Arc<uf_field::gpu::FieldKernels>,
    n: usize,
    steps: usize,
    rng: &mut impl Rng,
) -> Result<f64> {
    let e = anyhow::Error::msg;
    let mut dev = uf_field::gpu::DeviceField::new(k.clone(), &f.grid, &f.zgrid, &f.mlp).map_err(e)?;
    let per = n / FRAMES;
    let batches = (0..FRAMES)
        .map(|fr| {
            let m = if fr + 1 == FRAMES { n - fr * per } else { per };
            let uv: Vec<f32> = (0..2 * m).map(|_| rng.gen()).collect();
            let u: Vec<f32> = (0..m).map(|_| rng.gen()).collect();
            let t: Vec<f32> = (0..m).map(|_| rng.gen::<f32>() - 0.5).collect();
            dev.batch(fr, &uv, &u, &t)
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(e)?;
    let lr = (f.adam.lr[0], f.adam.lr[1]);
    let mut times = Vec::new();
    for it in 0..steps + 2 {
        let t0 = Instant::now();
        dev.step(&batches, lr.0, lr.1, (f.adam.beta1, f.adam.beta2), f.adam.eps).map_err(e)?;
        k.gpu.wait().map_err(e)?;
        if it >= 2 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    Ok(median(times))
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

/// Prints the GEMM peak and shapes, then one line per point count, then the peer's ratio.
pub fn run(b: &FieldBench) -> Result<()> {
    let gpu = uf_splat::fast::gpu::current().map(|r| r.gpu.clone());
    let kernels = match &gpu {
        Some(g) => Some(std::sync::Arc::new(uf_field::gpu::FieldKernels::new(g.clone()).map_err(anyhow::Error::msg)?)),
        None => None,
    };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let mut field = Field::paper(&mut rng);
    let peak = gemm_peak();
    println!("bench field: threads={} gemm_peak_gflops={peak:.1} (matrixmultiply, 512^3 per thread)", rayon::current_num_threads());
    gemm_shapes();
    let mut ours = Vec::new();
    for &n in &b.points {
        let t = time_steps(&mut field, n, b.steps, &mut rng);
        let ms = 1e3 * t.total;
        let gflops = field.mlp.flops_per_point() * n as f64 / t.mlp / 1e9;
        println!(
            "field points={n} frames={FRAMES} ms_per_step={ms:.2} mlp_ms={:.2} encodings_ms={:.2} adam_ms={:.2} mlp_gflops={gflops:.1} ({:.0}% of gemm peak)",
            1e3 * t.mlp,
            1e3 * t.encodings,
            1e3 * t.adam,
            100.0 * gflops / peak
        );
        ours.push((n, ms));
        if let Some(k) = &kernels {
            let dev = 1e3 * time_device_steps(&field, k, n, b.steps, &mut rng)?;
            println!("field points={n} frames={FRAMES} device={} ms_per_step={dev:.2} cpu_over_device={:.2}x", k.gpu.name, ms / dev);
        }
    }
    if !b.peer {
        return Ok(());
    }
    if !field.peer_shapes {
        println!("peer torch skipped: the paper preset's field shapes differ from bench/field_torch.py's");
        return Ok(());
    }
    match torch_peer(&b.points) {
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
