//! Stage 2 as a job: train a model directory from a scene (and an alignment output, or none
//! for the Def-2DGS baseline), then score it on the evaluation protocol into `metrics.json`.

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use uf_io::layout::{AlignDir, ModelDir};
use uf_recon::eval::{CurvePoint, Protocol, TrainMetrics};
use uf_recon::model_io::{self, Model};
use uf_recon::{DepthSource, TrainConfig};

/// What the background of renders is (and what no training view saw renders as).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Background {
    Black,
    White,
    /// The mean colour of the training images: what no training view saw (e.g. a ceiling
    /// above every camera) renders as the scene's average colour instead of black.
    Mean,
}

impl Background {
    /// `black`, `white` or `mean`.
    pub const NAMES: [&'static str; 3] = ["black", "white", "mean"];

    pub fn parse(s: &str) -> Option<Background> {
        match s {
            "black" => Some(Background::Black),
            "white" => Some(Background::White),
            "mean" => Some(Background::Mean),
            _ => None,
        }
    }
}

/// One Stage 2 run. `config` is complete (preset, overrides); it is validated here.
pub struct TrainJob {
    pub scene: PathBuf,
    /// Stage 1's output directory; None trains the Def-2DGS baseline without depth.
    pub depth: Option<PathBuf>,
    pub out: PathBuf,
    pub config: TrainConfig,
    pub background: Background,
    /// Continue from the output's checkpoint when there is one.
    pub resume: bool,
    /// Write into an output that holds another run's output or other files.
    pub force: bool,
    /// Where a config error is reported against (the `--config` file), if anywhere.
    pub config_file: Option<PathBuf>,
    /// Iterations at which the model is scored on the held-out sets while it trains (the
    /// curve in metrics.json; 3DGS's `--test_iterations`).
    pub test_iterations: Vec<usize>,
}

/// The job of Stage 2 variant `k` of [`uf_io::layout::VARIANTS`] (issue 16) on `scene` into
/// `out`: (0) Def-2DGS without depth, (1) with the aligned depth in `align` and the paper's
/// canonical-time initialisation, (2) with the aligned depth and per-frame surfels. `config`
/// holds everything else (its `dynamic_splats` is set here).
pub fn variant_job(
    k: usize,
    scene: &Path,
    align: &Path,
    out: PathBuf,
    mut config: TrainConfig,
    background: Background,
    force: bool,
) -> TrainJob {
    config.dynamic_splats = k != 1;
    TrainJob {
        scene: scene.to_path_buf(),
        depth: (k > 0).then(|| align.to_path_buf()),
        out,
        config,
        background,
        resume: false,
        force,
        config_file: None,
        test_iterations: Vec::new(),
    }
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

/// Trains, saves the model, scores it and writes `metrics.json`; returns the metrics.
pub fn run(job: &TrainJob) -> Result<TrainMetrics> {
    let mut cfg = job.config.clone();
    if cfg.iterations == 0 {
        bail!("--iters must be positive");
    }
    if let Err(e) = cfg.validate() {
        match &job.config_file {
            Some(p) => bail!("{}: {e}", p.display()),
            None => bail!("{e}"),
        }
    }
    if let Some(&i) = job.test_iterations.iter().find(|&&i| i == 0 || i > cfg.iterations) {
        bail!("--test-iterations: {i} is not an iteration of this run (1 to {})", cfg.iterations);
    }
    uf_io::limits::output_outside(&job.out, &job.scene, "scene directory")?;
    if let Some(d) = &job.depth {
        uf_io::limits::output_outside(&job.out, d, "alignment output")?;
    }
    let scene = uf_io::Scene::open(&job.scene)?;
    cfg.background = match job.background {
        Background::White => [1.0; 3],
        Background::Mean => mean_colour(&scene, &uf_recon::train::train_frames(&cfg, scene.frames()))?,
        Background::Black => [0.0; 3],
    };
    let src = match &job.depth {
        None => DepthSource::None,
        Some(d) if !AlignDir::new(d).exists() => bail!("{}: not an alignment output (no depth/ folder)", d.display()),
        Some(d) => DepthSource::Aligned(d),
    };
    let out = ModelDir::new(&job.out);
    let t0 = std::time::Instant::now();
    let ckpt = out.checkpoint();
    // What checkpoints are tied to (read back on resume, written into each save).
    let fingerprint = scene.fingerprint();
    // The directory is this run's until it returns (lock, run.json; stale temporaries removed).
    let _claim = uf_io::run_dir::claim(&job.out, "train", &job.scene, fingerprint, job.force)?;
    let resume = if job.resume && ckpt.exists() {
        let t = uf_recon::Trainer::load_checkpoint(&ckpt, &cfg, fingerprint)?;
        eprintln!("resuming from {} at iteration {}", ckpt.display(), t.iter);
        Some(t)
    } else {
        None
    };
    let pb = crate::progress::bar(cfg.iterations as u64, "train");
    let mut ckpt_err = None;
    let protocol = Protocol::new(&scene, &cfg);
    let (mut test_curve, mut curve_err, mut scoring) = (Vec::new(), None, 0.0);
    let tests = job.test_iterations.clone();
    let tr = uf_recon::train_observed(
        &scene,
        src,
        &cfg,
        resume,
        &mut |t, loss| {
            pb.set_position(t.iter as u64);
            if t.iter % 10 == 0 {
                pb.set_message(format!("loss {loss:.4}, {} splats", t.gauss.len()));
            }
            if job.test_iterations.contains(&t.iter) && curve_err.is_none() {
                let (s0, seconds) = (std::time::Instant::now(), t0.elapsed().as_secs_f64() - scoring);
                let model = Model::from_trainer(t, scene.frames());
                match protocol.score_held_out(&scene, &model, cfg.background, None) {
                    Ok((novel_view, novel_time)) => {
                        let p = CurvePoint { iteration: t.iter, seconds, splats: t.gauss.len(), novel_view, novel_time };
                        pb.suspend(|| eprintln!("{}", curve_line(&p)));
                        test_curve.push(p);
                    }
                    Err(e) => curve_err = Some(e),
                }
                scoring += s0.elapsed().as_secs_f64();
            }
        },
        &|i| tests.contains(&i),
        &mut |t| {
            if let Err(e) = t.save_checkpoint(&ckpt, fingerprint) {
                ckpt_err.get_or_insert(e);
            }
        },
    )?;
    pb.finish_and_clear();
    if let Some(e) = curve_err {
        return Err(e.into());
    }
    // A checkpoint that could not be written (disk full, quota) costs the ability to resume,
    // never the finished run: warn and write the outputs.
    if let Some(e) = ckpt_err {
        eprintln!("warning: {e} (no checkpoint was kept; the finished run's outputs are written)");
    }
    let secs = t0.elapsed().as_secs_f64() - scoring;
    model_io::save(&tr, scene.frames(), &job.out)?;
    let _ = std::fs::remove_file(&ckpt);
    let model = Model::load(&job.out)?;
    let (novel_view, novel_time, train_views) = protocol.score(&scene, &model, cfg.background, Some(&out.renders_test().root))?;
    let rep = TrainMetrics {
        seconds: secs,
        ms_per_iter: 1e3 * secs / tr.iter.max(1) as f64,
        splats: tr.gauss.len(),
        initial_splats: tr.initial_splats,
        density_rounds: tr.rounds.clone(),
        novel_view,
        novel_time,
        train_views,
        test_curve,
        device_steps: tr.device_steps,
    };
    uf_io::atomic::write_json(&out.metrics(), &rep)?;
    if tr.capped() > 0 {
        eprintln!("warning: the memory guard (max_splats = {}) left {} densification candidates out", cfg.max_splats, tr.capped());
    }
    Ok(rep)
}

/// A model directory's metrics, read back with the type that wrote them.
pub fn read_metrics(dir: &Path) -> Result<TrainMetrics> {
    let p = ModelDir::new(dir).metrics();
    let text = uf_io::limits::read_text(&p)?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not a training metrics file: {e}", p.display()))
}

/// One line per curve point, as `train` prints it while it runs.
pub fn curve_line(p: &CurvePoint) -> String {
    let time = p.novel_time.as_ref().map(|m| format!(", held-out frames {:.2}", m.psnr)).unwrap_or_default();
    format!(
        "iteration {}: {} splats, {:.1} s; held-out cameras PSNR {:.2} SSIM {:.3}{time}",
        p.iteration, p.splats, p.seconds, p.novel_view.psnr, p.novel_view.ssim
    )
}

/// The one-line summary `train` prints.
pub fn summary(m: &TrainMetrics) -> String {
    format!(
        "trained {} splats in {:.1} s ({:.0} ms/iter); held-out cameras: PSNR {:.2} SSIM {:.3} depth AbsRel {}; train views PSNR {:.2}",
        m.splats,
        m.seconds,
        m.ms_per_iter,
        m.novel_view.psnr,
        m.novel_view.ssim,
        m.novel_view.depth_abs_rel.map(|v| format!("{v:.4}")).unwrap_or("n/a".into()),
        m.train_views.psnr
    )
}
