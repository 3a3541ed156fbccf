//! Stage 1: unified spatio-temporal depth alignment (paper §3.1-3.2, docs/METHOD.md §1).
//! Scene -> normalisation -> per-(view, frame) affine initialisation -> per-view neural
//! fields (spatial + depth encodings, deformation MLP with ResField temporal residuals) whose
//! offsets along the rays are optimised jointly over all views and frames with the fit,
//! structure, matching, depth-order, SSI and regularisation losses -> aligned depth,
//! confidence, fused point clouds and metrics.

pub mod config;
pub mod device;
mod device_losses;
pub mod init;
pub mod init_smooth;
pub mod losses;
pub mod match_check;
pub mod prior_median;

pub use config::{AlignConfig, SsiKind, Temporal};
pub mod model;
pub mod optimize;
pub mod problem;
pub mod temporal_median;

pub use optimize::{LossParts, State};
pub use problem::Problem;
pub mod outputs;
