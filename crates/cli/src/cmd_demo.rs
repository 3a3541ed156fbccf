//! `unifusion demo`: the whole pipeline on the built-in default scene — synth, Stage 1
//! alignment, Stage 2 training with and without aligned depth, evaluation, report.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Stage 1 preset.
    #[arg(long, default_value = "fast")]
    align_preset: String,
    /// Stage 2 iterations per model.
    #[arg(long, default_value_t = 800)]
    train_iters: usize,
    /// A tiny scene and a few iterations (seconds; used by the tests).
    #[arg(long)]
    quick: bool,
}

fn sh(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

pub fn run(a: Args) -> Result<()> {
    use clap::Parser;
    let t0 = std::time::Instant::now();
    let o = |p: &str| a.out.join(p).display().to_string();
    let scene = o("scene");
    eprintln!("[1/5] synth -> {scene}");
    let preset = if a.quick { "tiny" } else { "default" };
    crate::cmd_synth::run(crate::SynthOnly::parse_from(sh(&["x", "--out", &scene, "--preset", preset])).a)?;
    eprintln!("[2/5] align ({})", a.align_preset);
    let mut al = sh(&["x", "--scene", &scene, "--out", &o("align"), "--preset", &a.align_preset]);
    if a.quick {
        al.extend(sh(&["--iters", "20"]));
    }
    crate::cmd_align::run(crate::AlignOnly::parse_from(al).a)?;
    let iters = if a.quick { 30 } else { a.train_iters }.to_string();
    // Both models render what no training camera saw (the ceiling above them all) in the
    // training images' mean colour rather than black.
    let bg = ["--background", "mean"];
    eprintln!("[3/5] train with aligned depth");
    let ta = crate::cmd_train::run_train(&crate::TrainOnly::parse_from(sh(&["x", "--scene", &scene, "--depth", &o("align"), "--out", &o("train_aligned"), "--iters", &iters, bg[0], bg[1]])).a)?;
    eprintln!("[4/5] train without depth (Def-2DGS baseline)");
    let tn = crate::cmd_train::run_train(&crate::TrainOnly::parse_from(sh(&["x", "--scene", &scene, "--depth", "none", "--out", &o("train_none"), "--iters", &iters, bg[0], bg[1]])).a)?;
    eprintln!("[5/5] report");
    let report = a.out.join("report.html");
    crate::cmd_report::write_report(&a.out, &report)?;
    println!("demo finished in {:.0} s", t0.elapsed().as_secs_f64());
    // All three held-out figures: PSNR alone rewards blur.
    let (va, vn) = (&ta.novel_view, &tn.novel_view);
    println!("held-out cameras PSNR: aligned depth {:.2} dB vs none {:.2} dB ({:+.2} dB)", va.psnr, vn.psnr, va.psnr - vn.psnr);
    let rel = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.4}"));
    println!("held-out cameras SSIM: aligned depth {:.3} vs none {:.3}; depth AbsRel: {} vs {}", va.ssim, vn.ssim, rel(va.depth_abs_rel), rel(vn.depth_abs_rel));
    println!("report: {}", report.display());
    Ok(())
}
