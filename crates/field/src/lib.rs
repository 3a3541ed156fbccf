//! The neural-field compute core shared by both stages (DESIGN.md §6): multi-resolution 2-D
//! feature grids, 1-D grids, HexPlane planes, an MLP with optional ResField temporal residuals
//! (paper eq. 5-7), and Adam. Every op has a fused forward and a hand-derived backward, runs
//! in parallel over points with rayon in fixed-size blocks (so results do not depend on the
//! thread count), and does its matrix products through `matrixmultiply`. Generic over f32
//! (compute) and f64 (finite-difference tests).

pub mod adam;
pub mod grid;
pub mod hexplane;
pub mod mlp;
pub mod real;

pub use adam::{Adam, AdamConfig, Schedule};
pub use grid::{Grid1D, MultiGrid2D};
pub use hexplane::HexPlane;
pub use mlp::{Mlp, MlpCache, MlpGrad, ResFieldConfig};
pub use real::Real;

/// Points per parallel work block. Fixed, so that reductions happen in the same order for any
/// number of threads (bit-identical results).
pub const BLOCK: usize = 1024;
