//! `unifusion-rerun --scene DIR --align DIR --out file.rrd`: writes a Stage 1 output as a rerun
//! recording (what `unifusion align --rerun` runs when the run ends).

use clap::Parser;
use std::path::PathBuf;

#[derive(Parser)]
#[command(version, about = "Write a UniFusion Stage 1 output as a rerun recording (.rrd)")]
struct Args {
    /// The scene directory.
    #[arg(long)]
    scene: PathBuf,
    /// The alignment output directory (depth/, init/, confidence/, metrics.json).
    #[arg(long)]
    align: PathBuf,
    /// The recording to write.
    #[arg(long)]
    out: PathBuf,
}

fn main() {
    let a = Args::parse();
    let run = || -> anyhow::Result<()> {
        let scene = uf_io::Scene::open(&a.scene)?;
        unifusion_rerun::write(&scene, &a.align, &a.out)?;
        println!("rerun recording -> {}", a.out.display());
        Ok(())
    };
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
