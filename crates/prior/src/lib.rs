//! Priors from raw images, for scenes that arrive with only images and cameras.
//!
//! - [`interp`]: resampling matrices with OpenCV / PyTorch conventions (shared by the network and
//!   its pre- and post-processing).
//! - `dav2` (cargo feature `dav2`): Depth Anything V2 (DINOv2 ViT + DPT head) on candle, loading
//!   the official checkpoint names from a local safetensors file; writes the monocular prior.
//! - [`features`], [`triangulate`], [`reference`]: reference geometry from the known cameras —
//!   corners matched along epipolar lines between training cameras, tracked through time within
//!   each camera, triangulated with per-point confidence and written as the scene's reference.
//! - [`mast3r`]: the public UniFusion pipeline's reference, MASt3R-SfM dense point maps with
//!   confidence, placed in the scene's world by a similarity fitted to the cameras.

#[cfg(feature = "dav2")]
pub mod dav2;
pub mod features;
pub mod interp;
pub mod mast3r;
pub mod reference;
pub mod triangulate;
