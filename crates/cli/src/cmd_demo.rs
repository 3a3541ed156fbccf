//! `unifusion demo`: the whole pipeline on the built-in default scene — synth, Stage 1
//! alignment, Stage 2 training with and without aligned depth, evaluation, report
//! (`uf_pipeline::demo`).

use anyhow::Result;
use std::path::PathBuf;
use uf_pipeline::demo::DemoJob;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Stage 1 preset.
    #[arg(long, default_value = uf_align::config::DEFAULT_PRESET)]
    align_preset: String,
    /// Stage 2 iterations per model.
    #[arg(long, default_value_t = 800)]
    train_iters: usize,
    /// A tiny scene and a few iterations (seconds; used by the tests).
    #[arg(long)]
    quick: bool,
}

pub fn run(a: Args) -> Result<()> {
    let o = uf_pipeline::demo::run(&DemoJob { out: a.out, align_preset: a.align_preset, train_iters: a.train_iters, quick: a.quick })?;
    println!("demo finished in {:.0} s", o.seconds);
    // All three held-out figures: PSNR alone rewards blur.
    let rel = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.4}"));
    println!("| variant | held-out cams PSNR | SSIM | LPIPS | depth AbsRel | train views PSNR | splats |");
    for (lab, r) in &o.variants {
        let v = &r.novel_view;
        let lp = v.lpips.map_or("n/a (UNIFUSION_LPIPS unset)".to_string(), |x| format!("{x:.3}"));
        println!("| {lab} | {:.2} | {:.3} | {lp} | {} | {:.2} | {} |", v.psnr, v.ssim, rel(v.depth_abs_rel), r.train_views.psnr, r.splats);
    }
    let (none, aligned) = (&o.variants[0].1, &o.variants[2].1);
    println!(
        "held-out cameras PSNR: aligned depth {:.2} dB vs none {:.2} dB ({:+.2} dB)",
        aligned.novel_view.psnr,
        none.novel_view.psnr,
        aligned.novel_view.psnr - none.novel_view.psnr
    );
    println!("report: {}", o.report.display());
    Ok(())
}
