//! Reading and writing everything on disk: the scene directory of docs/INTERFACES.md (validated
//! into typed structures), the names of the stages' output directories ([`layout`]), npy
//! arrays, PNG images, PLY point clouds, and importers from nerfstudio / Blender
//! `transforms.json`, COLMAP (text and binary) and LLFF `poses_bounds.npy`.
//!
//! Every failure on user data is an [`Error`] whose message is one line naming the file and the
//! problem. Sizes a file declares are bounded before allocation and inputs must be regular
//! files ([`limits`]); writes go through [`atomic`] (temporary file, then rename); checkpoints
//! carry their kind, scene and checksum ([`checkpoint`]); a run's output directory is locked
//! and labelled with what wrote it ([`run_dir`]); external programs are found by [`programs`].

pub mod arrays;
pub mod atomic;
pub mod checkpoint;
mod error;
pub mod images;
pub mod import;
pub mod layout;
pub mod limits;
pub mod ply;
pub mod programs;
pub mod run_dir;
pub mod scene;

pub use error::{Error, Result};
pub use images::RgbImage;
pub use scene::{MonoKind, Scene, SceneJson};
