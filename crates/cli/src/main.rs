//! The `unifusion` command line: one subcommand per pipeline step (DESIGN.md §8). Errors on
//! user data print one line naming the file and the problem and exit with status 1.

mod cmd_align;
mod cmd_bench;
mod cmd_import;
mod cmd_synth;
mod progress;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "unifusion", version, about = "4D reconstruction of dynamic scenes from a few wide-baseline cameras (UniFusion)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Write a ground-truth benchmark scene (DESIGN.md §5).
    Synth(cmd_synth::Args),
    /// Convert a nerfstudio/Blender or COLMAP capture into a scene directory.
    Import(cmd_import::Args),
    /// Stage 1: align the monocular depth across views and time.
    Align(cmd_align::Args),
    /// Load and validate a scene directory; prints a summary.
    Check(cmd_import::CheckArgs),
    /// Speed benchmarks (field).
    Bench(cmd_bench::Args),
}

fn main() {
    let cli = Cli::parse();
    let res = match cli.cmd {
        Cmd::Synth(a) => cmd_synth::run(a),
        Cmd::Import(a) => cmd_import::run(a),
        Cmd::Check(a) => cmd_import::check(a),
        Cmd::Align(a) => cmd_align::run(a),
        Cmd::Bench(a) => cmd_bench::run(a),
    };
    if let Err(e) = res {
        // One line: the cause chain joined, newlines removed.
        let msg = format!("{e:#}").replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}
