//! `unifusion align`: Stage 1, unified spatio-temporal depth alignment; the arguments become a
//! `uf_pipeline::align::AlignJob`.

use anyhow::{bail, Result};
use std::path::PathBuf;
use uf_align::{config::PRESETS, AlignConfig};
use uf_pipeline::align::AlignJob;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    scene: PathBuf,
    /// Output directory (depth/, confidence/, points/, metrics.json).
    #[arg(long)]
    out: PathBuf,
    /// fast (default: measured best on the bench quality suite, docs/BENCHMARKS.md session 12),
    /// paper (the paper's numbers), official (the public code's), ablation-a ... ablation-e.
    #[arg(long, default_value = uf_align::config::DEFAULT_PRESET)]
    preset: String,
    /// TOML file of config overrides (field names as in metrics.json "config").
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
    /// Continue from <out>/checkpoint.bin when it exists (written every checkpoint_every
    /// iterations, atomically).
    #[arg(long)]
    resume: bool,
    /// Write into an --out that holds another run's output or other files (ours may replace
    /// theirs).
    #[arg(long)]
    force: bool,
    /// Also write the alignment as a rerun recording (cameras, images, depth before and after,
    /// confidence, point clouds per frame, loss curves) with `unifusion-rerun`
    /// (tools/rerun-export: `cargo install --path tools/rerun-export`).
    #[arg(long)]
    rerun: Option<PathBuf>,
}

/// Config fields settable by flag. Declared once: each field's serde name is the
/// `AlignConfig` field it sets (which rejects unknown names), and the flags given are laid over
/// the preset and `--config` as one more TOML table.
#[derive(clap::Args, serde::Serialize, Default)]
pub struct Overrides {
    /// Iterations (paper eq. 12's optimisation length).
    #[arg(long)]
    #[serde(rename = "iterations", skip_serializing_if = "Option::is_none")]
    iters: Option<usize>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    frames_per_iter: Option<usize>,
    /// ResField residual rank R (paper eq. 7).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    rank: Option<usize>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    w_order: Option<f64>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    w_ssi: Option<f64>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    w_match: Option<f64>,
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    w_struct: Option<f64>,
}

/// `unifusion-rerun` beside this binary or on PATH.
fn rerun_tool() -> Option<PathBuf> {
    let name = format!("unifusion-rerun{}", std::env::consts::EXE_SUFFIX);
    let beside = std::env::current_exe().ok().and_then(|e| e.parent().map(|d| d.join(&name))).filter(|p| p.is_file());
    beside.or_else(|| uf_io::programs::on_path("unifusion-rerun"))
}

/// The preset, the `--config` overrides over it, then the flags (validated by the job).
pub fn config_from(a: &Args) -> Result<AlignConfig> {
    // The camera count picks the preset's camera-dependent defaults; an unreadable scene is
    // reported by the job itself, with its file named.
    let cameras = uf_io::Scene::train_cameras(&a.scene).unwrap_or(0);
    let Some(mut cfg) = AlignConfig::preset_for(&a.preset, cameras) else {
        bail!("unknown preset '{}' (one of {})", a.preset, PRESETS.join(", "))
    };
    if let Some(p) = &a.config {
        let text = uf_io::limits::read_text(p)?;
        cfg = cfg.with_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    let flags = toml::to_string(&a.overrides)?;
    cfg = cfg.with_toml(&flags).map_err(|e| anyhow::anyhow!("flags: {e}"))?;
    Ok(cfg)
}

pub fn run(a: Args) -> Result<()> {
    let config = config_from(&a)?;
    let rerun = match &a.rerun {
        Some(r) => {
            uf_io::limits::output_outside(r, &a.scene, "input")?;
            let Some(tool) = rerun_tool() else {
                bail!("--rerun needs unifusion-rerun on PATH or beside this binary (cargo install --path tools/rerun-export)");
            };
            Some((tool, r.clone()))
        }
        None => None,
    };
    let job = AlignJob {
        scene: a.scene.clone(),
        out: a.out.clone(),
        config,
        preset: a.preset.clone(),
        resume: a.resume,
        force: a.force,
        config_file: a.config.clone(),
    };
    let o = uf_pipeline::align::run(&job)?;
    if let Some((tool, rrd)) = &rerun {
        let st = std::process::Command::new(tool).arg("--scene").arg(&a.scene).arg("--align").arg(&a.out).arg("--out").arg(rrd).status();
        match st {
            Ok(s) if s.success() => {}
            Ok(s) => bail!("{}: {} exited with {s} (the alignment outputs are written)", rrd.display(), tool.display()),
            Err(e) => bail!("{}: cannot run {}: {e} (the alignment outputs are written)", rrd.display(), tool.display()),
        }
    }
    uf_pipeline::align::summary(&o, &a.out).iter().for_each(|l| println!("{l}"));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every flag names a config field: all flags given land in the config, none is rejected.
    #[test]
    fn every_override_flag_sets_its_config_field() {
        let o = Overrides {
            iters: Some(11),
            seed: Some(3),
            frames_per_iter: Some(2),
            rank: Some(4),
            w_order: Some(0.5),
            w_ssi: Some(0.25),
            w_match: Some(0.125),
            w_struct: Some(2.0),
        };
        let base = AlignConfig::default();
        let c = base.with_toml(&toml::to_string(&o).unwrap()).unwrap();
        assert_eq!((c.iterations, c.seed, c.frames_per_iter, c.rank), (11, 3, 2, 4));
        assert_eq!((c.w_order, c.w_ssi, c.w_match, c.w_struct), (0.5, 0.25, 0.125, 2.0));
        assert_eq!(base.with_toml(&toml::to_string(&Overrides::default()).unwrap()).unwrap(), base);
    }

    /// The preset follows the scene's training cameras (`AlignConfig::preset_for`); a config
    /// file still wins, and a scene that does not read gets the preset as named.
    #[test]
    fn the_fast_preset_takes_its_affine_slope_by_the_camera_count() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            a: Args,
        }
        let dir = tempfile::tempdir().unwrap();
        let cfg = |scene: &std::path::Path, extra: &[&str]| {
            let base = ["x", "--scene", scene.to_str().unwrap(), "--out", "o"];
            config_from(&Cli::parse_from(base.iter().chain(extra).copied()).a).unwrap()
        };
        let four = crate::test_scene::with_train_cameras(&dir.path().join("4"), 4);
        let six = crate::test_scene::with_train_cameras(&dir.path().join("6"), 6);
        assert!(cfg(&four, &[]).init_rma);
        assert!(!cfg(&six, &[]).init_rma);
        assert!(cfg(&dir.path().join("missing"), &[]).init_rma);
        assert_eq!(cfg(&six, &["--preset", "paper"]), AlignConfig::preset("paper").unwrap());
        let c = dir.path().join("c.toml");
        std::fs::write(&c, "init_rma = true\n").unwrap();
        assert!(cfg(&six, &["--config", c.to_str().unwrap()]).init_rma);
    }
}
