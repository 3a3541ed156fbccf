//! Stage 1 as a job: align a scene's monocular depth across views and time into an
//! alignment output (`uf_io::layout::AlignDir`), checkpointing as it goes.

use anyhow::Result;
use std::path::{Path, PathBuf};
use uf_align::outputs::{AlignMetrics, Written};
use uf_align::{AlignConfig, Problem, State};
use uf_io::layout::AlignDir;

/// One Stage 1 run. `config` is complete (preset, overrides); it is validated here.
pub struct AlignJob {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub config: AlignConfig,
    /// The preset's name, recorded in metrics.json.
    pub preset: String,
    /// Continue from the output's checkpoint when there is one.
    pub resume: bool,
    /// Write into an output that holds another run's output or other files.
    pub force: bool,
    /// Where a config error is reported against (the `--config` file), if anywhere.
    pub config_file: Option<PathBuf>,
}

/// What a finished run did, for the caller to print.
pub struct AlignOutcome {
    pub views: usize,
    pub frames: usize,
    pub iterations: usize,
    pub seconds: f64,
    pub metrics: Written,
}

/// Runs Stage 1 and writes its outputs; the checkpoint is removed once they are written.
pub fn run(job: &AlignJob) -> Result<AlignOutcome> {
    let cfg = &job.config;
    cfg.validate().map_err(|e| match &job.config_file {
        Some(p) => anyhow::anyhow!("{}: {e}", p.display()),
        None => anyhow::anyhow!("{e}"),
    })?;
    uf_io::limits::output_outside(&job.out, &job.scene, "scene directory")?;
    let scene = uf_io::Scene::open(&job.scene)?;
    let t0 = std::time::Instant::now();
    let problem = Problem::new(&scene, cfg)?;
    for n in &problem.notes {
        eprintln!("note: {n}");
    }
    let out = AlignDir::new(&job.out);
    let ckpt = out.checkpoint();
    // What checkpoints are tied to (read back on resume, written into each save).
    let fingerprint = scene.fingerprint();
    // The directory is this run's until it returns (lock, run.json; stale temporaries removed).
    let _claim = uf_io::run_dir::claim(&job.out, "align", &job.scene, fingerprint, job.force)?;
    let mut state = if job.resume && ckpt.exists() {
        let s = State::load(&ckpt, cfg, fingerprint)?;
        eprintln!("resuming from {} at iteration {}", ckpt.display(), s.iter);
        s
    } else {
        State::new(&problem)
    };
    let mut ckpt_err = None;
    let pb = crate::progress::bar(cfg.iterations as u64, "align");
    let mut on_step = |s: &State, lp: &uf_align::LossParts| {
        pb.set_position(s.iter as u64);
        if s.iter.is_multiple_of(10) {
            pb.set_message(format!("loss {:.4} (fit {:.3} order {:.4})", lp.total(), lp.fit, lp.order));
        }
    };
    let mut on_checkpoint = |s: &State| {
        if let Err(e) = s.save(&ckpt, fingerprint) {
            ckpt_err.get_or_insert(e);
        }
    };
    // `--device`: the fields resident on the GPU the CLI opened (uf_align::device).
    let run = match uf_splat::fast::gpu::current() {
        Some(r) => {
            pb.suspend(|| eprintln!("align: fields on {}", r.gpu.name));
            let k = std::sync::Arc::new(uf_field::gpu::FieldKernels::new(r.gpu.clone()).map_err(anyhow::Error::msg)?);
            uf_align::device::DeviceRun::new(k, &problem, &state)
                .and_then(|mut d| d.run(&mut state, &problem, &mut on_step, &mut on_checkpoint))
        }
        None => state.run(&problem, &mut on_step, &mut on_checkpoint),
    };
    pb.finish_and_clear();
    run.map_err(|e| uf_io::Error::new(scene.root(), e))?;
    // A checkpoint that could not be written (disk full, quota) costs the ability to resume,
    // never the finished run: warn and write the outputs.
    if let Some(e) = ckpt_err {
        eprintln!("warning: {e} (no checkpoint was kept; the finished run's outputs are written)");
    }
    let seconds = t0.elapsed().as_secs_f64();
    let metrics = uf_align::outputs::write_outputs(&scene, &problem, &state, &job.out, &job.preset, seconds)?;
    // The run is complete: its checkpoint is no longer needed.
    let _ = std::fs::remove_file(&ckpt);
    Ok(AlignOutcome { views: problem.views.len(), frames: problem.frames, iterations: state.iter, seconds, metrics })
}

/// An alignment output's metrics, read back with the type that wrote them.
pub fn read_metrics(dir: &Path) -> Result<AlignMetrics> {
    let p = AlignDir::new(dir).metrics();
    let text = uf_io::limits::read_text(&p)?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not an alignment metrics file: {e}", p.display()))
}

/// The lines `align` prints: what ran, the metrics without ground truth and, when the scene
/// has ground truth, against it.
pub fn summary(o: &AlignOutcome, out: &Path) -> Vec<String> {
    let mut lines = vec![format!(
        "aligned {} views x {} frames in {:.1} s ({} iterations) -> {}",
        o.views,
        o.frames,
        o.seconds,
        o.iterations,
        out.display()
    )];
    let (i, g) = (&o.metrics.consistency_init, &o.metrics.consistency_aligned);
    lines.push(format!(
        "without ground truth: cross-view disagreement {:.4} -> {:.4}, reprojection {:.2} -> {:.2} px, temporal {:.4} -> {:.4}, order violations {:.2}% -> {:.2}%",
        i.cross_view_abs_rel,
        g.cross_view_abs_rel,
        i.reprojection_px,
        g.reprojection_px,
        i.temporal_abs_rel,
        g.temporal_abs_rel,
        100.0 * i.order_violation,
        100.0 * g.order_violation
    ));
    if !o.metrics.coverage.is_empty() {
        let per: Vec<String> = o
            .metrics
            .coverage
            .iter()
            .map(|(c, s)| format!("{c} {:.1}% ({:.1}% outside)", 100.0 * s.single_view_share, 100.0 * s.outside_share))
            .collect();
        lines.push(format!(
            "confirmed by no other training camera (no second view within 5 % of the aligned depth; outside: off every other camera's image): {}",
            per.join(", ")
        ));
    }
    if let (Some(i), Some(g)) = (&o.metrics.gt_init, &o.metrics.gt_aligned) {
        lines.push(format!(
            "AbsRel {:.4} -> {:.4}, delta<1.25 {:.3} -> {:.3}, order violations {:.2}% -> {:.2}%, reprojection {:.2} -> {:.2} px, flicker {:.4} -> {:.4}",
            i.abs_rel, g.abs_rel, i.delta1, g.delta1, 100.0 * i.order_violation, 100.0 * g.order_violation, i.reprojection_px, g.reprojection_px, i.flicker, g.flicker
        ));
    }
    if let Some(m) = &o.metrics.matches_gt {
        lines.push(format!("L_match pairs against ground truth: {}", m.line()));
    }
    lines
}
