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
    eprintln!("[1/4] synth -> {scene}");
    let preset = if a.quick { "tiny" } else { "default" };
    crate::cmd_synth::run(crate::SynthOnly::parse_from(sh(&["x", "--out", &scene, "--preset", preset])).a)?;
    eprintln!("[2/4] align ({})", a.align_preset);
    // The demo owns its output tree: a rerun (another seed, scene or version) replaces it.
    let mut al = sh(&["x", "--scene", &scene, "--out", &o("align"), "--preset", &a.align_preset, "--force"]);
    if a.quick {
        al.extend(sh(&["--iters", "20"]));
    }
    crate::cmd_align::run(crate::AlignOnly::parse_from(al).a)?;
    let iters = if a.quick { 30 } else { a.train_iters }.to_string();
    // Both models render what no training camera saw (the ceiling above them all) in the
    // training images' mean colour rather than black.
    let bg = ["--background", "mean"];
    let train = |depth: &str, dir: &str, extra: &[&str]| {
        let mut args = sh(&["x", "--scene", &scene, "--depth", depth, "--out", &o(dir), "--iters", &iters, bg[0], bg[1], "--force"]);
        args.extend(sh(extra));
        crate::cmd_train::run_train(&crate::TrainOnly::parse_from(args).a)
    };
    eprintln!("[3/4] train: (1) Def-2DGS without depth, (2) + aligned depth with the canonical init, (3) + per-frame surfels");
    let tn = train("none", "train_none", &[])?;
    let tc = train(&o("align"), "train_canonical", &["--canonical-init"])?;
    let ta = train(&o("align"), "train_aligned", &[])?;
    eprintln!("[4/4] report");
    let report = a.out.join("report.html");
    crate::cmd_report::write_report(&a.out, &report)?;
    println!("demo finished in {:.0} s", t0.elapsed().as_secs_f64());
    // All three held-out figures: PSNR alone rewards blur.
    let rel = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.4}"));
    println!("| variant | held-out cams PSNR | SSIM | LPIPS | depth AbsRel | train views PSNR | splats |");
    for (lab, r) in [("(1) Def-2DGS", &tn), ("(2) + aligned depth, canonical init", &tc), ("(3) + per-frame surfels", &ta)] {
        let v = &r.novel_view;
        let lp = v.lpips.map_or("n/a (UNIFUSION_LPIPS unset)".to_string(), |x| format!("{x:.3}"));
        println!("| {lab} | {:.2} | {:.3} | {lp} | {} | {:.2} | {} |", v.psnr, v.ssim, rel(v.depth_abs_rel), r.train_views.psnr, r.splats);
    }
    println!(
        "held-out cameras PSNR: aligned depth {:.2} dB vs none {:.2} dB ({:+.2} dB)",
        ta.novel_view.psnr,
        tn.novel_view.psnr,
        ta.novel_view.psnr - tn.novel_view.psnr
    );
    println!("report: {}", report.display());
    Ok(())
}
