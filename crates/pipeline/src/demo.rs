//! The whole pipeline on the built-in default scene: synth, Stage 1, the three Stage 2
//! variants (issue 16), report — one function per stage with typed inputs.

use crate::align::AlignJob;
use crate::train::Background;
use anyhow::{anyhow, Result};
use std::path::PathBuf;
use uf_io::layout::{RunDir, VARIANTS};
use uf_recon::eval::TrainMetrics;

pub struct DemoJob {
    pub out: PathBuf,
    /// Stage 1 preset.
    pub align_preset: String,
    /// Stage 2 iterations per model.
    pub train_iters: usize,
    /// A tiny scene and a few iterations (seconds; used by the tests).
    pub quick: bool,
}

/// Each variant's label and metrics, in the order of [`VARIANTS`].
pub struct DemoOutcome {
    pub variants: Vec<(&'static str, TrainMetrics)>,
    pub report: PathBuf,
    pub seconds: f64,
}

pub fn run(job: &DemoJob) -> Result<DemoOutcome> {
    let t0 = std::time::Instant::now();
    let run = RunDir::new(&job.out);
    let scene = run.scene();
    eprintln!("[1/4] synth -> {}", scene.display());
    let synth = uf_synth::SynthConfig::preset(if job.quick { "tiny" } else { "default" }).expect("built-in preset");
    let written = crate::synth::run(&synth, &scene)?;
    println!("{}", crate::synth::summary(&written, &synth, &scene));
    eprintln!("[2/4] align ({})", job.align_preset);
    let mut config = uf_align::AlignConfig::preset_for(&job.align_preset, uf_io::Scene::train_cameras(&scene)?)
        .ok_or_else(|| anyhow!("unknown preset '{}' (one of {})", job.align_preset, uf_align::config::PRESETS.join(", ")))?;
    if job.quick {
        config.iterations = 20;
    }
    let align = run.align().root;
    // The demo owns its output tree: a rerun (another seed, scene or version) replaces it.
    let o = crate::align::run(&AlignJob {
        scene: scene.clone(),
        out: align.clone(),
        config,
        preset: job.align_preset.clone(),
        resume: false,
        force: true,
        config_file: None,
    })?;
    crate::align::summary(&o, &align).iter().for_each(|l| println!("{l}"));
    eprintln!("[3/4] train: (1) Def-2DGS without depth, (2) + aligned depth with the canonical init, (3) + per-frame surfels");
    let mut variants = Vec::new();
    for (k, &(dir, label)) in VARIANTS.iter().enumerate() {
        let mut config = uf_recon::TrainConfig::preset("default").expect("built-in preset");
        config.iterations = if job.quick { 30 } else { job.train_iters };
        // What no training camera saw (the ceiling above them all) renders in the training
        // images' mean colour rather than black.
        let m = crate::train::run(&crate::train::variant_job(k, &scene, &align, run.model(dir).root, config, Background::Mean, true))?;
        println!("{}", crate::train::summary(&m));
        variants.push((label, m));
    }
    eprintln!("[4/4] report");
    let report = run.report();
    crate::report::write_report(&job.out, &report)?;
    Ok(DemoOutcome { variants, report, seconds: t0.elapsed().as_secs_f64() })
}
