//! The UniFusion pipeline as library functions with typed inputs, which the `unifusion`
//! command line, `demo` and `bench` call: [`synth`] writes a ground-truth scene, [`prepare`]
//! computes the monocular prior and reference geometry from the images, [`align`]
//! runs Stage 1 into an alignment output, [`train`] runs Stage 2 into a model directory and
//! scores it on the evaluation protocol, [`eval`] scores images, depth or renders, [`report`] turns a run directory into an HTML page,
//! [`demo`] chains them on the built-in scene, [`bench`] measures speed and quality. Each owns its output directory (lock, run.json,
//! atomic checkpoints; `uf_io::run_dir`) and names files through `uf_io::layout`.

pub mod align;
pub mod bench;
pub mod demo;
pub mod eval;
pub mod prepare;
pub mod progress;
pub mod report;
pub mod synth;
pub mod train;
