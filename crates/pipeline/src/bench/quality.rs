//! Stage 1 ablation rows (a)-(e) (paper Table 4) and the three Stage 2 variants over synth
//! seeds; prints the markdown tables that docs/BENCHMARKS.md records.

use anyhow::Result;
use std::path::{Path, PathBuf};
use uf_align::AlignConfig;
use uf_recon::eval::TrainMetrics;

pub struct QualityBench {
    /// Synth seeds (medium difficulty, 4 cameras, default size).
    pub seeds: Vec<u64>,
    /// Error families added to the scenes' simulated prior (`synth --prior-errors`).
    pub prior_errors: Vec<String>,
    /// Stage 1 iterations of every ablation row (equal, so iterations per frame are equal).
    pub align_iters: usize,
    /// Stage 2 iterations of every variant (0 skips Stage 2).
    pub train_iters: usize,
    /// Working directory (scenes are generated once per seed and families, then reused).
    pub dir: PathBuf,
}

const ROWS: [(&str, &str); 5] = [
    ("ablation-a", "(a) per-frame MAtCha"),
    ("ablation-b", "(b) shared field + time embedding"),
    ("ablation-c", "(c) shared field + residual weights"),
    ("ablation-d", "(d) (c) + L_order"),
    ("ablation-e", "(e) (d) + L_ssi (full)"),
];

/// Ground-truth depth figures of one alignment: AbsRel, order violations, flicker, seconds.
#[derive(Clone, Copy)]
struct Depth {
    abs_rel: f64,
    violations: f64,
    flicker: f64,
    seconds: f64,
}

/// The scene of one seed (generated when absent): one folder per (seed, families), so cached
/// scenes are never reused across them.
fn scene(b: &QualityBench, seed: u64) -> Result<PathBuf> {
    let fam = if b.prior_errors.is_empty() { String::new() } else { format!("_{}", b.prior_errors.join("+")) };
    let sd = b.dir.join(format!("seed{seed}{fam}"));
    let scene_dir = sd.join("scene");
    if !scene_dir.join("scene.json").exists() {
        let mut cfg = uf_synth::SynthConfig::preset("default").expect("built-in preset");
        cfg.seed = seed;
        cfg.prior_errors = b.prior_errors.clone();
        crate::synth::run(&cfg, &scene_dir)?;
    }
    Ok(sd)
}

/// Aligns the scene with every ablation row; returns the affine init's figures and each row's.
fn align_rows(sd: &Path, seed: u64, iters: usize) -> Result<(Depth, Vec<Depth>)> {
    let mut init = None;
    let mut rows = Vec::new();
    for (name, _) in ROWS {
        let mut cfg = AlignConfig::preset(name).expect("built-in preset");
        cfg.iterations = iters;
        cfg.checkpoint_every = 0;
        let job = crate::align::AlignJob {
            scene: sd.join("scene"),
            out: sd.join(name),
            config: cfg,
            preset: name.to_string(),
            resume: false,
            force: true,
            config_file: None,
        };
        let o = crate::align::run(&job)?;
        let (gi, ga) =
            (o.metrics.gt_init.expect("synth scenes have ground truth"), o.metrics.gt_aligned.expect("synth scenes have ground truth"));
        init.get_or_insert(Depth { abs_rel: gi.abs_rel, violations: gi.order_violation, flicker: gi.flicker, seconds: f64::NAN });
        let d = Depth { abs_rel: ga.abs_rel, violations: ga.order_violation, flicker: ga.flicker, seconds: o.seconds };
        eprintln!(
            "seed {seed} {name}: AbsRel {:.4} violations {:.2}% flicker {:.4} ({:.0} s)",
            d.abs_rel,
            100.0 * d.violations,
            d.flicker,
            d.seconds
        );
        rows.push(d);
    }
    Ok((init.expect("at least one row"), rows))
}

/// The three variants of issue 16 (Def-2DGS, + aligned depth with the canonical init, +
/// per-frame surfels) trained on the full row's alignment.
fn train_variants(sd: &Path, seed: u64, iters: usize) -> Result<Vec<TrainMetrics>> {
    let (scene, aligned) = (sd.join("scene"), sd.join(ROWS[4].0));
    let mut out = Vec::new();
    for (k, (dir, _)) in uf_io::layout::VARIANTS.iter().enumerate() {
        let mut config = uf_recon::TrainConfig::preset("default").expect("built-in preset");
        config.iterations = iters;
        config.seed = seed;
        let job = crate::train::variant_job(k, &scene, &aligned, sd.join(dir), config, crate::train::Background::Black, false);
        let m = crate::train::run(&job)?;
        println!("{}", crate::train::summary(&m));
        out.push(m);
    }
    Ok(out)
}

fn print_depth_table(init: &[Depth], rows: &[Vec<Depth>]) {
    let mean = |v: &[Depth], f: fn(&Depth) -> f64| v.iter().map(f).sum::<f64>() / v.len().max(1) as f64;
    println!("\n| row | AbsRel | order violations | flicker | wall s |\n|---|---|---|---|---|");
    println!(
        "| affine init | {:.4} | {:.2}% | {:.4} | - |",
        mean(init, |d| d.abs_rel),
        100.0 * mean(init, |d| d.violations),
        mean(init, |d| d.flicker)
    );
    for (ri, (_, label)) in ROWS.iter().enumerate() {
        let v: Vec<Depth> = rows.iter().map(|seed| seed[ri]).collect();
        println!(
            "| {label} | {:.4} | {:.2}% | {:.4} | {:.0} |",
            mean(&v, |d| d.abs_rel),
            100.0 * mean(&v, |d| d.violations),
            mean(&v, |d| d.flicker),
            mean(&v, |d| d.seconds)
        );
    }
}

fn print_stage2_table(stage2: &[Vec<TrainMetrics>]) {
    println!("\n| Stage 2 variant | held-out cams PSNR | SSIM | depth AbsRel | held-out frames PSNR | train views PSNR | splats | ms/iter |\n|---|---|---|---|---|---|---|---|");
    for (k, (_, l)) in uf_io::layout::VARIANTS.iter().enumerate() {
        let m = stage2.len() as f64;
        let avg = |f: &dyn Fn(&TrainMetrics) -> f64| stage2.iter().map(|r| f(&r[k])).sum::<f64>() / m;
        let novel_time = if stage2[0][k].novel_time.is_some() {
            format!("{:.2}", avg(&|r| r.novel_time.as_ref().map(|m| m.psnr).unwrap_or(f64::NAN)))
        } else {
            "-".into()
        };
        println!(
            "| {l} | {:.2} | {:.3} | {:.4} | {novel_time} | {:.2} | {:.0} | {:.0} |",
            avg(&|r| r.novel_view.psnr),
            avg(&|r| r.novel_view.ssim),
            avg(&|r| r.novel_view.depth_abs_rel.unwrap_or(f64::NAN)),
            avg(&|r| r.train_views.psnr),
            avg(&|r| r.splats as f64),
            avg(&|r| r.ms_per_iter)
        );
    }
}

/// Runs every seed, then prints the Stage 1 table (means over seeds) and the Stage 2 one.
pub fn run(b: &QualityBench) -> Result<()> {
    for f in &b.prior_errors {
        uf_synth::prior_errors::Family::named(f).map_err(anyhow::Error::msg)?;
    }
    let (mut init, mut rows, mut stage2) = (Vec::new(), Vec::new(), Vec::new());
    for &seed in &b.seeds {
        let sd = scene(b, seed)?;
        let (i, r) = align_rows(&sd, seed, b.align_iters)?;
        init.push(i);
        rows.push(r);
        if b.train_iters > 0 {
            stage2.push(train_variants(&sd, seed, b.train_iters)?);
        }
    }
    print_depth_table(&init, &rows);
    if !stage2.is_empty() {
        print_stage2_table(&stage2);
    }
    Ok(())
}
