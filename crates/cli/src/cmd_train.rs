//! `unifusion train`: Stage 2 (the model directory, its test renders and metrics.json).

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use uf_recon::eval::{render_and_score, SplitMetrics};
use uf_recon::model_io::{self, Model};
use uf_recon::{train, DepthSource, TrainConfig};

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(long)]
    pub scene: PathBuf,
    /// Stage 1 output directory, or `none` (the paper's Def-2DGS baseline).
    #[arg(long)]
    pub depth: String,
    #[arg(long)]
    pub out: PathBuf,
    /// Training length: fast, default or full (2DGS's 30,000 iterations); density control,
    /// SH and normal schedules scale with it. `--iters` overrides the length.
    #[arg(long, value_enum)]
    pub schedule: Option<uf_recon::ScheduleName>,
    #[arg(long)]
    pub iters: Option<usize>,
    /// Hold out frames with index % N == 1 (the paper's Ego-Exo4D protocol uses 3).
    #[arg(long)]
    pub holdout_frame_stride: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Named training configuration: `default` (measured best on sparse-camera scenes,
    /// docs/BENCHMARKS.md), `dense` (many views of one object, e.g. NeRF-synthetic) or
    /// `official` / `paper` (the public 2DGS / 4DGaussians configuration, 30,000 iterations).
    #[arg(long, default_value = "default", value_parser = uf_recon::config::PRESETS)]
    pub preset: String,
    /// TOML overrides of the training config (over the preset).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Background colour: black, white, or the mean colour of the training images (`mean`: what
    /// no training view saw, e.g. a ceiling above every camera, then renders as the scene's average
    /// colour instead of black).
    #[arg(long, default_value = "black", value_parser = ["white", "black", "mean"])]
    pub background: String,
    /// With aligned depth: the paper's single canonical-time initialisation instead of our
    /// per-frame surfels for moving parts (`dynamic_splats = false`).
    #[arg(long)]
    pub canonical_init: bool,
    /// Continue from <out>/checkpoint.bin when it exists.
    #[arg(long)]
    pub resume: bool,
    /// Write into an --out that holds another run's output or other files (ours may replace
    /// theirs).
    #[arg(long)]
    pub force: bool,
}

#[derive(Clone, serde::Serialize)]
pub struct TrainReport {
    pub seconds: f64,
    pub ms_per_iter: f64,
    pub splats: usize,
    /// Splats at the start and what each density-control round did (iteration, counts).
    pub initial_splats: usize,
    pub density_rounds: Vec<(usize, uf_recon::density::Round)>,
    pub novel_view: SplitMetrics,
    pub novel_time: Option<SplitMetrics>,
    pub train_views: SplitMetrics,
}

/// Mean colour of the training cameras' images at the training frames.
fn mean_colour(scene: &uf_io::Scene, frames: &[usize]) -> Result<[f64; 3]> {
    let mut sum = [0.0f64; 3];
    let mut n = 0usize;
    for c in scene.train_indices() {
        for &f in frames {
            for p in scene.image(c, f)?.data.chunks(3) {
                (0..3).for_each(|k| sum[k] += p[k] as f64);
                n += 1;
            }
        }
    }
    Ok(sum.map(|v| v / n.max(1) as f64))
}

pub fn run_train(a: &TrainArgs) -> Result<TrainReport> {
    let mut cfg = TrainConfig::preset(&a.preset).ok_or_else(|| anyhow::anyhow!("unknown preset {}", a.preset))?;
    if let Some(p) = &a.config {
        let text = uf_io::limits::read_text(p)?;
        cfg = TrainConfig::from_toml_over(&cfg, &text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    if let Some(s) = a.schedule {
        cfg.iterations = s.iterations();
    }
    if let Some(v) = a.iters {
        cfg.iterations = v;
    }
    if let Some(v) = a.holdout_frame_stride {
        cfg.holdout_frame_stride = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if a.canonical_init {
        cfg.dynamic_splats = false;
    }
    if cfg.iterations == 0 {
        bail!("--iters must be positive");
    }
    if let Err(e) = cfg.validate() {
        match &a.config {
            Some(p) => bail!("{}: {e}", p.display()),
            None => bail!("{e}"),
        }
    }
    uf_io::limits::output_outside(&a.out, &a.scene, "scene directory")?;
    if a.depth != "none" {
        uf_io::limits::output_outside(&a.out, Path::new(&a.depth), "alignment output")?;
    }
    let scene = uf_io::Scene::open(&a.scene)?;
    cfg.background = match a.background.as_str() {
        "white" => [1.0; 3],
        "mean" => mean_colour(&scene, &uf_recon::train::train_frames(&cfg, scene.frames()))?,
        _ => [0.0; 3],
    };
    let depth_dir = PathBuf::from(&a.depth);
    let src = if a.depth == "none" {
        DepthSource::None
    } else {
        if !depth_dir.join("depth").is_dir() {
            bail!("{}: not an alignment output (no depth/ folder)", depth_dir.display());
        }
        DepthSource::Aligned(&depth_dir)
    };
    let t0 = std::time::Instant::now();
    let ckpt = a.out.join("checkpoint.bin");
    // What checkpoints are tied to (read back on --resume, written into each save).
    let fingerprint = scene.fingerprint();
    // The directory is this run's until it returns (lock, run.json; stale temporaries removed).
    let _claim = uf_io::run_dir::claim(&a.out, "train", &a.scene, fingerprint, a.force)?;
    let resume = if a.resume && ckpt.exists() {
        let t = uf_recon::Trainer::load_checkpoint(&ckpt, &cfg, fingerprint)?;
        eprintln!("resuming from {} at iteration {}", ckpt.display(), t.iter);
        Some(t)
    } else {
        None
    };
    let pb = crate::progress::bar(cfg.iterations as u64, "train");
    let mut ckpt_err = None;
    let tr = train(
        &scene,
        src,
        &cfg,
        resume,
        &mut |it, loss, n| {
            pb.set_position(it as u64);
            if it % 10 == 0 {
                pb.set_message(format!("loss {loss:.4}, {n} splats"));
            }
        },
        &mut |t| {
            if let Err(e) = t.save_checkpoint(&ckpt, fingerprint) {
                ckpt_err.get_or_insert(e);
            }
        },
    )?;
    pb.finish_and_clear();
    // A checkpoint that could not be written (disk full, quota) costs the ability to resume,
    // never the finished run: warn and write the outputs.
    if let Some(e) = ckpt_err {
        eprintln!("warning: {e} (no checkpoint was kept; the finished run's outputs are written)");
    }
    let secs = t0.elapsed().as_secs_f64();
    model_io::save(&tr, scene.frames(), &a.out)?;
    let _ = std::fs::remove_file(&ckpt);
    let model = Model::load(&a.out)?;
    let frames = scene.frames();
    let test_pairs: Vec<(usize, usize)> =
        scene.split_indices(uf_geom::Split::Test).into_iter().flat_map(|c| (0..frames).map(move |f| (c, f))).collect();
    let train_frames = uf_recon::train::train_frames(&cfg, frames);
    let held: Vec<(usize, usize)> = scene
        .train_indices()
        .into_iter()
        .flat_map(|c| (0..frames).filter(|f| !train_frames.contains(f)).map(move |f| (c, f)))
        .collect::<Vec<_>>();
    let train_pairs: Vec<(usize, usize)> =
        scene.train_indices().into_iter().flat_map(|c| train_frames.iter().map(move |&f| (c, f))).collect();
    let rep = TrainReport {
        seconds: secs,
        ms_per_iter: 1e3 * secs / tr.iter.max(1) as f64,
        splats: tr.gauss.len(),
        initial_splats: tr.initial_splats,
        density_rounds: tr.rounds.clone(),
        novel_view: render_and_score(&scene, &model, &test_pairs, cfg.background, Some(&a.out.join("renders/test")))?,
        novel_time: if held.is_empty() { None } else { Some(render_and_score(&scene, &model, &held, cfg.background, None)?) },
        train_views: render_and_score(&scene, &model, &train_pairs, cfg.background, None)?,
    };
    uf_io::atomic::write_json(&a.out.join("metrics.json"), &rep)?;
    if tr.capped() > 0 {
        eprintln!("warning: the memory guard (max_splats = {}) left {} densification candidates out", cfg.max_splats, tr.capped());
    }
    println!(
        "trained {} splats in {secs:.1} s ({:.0} ms/iter); held-out cameras: PSNR {:.2} SSIM {:.3} depth AbsRel {}; train views PSNR {:.2}",
        rep.splats,
        rep.ms_per_iter,
        rep.novel_view.psnr,
        rep.novel_view.ssim,
        rep.novel_view.depth_abs_rel.map(|v| format!("{v:.4}")).unwrap_or("n/a".into()),
        rep.train_views.psnr
    );
    Ok(rep)
}
