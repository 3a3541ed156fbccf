//! `unifusion report --run <dir>`: the HTML report of a run directory (`uf_pipeline::report`).

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    pub run: PathBuf,
    /// Output HTML (default <run>/report.html).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let out = a.out.clone().unwrap_or_else(|| uf_io::layout::RunDir::new(&a.run).report());
    uf_pipeline::report::write_report(&a.run, &out)?;
    println!("report: {}", out.display());
    Ok(())
}
