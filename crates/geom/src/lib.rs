//! Geometry shared by every stage: pinhole cameras in OpenCV axes (x right, y down, z forward),
//! projection and unprojection with z-depth, pixel rays, and the scene normalisation of
//! docs/METHOD.md §1 (extent E = 1.1 x max camera-centre distance from the mean), and the lens
//! distortion models importers undistort with (`lens`).
//!
//! Convention: the continuous pixel coordinate of the centre of pixel (col, row) is
//! (col + 0.5, row + 0.5), as in COLMAP and the 2DGS CUDA rasteriser.

mod camera;
pub mod depth_normals;
pub mod lens;
mod normalize;
pub mod sampling;

pub use camera::{Camera, Split};
pub use glam::{DMat3, DMat4, DQuat, DVec2, DVec3, DVec4};
pub use normalize::{axes_focus, scene_extent, Normalization};
