//! `unifusion bench ...`: benchmarks that print figures (never timed unit tests);
//! `uf_pipeline::bench` runs them.

use anyhow::{bail, Result};
use uf_pipeline::bench::field::FieldBench;
use uf_pipeline::bench::quality::{QualityBench, Reference};
use uf_pipeline::bench::splat::SplatBench;

#[derive(clap::Args)]
pub struct Args {
    /// What to measure: field (one Stage 1 field training step), splat (2DGS rasteriser).
    what: String,
    /// Point counts to run (comma separated).
    #[arg(long, default_value = "65536,262144", value_delimiter = ',')]
    points: Vec<usize>,
    /// Timed steps per size (after 2 warm-up steps).
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// quality: synth seeds (medium difficulty).
    #[arg(long, default_value = "0,1,2", value_delimiter = ',')]
    seeds: Vec<u64>,
    /// quality: training camera counts, one table each (the suite: 3,4,6).
    #[arg(long, default_value = "4", value_delimiter = ',')]
    cams: Vec<usize>,
    /// quality: scene size (synth preset: tiny, small, default).
    #[arg(long, default_value = "default")]
    synth_preset: String,
    /// quality: reference geometry, `oracle` (the generator's, simulated from ground truth)
    /// or `triangulate` (`prepare` from the images, as for a real capture).
    #[arg(long, default_value = "oracle")]
    reference: String,
    /// quality: error families added to the scenes' simulated prior (`synth --prior-errors`).
    #[arg(long, value_delimiter = ',')]
    prior_errors: Vec<String>,
    /// quality: Stage 1 iterations of every ablation row (same for all, so iterations per
    /// frame are equal).
    #[arg(long, default_value_t = 1500)]
    align_iters: usize,
    /// quality: Stage 2 iterations of both variants (0 skips Stage 2).
    #[arg(long, default_value_t = 800)]
    train_iters: usize,
    /// quality: residual ranks R for extra rows "(e) with rank R" (the paper's rank study:
    /// 4,16; row (e) is R = 8).
    #[arg(long, value_delimiter = ',')]
    ranks: Vec<usize>,
    /// quality: score every Stage 1 row by Stage 2 too (variant (2) on that row's depth, as
    /// paper Table 4 does), not only row (e).
    #[arg(long)]
    score_rows: bool,
    /// quality: run the fixed suite instead (the default preset over 3 / 4 / 6 cameras x the
    /// prior error families, each alone, over --seeds; no Stage 2), printed as one table.
    #[arg(long)]
    suite: bool,
    /// quality: working directory.
    #[arg(long, default_value = "out/bench_quality")]
    dir: std::path::PathBuf,
    /// field: skip the PyTorch peer (bench/field_torch.py, run in the same session when
    /// python3 can import torch).
    #[arg(long)]
    no_peer: bool,
    /// splat: skip the f64 reference (for profiling, and beside a slow --device gpu).
    #[arg(long)]
    f32_only: bool,
}

pub fn run(a: Args) -> Result<()> {
    match a.what.as_str() {
        "field" => uf_pipeline::bench::field::run(&FieldBench { points: a.points, steps: a.steps, peer: !a.no_peer }),
        "splat" => {
            // The sizes unless --points was given.
            let points = if a.points == [65536, 262144] { vec![10_000, 100_000, 300_000] } else { a.points };
            uf_pipeline::bench::splat::run(&SplatBench { points, steps: a.steps, f32_only: a.f32_only })
        }
        "quality" => uf_pipeline::bench::quality::run(&QualityBench {
            seeds: a.seeds,
            cams: a.cams,
            synth_preset: a.synth_preset,
            reference: match a.reference.as_str() {
                "oracle" => Reference::Oracle,
                "triangulate" => Reference::Triangulated,
                r => bail!("--reference must be oracle or triangulate, got '{r}'"),
            },
            prior_errors: a.prior_errors,
            align_iters: a.align_iters,
            train_iters: a.train_iters,
            ranks: a.ranks,
            score_rows: a.score_rows,
            dir: a.dir,
            suite: a.suite,
        }),
        w => bail!("unknown benchmark '{w}' (field, splat, quality)"),
    }
}
