//! `unifusion align`: Stage 1, unified spatio-temporal depth alignment.

use anyhow::{bail, Result};
use std::path::PathBuf;
use uf_align::{config::PRESETS, AlignConfig, Problem, State};

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    scene: PathBuf,
    /// Output directory (depth/, confidence/, points/, metrics.json).
    #[arg(long)]
    out: PathBuf,
    /// paper (default), fast, official, ablation-a ... ablation-e.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// TOML file of config overrides (field names as in metrics.json "config").
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    iters: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    frames_per_iter: Option<usize>,
    #[arg(long)]
    rank: Option<usize>,
    #[arg(long)]
    w_order: Option<f64>,
    #[arg(long)]
    w_ssi: Option<f64>,
    #[arg(long)]
    w_match: Option<f64>,
    #[arg(long)]
    w_struct: Option<f64>,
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

/// `unifusion-rerun` beside this binary or on PATH.
fn rerun_tool() -> Option<PathBuf> {
    let name = format!("unifusion-rerun{}", std::env::consts::EXE_SUFFIX);
    let beside = std::env::current_exe().ok().and_then(|e| e.parent().map(|d| d.join(&name))).filter(|p| p.is_file());
    beside.or_else(|| uf_io::programs::on_path("unifusion-rerun"))
}

pub fn config_from(a: &Args) -> Result<AlignConfig> {
    let Some(mut cfg) = AlignConfig::preset(&a.preset) else { bail!("unknown preset '{}' (one of {})", a.preset, PRESETS.join(", ")) };
    if let Some(p) = &a.config {
        let text = uf_io::limits::read_text(p)?;
        cfg = cfg.with_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    if let Some(v) = a.iters {
        cfg.iterations = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if let Some(v) = a.frames_per_iter {
        cfg.frames_per_iter = v;
    }
    if let Some(v) = a.rank {
        cfg.rank = v;
    }
    for (dst, v) in
        [(&mut cfg.w_order, a.w_order), (&mut cfg.w_ssi, a.w_ssi), (&mut cfg.w_match, a.w_match), (&mut cfg.w_struct, a.w_struct)]
    {
        if let Some(v) = v {
            *dst = v;
        }
    }
    cfg.validate().map_err(|e| match &a.config {
        Some(p) => anyhow::anyhow!("{}: {e}", p.display()),
        None => anyhow::anyhow!("{e}"),
    })?;
    Ok(cfg)
}

pub fn run(a: Args) -> Result<()> {
    let cfg = config_from(&a)?;
    uf_io::limits::output_outside(&a.out, &a.scene, "scene directory")?;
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
    let scene = uf_io::Scene::open(&a.scene)?;
    let t0 = std::time::Instant::now();
    let problem = Problem::new(&scene, &cfg)?;
    for n in &problem.notes {
        eprintln!("note: {n}");
    }
    let ckpt = a.out.join("checkpoint.bin");
    // What checkpoints are tied to (read back on --resume, written into each save).
    let fingerprint = scene.fingerprint();
    // The directory is this run's until it returns (lock, run.json; stale temporaries removed).
    let _claim = uf_io::run_dir::claim(&a.out, "align", &a.scene, fingerprint, a.force)?;
    let mut state = if a.resume && ckpt.exists() {
        let s = State::load(&ckpt, &cfg, fingerprint)?;
        eprintln!("resuming from {} at iteration {}", ckpt.display(), s.iter);
        s
    } else {
        State::new(&problem)
    };
    let mut ckpt_err = None;
    let pb = crate::progress::bar(cfg.iterations as u64, "align");
    let run = state.run(
        &problem,
        &mut |s, lp| {
            pb.set_position(s.iter as u64);
            if s.iter % 10 == 0 {
                pb.set_message(format!("loss {:.4} (fit {:.3} order {:.4})", lp.total(), lp.fit, lp.order));
            }
        },
        &mut |s| {
            if let Err(e) = s.save(&ckpt, fingerprint) {
                ckpt_err.get_or_insert(e);
            }
        },
    );
    pb.finish_and_clear();
    run.map_err(|e| uf_io::Error::new(scene.root(), e))?;
    // A checkpoint that could not be written (disk full, quota) costs the ability to resume,
    // never the finished run: warn and write the outputs.
    if let Some(e) = ckpt_err {
        eprintln!("warning: {e} (no checkpoint was kept; the finished run's outputs are written)");
    }
    let secs = t0.elapsed().as_secs_f64();
    let w = uf_align::report::write_outputs(&scene, &problem, &state, &a.out, &a.preset, secs)?;
    if let Some((tool, rrd)) = &rerun {
        let st = std::process::Command::new(tool).arg("--scene").arg(&a.scene).arg("--align").arg(&a.out).arg("--out").arg(rrd).status();
        match st {
            Ok(s) if s.success() => {}
            Ok(s) => bail!("{}: {} exited with {s} (the alignment outputs are written)", rrd.display(), tool.display()),
            Err(e) => bail!("{}: cannot run {}: {e} (the alignment outputs are written)", rrd.display(), tool.display()),
        }
    }
    // The run is complete: its checkpoint is no longer needed.
    let _ = std::fs::remove_file(&ckpt);
    println!(
        "aligned {} views x {} frames in {secs:.1} s ({} iterations) -> {}",
        problem.views.len(),
        problem.frames,
        state.iter,
        a.out.display()
    );
    let (i, g) = (&w.consistency_init, &w.consistency_aligned);
    println!(
        "without ground truth: cross-view disagreement {:.4} -> {:.4}, reprojection {:.2} -> {:.2} px, temporal {:.4} -> {:.4}, order violations {:.2}% -> {:.2}%",
        i.cross_view_abs_rel,
        g.cross_view_abs_rel,
        i.reprojection_px,
        g.reprojection_px,
        i.temporal_abs_rel,
        g.temporal_abs_rel,
        100.0 * i.order_violation,
        100.0 * g.order_violation
    );
    if let (Some(i), Some(g)) = (w.gt_init, w.gt_aligned) {
        println!(
            "AbsRel {:.4} -> {:.4}, delta<1.25 {:.3} -> {:.3}, order violations {:.2}% -> {:.2}%, reprojection {:.2} -> {:.2} px, flicker {:.4} -> {:.4}",
            i.abs_rel, g.abs_rel, i.delta1, g.delta1, 100.0 * i.order_violation, 100.0 * g.order_violation, i.reprojection_px, g.reprojection_px, i.flicker, g.flicker
        );
    }
    Ok(())
}
