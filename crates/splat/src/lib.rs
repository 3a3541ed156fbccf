//! Differentiable 2D Gaussian splatting on the CPU (docs/METHOD.md §2): surfels with position,
//! quaternion, two log-scales, logit opacity and SH colour up to degree 3; a tile-based
//! forward rasteriser (colour, alpha, expected and median depth, normals, distortion) and a
//! hand-written backward for every parameter and output; the 3DGS/2DGS PLY layout. Two paths
//! compute the same function: `fast` (f32, SIMD, exact tile culling; what the tools use) and
//! `raster` (f64, scalar; the reference the finite-difference tests check).

pub mod fast;
pub mod gaussians;
pub mod params;
pub mod project;
pub mod raster;
pub mod sh;

pub use fast::Simd;
pub use gaussians::Gaussians;
pub use project::ParamGrad;
pub use raster::{backward, backward_into, render, render_into, Precision, Render, RenderGrad, Settings};
