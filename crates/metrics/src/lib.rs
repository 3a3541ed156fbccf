//! Metric functions used by every stage's reports and by `unifusion eval` (paper §4 and
//! appendix): depth AbsRel and delta < 1.25, the direct alignment metrics (cross-view
//! reprojection consistency, flow-warped depth error, depth-order violation rate), and image
//! metrics (PSNR, SSIM). `consistency` holds the same alignment metrics without ground truth,
//! `coverage` which pixels of each view another camera sees by the depth maps themselves.

pub mod consistency;
pub mod coverage;
pub mod depth;
pub mod image;
pub mod json;
pub mod lpips;
pub mod matches;

pub use consistency::{consistency, Consistency};
pub use depth::{abs_rel_delta, flow_warped_error, order_violation_rate, reprojection_consistency, DepthStats, View};
pub use image::{psnr, ssim};
