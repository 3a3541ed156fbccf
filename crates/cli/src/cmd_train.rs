//! `unifusion train`: Stage 2 (the model directory, its test renders and metrics.json); the
//! arguments become a `uf_pipeline::train::TrainJob`.

use anyhow::Result;
use std::path::PathBuf;
use uf_pipeline::train::{Background, TrainJob};
use uf_recon::TrainConfig;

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
    #[arg(long, default_value = "black", value_parser = Background::NAMES)]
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

/// The job the arguments describe: the preset, the `--config` overrides over it, then the flags.
pub fn job(a: &TrainArgs) -> Result<TrainJob> {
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
    Ok(TrainJob {
        scene: a.scene.clone(),
        depth: (a.depth != "none").then(|| PathBuf::from(&a.depth)),
        out: a.out.clone(),
        config: cfg,
        background: Background::parse(&a.background).expect("clap checked the name"),
        resume: a.resume,
        force: a.force,
        config_file: a.config.clone(),
    })
}

pub fn run(a: &TrainArgs) -> Result<()> {
    let m = uf_pipeline::train::run(&job(a)?)?;
    println!("{}", uf_pipeline::train::summary(&m));
    Ok(())
}
