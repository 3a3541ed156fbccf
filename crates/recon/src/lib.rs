//! Stage 2: deformable 2D Gaussian splatting (paper §3.3, appendix A.1): canonical surfels
//! initialised from Stage 1's aligned depth, a HexPlane deformation over time, photometric and
//! depth supervision, normal consistency and normal priors, per-frame surfels with lifespans for moving parts, densification and pruning; evaluation on held-out cameras and frames; meshes by TSDF fusion of rendered depth (`mesh`).

pub mod config;
pub mod deformation;
pub mod density;
pub mod device;
pub mod init;
pub mod loss;
pub mod mesh;
pub mod normals;
pub mod temporal;
pub mod train;

pub use config::{ScheduleName, TrainConfig};
pub use train::{train, train_observed, DepthSource, Trainer};
pub mod eval;
pub mod model_io;
