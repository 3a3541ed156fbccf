//! The `unifusion` command line: one subcommand per pipeline step (docs/INTERFACES.md), each
//! file mostly argument parsing over `uf_pipeline` and the stage crates. Errors on user data
//! print one line naming the file and the problem and exit with status 1.

mod cmd_align;
mod cmd_bench;
mod cmd_check;
mod cmd_demo;
mod cmd_eval;
mod cmd_export;
mod cmd_import;
mod cmd_prepare;
mod cmd_render;
mod cmd_report;
mod cmd_synth;
mod cmd_train;
mod cmd_view;
#[cfg(test)]
mod test_scene;

use clap::{Parser, Subcommand};

// Stage 2 allocates per-iteration buffers of a few MB; glibc returns them to the kernel and
// faults them in again every iteration (measured: a third of the deformation backward).
// mimalloc keeps them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` in mimalloc 3's `mi_option_e` (the -sys crate names no constant).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Freed memory stays with the process instead of going back to the kernel after mimalloc's
/// purge delay: a Stage 2 step frees and re-allocates ~100 MB at 100,000 splats (gradients,
/// projections), and faulting those pages in again cost as much as the rasteriser backward
/// (`bench splat`: 68 -> 9 ms in the projection backward). The resident size stays at the
/// run's peak, which a batch run reaches anyway.
fn keep_freed_memory() {
    // Safety: sets an allocator option before any thread is started.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
}

#[derive(Parser)]
#[command(name = "unifusion", version, about = "4D reconstruction of dynamic scenes from a few wide-baseline cameras (UniFusion)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Where the rasteriser's tile kernels run (train, render, eval, export --mesh, bench,
    /// demo): cpu; auto = a hardware GPU adapter when one is present, else the CPU; gpu = any
    /// adapter, lavapipe included. `train` takes its steps resident on the device: set-up,
    /// render, every loss, the deformation field, lifespans, backward and Adam, with only the
    /// pair count and the losses coming back (uf_recon::device; `device_steps` in
    /// metrics.json; the f64 rasteriser stays on the CPU). `align` runs Stage 1 on the device:
    /// fields, confidences, every loss and the optimiser, with only loss values coming back per
    /// step (uf_align::device). `bench field|splat` time the device beside the CPU. The default
    /// stays cpu until the GPU path has been measured on a GPU.
    #[arg(long, global = true, default_value = "cpu")]
    device: uf_gpu::Choice,
}

#[derive(Subcommand)]
enum Cmd {
    /// Write a ground-truth benchmark scene (docs/METHOD.md §4).
    Synth(cmd_synth::Args),
    /// Convert a nerfstudio/Blender or COLMAP capture into a scene directory.
    Import(cmd_import::Args),
    /// Monocular prior (Depth Anything V2) and reference geometry from the images alone.
    Prepare(cmd_prepare::Args),
    /// Stage 1: align the monocular depth across views and time.
    Align(cmd_align::Args),
    /// Stage 2: train the deformable 2DGS model.
    Train(cmd_train::TrainArgs),
    /// Render a trained model from scene cameras, or a static Gaussian PLY from a camera.json.
    Render(cmd_render::RenderArgs),
    /// Export the deformed Gaussians at one frame or every frame as standard PLYs (and meshes).
    Export(cmd_export::ExportArgs),
    /// Interactive 4D viewer of a trained model in the browser (a local server on 127.0.0.1).
    View(cmd_view::Args),
    /// Load and validate a scene directory; prints a summary.
    Check(cmd_check::Args),
    /// The whole pipeline on the built-in scene: synth, align, train (with and without aligned
    /// depth), evaluate, report.
    Demo(cmd_demo::Args),
    /// Metrics: two images, an alignment output, or renders, against a scene.
    Eval(cmd_eval::Args),
    /// Write the HTML report of a run directory.
    Report(cmd_report::Args),
    /// Speed and quality benchmarks (field, splat, quality).
    Bench(cmd_bench::Args),
}

/// Opens the `--device` for the commands that render, and says which it is.
fn open_device(cmd: &Cmd, choice: uf_gpu::Choice) -> anyhow::Result<()> {
    if !matches!(cmd, Cmd::Train(_) | Cmd::Render(_) | Cmd::Eval(_) | Cmd::Export(_) | Cmd::Bench(_) | Cmd::Demo(_) | Cmd::Align(_)) {
        return Ok(());
    }
    let gpu = uf_gpu::open(choice).map_err(anyhow::Error::msg)?;
    let raster = match gpu {
        Some(g) => Some(std::sync::Arc::new(uf_splat::fast::gpu::Raster::new(g).map_err(anyhow::Error::msg)?)),
        None => None,
    };
    match &raster {
        Some(r) => eprintln!("device: {} (rasteriser tile kernels, Stage 1 fields)", r.gpu.name),
        None if choice == uf_gpu::Choice::Auto => eprintln!("device: cpu (no hardware GPU adapter; --device gpu takes a software one)"),
        None => {}
    }
    uf_splat::fast::gpu::use_device(raster);
    Ok(())
}

fn main() {
    keep_freed_memory();
    let cli = Cli::parse();
    let res = open_device(&cli.cmd, cli.device).and_then(|()| dispatch(cli.cmd));
    if let Err(e) = res {
        // One line: the cause chain joined, newlines removed.
        let msg = format!("{e:#}").replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}

fn dispatch(cmd: Cmd) -> anyhow::Result<()> {
    match cmd {
        Cmd::Synth(a) => cmd_synth::run(a),
        Cmd::Import(a) => cmd_import::run(a),
        Cmd::Check(a) => cmd_check::run(a),
        Cmd::Prepare(a) => cmd_prepare::run(a),
        Cmd::Align(a) => cmd_align::run(a),
        Cmd::Train(a) => cmd_train::run(&a),
        Cmd::Render(a) => cmd_render::run_render(a),
        Cmd::Export(a) => cmd_export::run_export(a),
        Cmd::View(a) => cmd_view::run(a),
        Cmd::Bench(a) => cmd_bench::run(a),
        Cmd::Demo(a) => cmd_demo::run(a),
        Cmd::Eval(a) => cmd_eval::run(a),
        Cmd::Report(a) => cmd_report::run(a),
    }
}

/// `--background` of `eval` and `render`: `white`, `black` or `r,g,b` with each in [0, 1].
pub(crate) fn parse_background(s: &str) -> anyhow::Result<[f64; 3]> {
    match s {
        "white" => return Ok([1.0; 3]),
        "black" => return Ok([0.0; 3]),
        _ => {}
    }
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--background {s}: give white, black or r,g,b"))?;
    match v[..] {
        [r, g, b] if [r, g, b].iter().all(|x| (0.0..=1.0).contains(x)) => Ok([r, g, b]),
        _ => anyhow::bail!("--background {s}: give white, black or three values in [0, 1] as r,g,b"),
    }
}
