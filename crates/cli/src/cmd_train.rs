//! `unifusion train`: Stage 2 (the model directory, its test renders and metrics.json); the
//! arguments become a `uf_pipeline::train::TrainJob`.

use anyhow::Result;
use std::path::PathBuf;
use uf_pipeline::train::{Background, TrainJob};
use uf_recon::TrainConfig;

/// Config fields settable by flag. Declared once: each field's serde name is the `TrainConfig`
/// field it sets (which rejects unknown names), and the flags given are laid over the preset,
/// `--config` and `--schedule` as one more TOML table.
#[derive(clap::Args, serde::Serialize, Default)]
pub struct Overrides {
    /// Iterations (over --schedule's length).
    #[arg(long)]
    #[serde(rename = "iterations", skip_serializing_if = "Option::is_none")]
    pub iters: Option<usize>,
    /// Hold out frames with index % N == 1 (the paper's Ego-Exo4D protocol uses 3).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub holdout_frame_stride: Option<usize>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(long)]
    pub scene: PathBuf,
    /// Stage 1 output directory, or `none` (the paper's Def-2DGS baseline).
    #[arg(long)]
    pub depth: String,
    #[arg(long)]
    pub out: PathBuf,
    /// Training length: fast (1,500 iterations), default or full (2DGS's 30,000); density
    /// control, SH and normal schedules scale with it. `default`, also what a run gets when
    /// neither this, `--iters`, the `--config` file nor the preset sets a length: 5,000
    /// iterations, or 120 per training camera on a capture with many, up to 12,000.
    /// `--iters` overrides the length.
    #[arg(long, value_enum)]
    pub schedule: Option<uf_recon::ScheduleName>,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Named training configuration: `default` (measured best on sparse-camera scenes,
    /// docs/BENCHMARKS.md), `dense` (renders of many views of one object, e.g. NeRF-synthetic)
    /// or `official` / `paper` (the public 2DGS / 4DGaussians configuration, 30,000
    /// iterations). Without it: `dense` for a scene with more than 41 training cameras, else
    /// `default`.
    #[arg(long, value_parser = uf_recon::config::PRESETS)]
    pub preset: Option<String>,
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
    /// Score the model on the held-out cameras (and frames) at these iterations while it
    /// trains, e.g. 1000,3000,7000 (3DGS's --test_iterations): printed as it goes and kept in
    /// metrics.json as `test_curve`, with the training time and splat count at each.
    #[arg(long, value_delimiter = ',')]
    pub test_iterations: Vec<usize>,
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
    // The training-camera count the preset and the length follow, from scene.json alone; a
    // scene that does not read counts 0 here and gets its error from the run.
    let cameras = if a.preset.is_none() || a.overrides.iters.is_none() { uf_io::Scene::train_cameras(&a.scene).unwrap_or(0) } else { 0 };
    let preset = match &a.preset {
        Some(p) => p.as_str(),
        None => {
            let p = TrainConfig::preset_for(cameras);
            if p != "default" {
                eprintln!("no --preset: {p}, for {cameras} training cameras (--preset default for the sparse-camera settings)");
            }
            p
        }
    };
    let mut cfg = TrainConfig::preset(preset).ok_or_else(|| anyhow::anyhow!("unknown preset {preset}"))?;
    // Whether the preset or the config file names a length (the `official` preset's 30,000).
    let mut length_given = cfg.iterations != TrainConfig::default().iterations;
    if let Some(p) = &a.config {
        let text = uf_io::limits::read_text(p)?;
        cfg = TrainConfig::from_toml_over(&cfg, &text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        length_given |= text.parse::<toml::Table>().is_ok_and(|t| t.contains_key("iterations"));
    }
    cfg = TrainConfig::from_toml_over(&cfg, &toml::to_string(&a.overrides)?).map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    // A named length, or `default` when nothing names one, for the scene's cameras; --iters wins.
    let schedule = a.schedule.or((!length_given).then_some(uf_recon::ScheduleName::Default));
    if let (None, Some(s)) = (a.overrides.iters, schedule) {
        cfg.iterations = s.iterations_for(cameras);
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
        test_iterations: a.test_iterations.clone(),
    })
}

pub fn run(a: &TrainArgs) -> Result<()> {
    let m = uf_pipeline::train::run(&job(a)?)?;
    println!("{}", uf_pipeline::train::summary(&m));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every flag names a config field: all flags given land in the config, none is rejected.
    #[test]
    fn every_override_flag_sets_its_config_field() {
        let o = Overrides { iters: Some(123), holdout_frame_stride: Some(5), seed: Some(9) };
        let c = TrainConfig::from_toml_over(&TrainConfig::default(), &toml::to_string(&o).unwrap()).unwrap();
        assert_eq!((c.iterations, c.holdout_frame_stride, c.seed), (123, 5, 9));
        let none = TrainConfig::from_toml_over(&TrainConfig::default(), &toml::to_string(&Overrides::default()).unwrap()).unwrap();
        assert_eq!(toml::to_string(&none).unwrap(), toml::to_string(&TrainConfig::default()).unwrap());
    }

    fn args(extra: &[&str]) -> TrainArgs {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            t: TrainArgs,
        }
        let base = ["x", "--scene", "s", "--depth", "none", "--out", "o"];
        Cli::parse_from(base.iter().chain(extra).copied()).t
    }

    /// Only a run that names no length gets the default schedule by camera count; a named
    /// schedule is resolved the same way; --iters, the config file and a preset's length win.
    #[test]
    fn the_length_comes_from_the_flags_the_config_or_the_camera_count() {
        let dir = tempfile::tempdir().unwrap();
        let scene = crate::test_scene::with_train_cameras(dir.path(), 100);
        let on = |extra: &[&str]| {
            let mut a = args(extra);
            a.scene = scene.clone();
            job(&a).unwrap().config
        };
        // 100 cameras: the default schedule's longest length and the dense preset.
        assert_eq!(on(&[]).iterations, 12_000);
        assert_eq!(on(&[]).lambda_dssim, TrainConfig::preset("dense").unwrap().lambda_dssim);
        assert_eq!(on(&["--preset", "default"]).iterations, 12_000);
        // A scene that does not read counts 0: 5,000.
        assert_eq!(job(&args(&[])).unwrap().config.iterations, 5_000);
        assert_eq!(on(&["--schedule", "fast"]).iterations, 1_500);
        assert_eq!(on(&["--schedule", "fast", "--iters", "77"]).iterations, 77);
        assert_eq!(on(&["--preset", "official"]).iterations, 30_000);
        let c = dir.path().join("c.toml");
        std::fs::write(&c, "iterations = 900\n").unwrap();
        assert_eq!(on(&["--config", c.to_str().unwrap()]).iterations, 900);
        std::fs::write(&c, "lambda_dssim = 0.3\n").unwrap();
        assert_eq!(on(&["--config", c.to_str().unwrap()]).iterations, 12_000);
    }
}
