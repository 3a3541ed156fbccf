//! `unifusion synth`: the ground-truth benchmark generator.

use anyhow::{bail, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output scene directory.
    #[arg(long)]
    out: PathBuf,
    /// Size preset: tiny (tests), small, default (4 + 4 cameras, 24 frames, 160x120).
    #[arg(long, default_value = "default")]
    preset: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training cameras on the ring (360/n degrees apart).
    #[arg(long)]
    cams: Option<usize>,
    /// Held-out cameras between the training cameras.
    #[arg(long)]
    test_cams: Option<usize>,
    #[arg(long)]
    frames: Option<usize>,
    #[arg(long)]
    width: Option<usize>,
    #[arg(long)]
    height: Option<usize>,
    /// easy, medium or hard: how far the simulated prior and reference are from the truth.
    #[arg(long, default_value = "medium")]
    difficulty: String,
    /// Add a skinned, textured glTF actor walking across the room (e.g. Fox.glb).
    #[arg(long)]
    actor_gltf: Option<PathBuf>,
    /// Leave out the built-in articulated figure.
    #[arg(long)]
    no_figure: bool,
    /// Extra error families of the simulated monocular prior (comma separated): scale
    /// (spatially varying), bleed (depth edges), drift (over time), dynamic (moving parts).
    #[arg(long, value_delimiter = ',')]
    prior_errors: Vec<String>,
}

pub fn run(a: Args) -> Result<()> {
    let Some(mut cfg) = uf_synth::SynthConfig::preset(&a.preset) else { bail!("unknown preset '{}' (tiny, small, default)", a.preset) };
    cfg.seed = a.seed;
    cfg.cams = a.cams.unwrap_or(cfg.cams);
    cfg.test_cams = a.test_cams.unwrap_or(cfg.test_cams);
    cfg.frames = a.frames.unwrap_or(cfg.frames);
    cfg.width = a.width.unwrap_or(cfg.width);
    cfg.height = a.height.unwrap_or(cfg.height);
    cfg.difficulty = a.difficulty;
    cfg.figure = !a.no_figure;
    cfg.actor_gltf = a.actor_gltf;
    cfg.prior_errors = a.prior_errors;
    let t0 = std::time::Instant::now();
    let rep = uf_pipeline::synth::run(&cfg, &a.out)?;
    println!("{} in {:.1} s", uf_pipeline::synth::summary(&rep, &cfg, &a.out), t0.elapsed().as_secs_f64());
    Ok(())
}
