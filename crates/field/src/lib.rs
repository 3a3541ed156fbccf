//! The neural-field compute core shared by both stages (docs/METHOD.md §5): multi-resolution 2-D
//! feature grids, 1-D grids, HexPlane planes, an MLP with optional ResField temporal residuals
//! (paper eq. 5-7), and Adam. Every op has a fused forward and a hand-derived backward, runs
//! in parallel over points with rayon in fixed-size blocks (so results do not depend on the
//! thread count), and does its matrix products through `matrixmultiply` or, for the narrow
//! f32 products of the MLPs, an AVX-512 kernel of its own (`gemm_narrow`), and direct loops for
//! output layers narrower than 16 (`gemm_thin`). Generic over f32 (compute) and f64
//! (finite-difference tests) through [`Real`] (`scalar`). [`gpu`] holds the 2-D grids and
//! their Adam step resident on a wgpu device (WGSL kernels, tested against this code).

pub mod adam;
pub mod encoding;
pub mod gemm_narrow;
pub mod gemm_thin;
pub mod gpu;
pub mod grid;
pub mod hexplane;
pub mod mlp;
pub mod scalar;
pub mod scratch;

pub use adam::{Adam, AdamConfig, RowTensor, Schedule};
pub use grid::{Grid1D, MultiGrid2D};
pub use hexplane::HexPlane;
pub use mlp::{Mlp, MlpCache, MlpGrad, ResFieldConfig};
pub use scalar::Real;
pub use scratch::Scratch;

/// Points per parallel work block. Fixed, so that reductions happen in the same order for any
/// number of threads (bit-identical results).
pub const BLOCK: usize = 1024;

#[cfg(test)]
pub(crate) mod fd {
    //! Finite-difference check shared by the encoding tests.

    /// Central differences (h = 1e-6) of `f` at coordinates `idx` of `x`, against `grad`:
    /// |fd - grad| < 1e-4 max(|fd|, 1).
    pub fn check(name: &str, x: &[f64], grad: &[f64], idx: impl IntoIterator<Item = usize>, f: impl Fn(&[f64]) -> f64) {
        let h = 1e-6;
        for i in idx {
            let mut p = x.to_vec();
            p[i] += h;
            let mut q = x.to_vec();
            q[i] -= h;
            let fd = (f(&p) - f(&q)) / (2.0 * h);
            assert!((fd - grad[i]).abs() < 1e-4 * fd.abs().max(1.0), "{name}[{i}]={}: {fd} vs {}", x[i], grad[i]);
        }
    }
}
