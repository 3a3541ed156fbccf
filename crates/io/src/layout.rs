//! The file names of the directories the stages hand each other (docs/INTERFACES.md): the
//! alignment output Stage 1 writes and Stage 2 reads, the model directory Stage 2 writes and
//! render / export / eval / view read, and the run directory `demo` fills and `report` reads.
//! Every crate builds these paths here, so a file is named in one place. The scene directory
//! is [`crate::scene::Layout`].

use crate::scene::frame_name;
use std::path::{Path, PathBuf};

/// A resumable run's checkpoint inside its output directory.
pub const CHECKPOINT: &str = "checkpoint.bin";
/// The metrics a stage writes into its output directory.
pub const METRICS: &str = "metrics.json";

/// Stage 1's output: `depth/<cam>/<frame>.npy` (aligned z-depth, scene units),
/// `confidence/<cam>/<frame>.npy`, `init/<cam>/<frame>.npy` (the affine initialisation),
/// `points/<frame>.ply` (the fused cloud), `metrics.json` and, while it runs, `checkpoint.bin`.
#[derive(Clone, Debug)]
pub struct AlignDir {
    pub root: PathBuf,
}

impl AlignDir {
    pub fn new(root: &Path) -> AlignDir {
        AlignDir { root: root.to_path_buf() }
    }
    fn per_view(&self, kind: &str, cam: &str, f: usize) -> PathBuf {
        self.root.join(kind).join(cam).join(format!("{}.npy", frame_name(f)))
    }
    pub fn depth_dir(&self) -> PathBuf {
        self.root.join("depth")
    }
    pub fn depth(&self, cam: &str, f: usize) -> PathBuf {
        self.per_view("depth", cam, f)
    }
    pub fn confidence(&self, cam: &str, f: usize) -> PathBuf {
        self.per_view("confidence", cam, f)
    }
    pub fn init(&self, cam: &str, f: usize) -> PathBuf {
        self.per_view("init", cam, f)
    }
    pub fn points(&self, f: usize) -> PathBuf {
        self.root.join("points").join(format!("{}.ply", frame_name(f)))
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join(METRICS)
    }
    pub fn checkpoint(&self) -> PathBuf {
        self.root.join(CHECKPOINT)
    }
    /// Whether `root` looks like an alignment output (it has the depth folder Stage 2 reads).
    pub fn exists(&self) -> bool {
        self.depth_dir().is_dir()
    }
}

/// Stage 2's model directory: `gaussians.ply` (the canonical splats), `model.json` (config,
/// iterations, loss curve), `deformation.json` (when the deformation stage ran),
/// `lifespans.npy` (per-splat temporal opacity, when any splat has one), `metrics.json`,
/// `renders/test/<cam>/<frame>.png` and `.depth.npy`, `frames/` (export's default) and, while
/// it trains, `checkpoint.bin`.
#[derive(Clone, Debug)]
pub struct ModelDir {
    pub root: PathBuf,
}

impl ModelDir {
    pub fn new(root: &Path) -> ModelDir {
        ModelDir { root: root.to_path_buf() }
    }
    pub fn gaussians(&self) -> PathBuf {
        self.root.join("gaussians.ply")
    }
    pub fn model_json(&self) -> PathBuf {
        self.root.join("model.json")
    }
    pub fn deformation(&self) -> PathBuf {
        self.root.join("deformation.json")
    }
    pub fn lifespans(&self) -> PathBuf {
        self.root.join("lifespans.npy")
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join(METRICS)
    }
    pub fn checkpoint(&self) -> PathBuf {
        self.root.join(CHECKPOINT)
    }
    /// Where the held-out camera renders go.
    pub fn renders_test(&self) -> RenderDir {
        RenderDir::new(&self.root.join("renders").join("test"))
    }
    /// Export's default output folder.
    pub fn frames(&self) -> PathBuf {
        self.root.join("frames")
    }
    /// The files that make the directory loadable, which no other output may replace.
    pub fn own_files(&self) -> [PathBuf; 5] {
        [self.gaussians(), self.model_json(), self.deformation(), self.metrics(), self.checkpoint()]
    }
}

/// Renders of scene cameras: `<camera>/<frame>.png` and `<camera>/<frame>.depth.npy`
/// (`render --out`, a model's `renders/test/`).
#[derive(Clone, Debug)]
pub struct RenderDir {
    pub root: PathBuf,
}

impl RenderDir {
    pub fn new(root: &Path) -> RenderDir {
        RenderDir { root: root.to_path_buf() }
    }
    pub fn image(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join(cam).join(format!("{}.png", frame_name(f)))
    }
    pub fn depth(&self, cam: &str, f: usize) -> PathBuf {
        self.root.join(cam).join(format!("{}.depth.npy", frame_name(f)))
    }
    /// `render.json`: what the renders were drawn over (`RenderInfo`), so that `eval
    /// --renders` scores them against a scene's RGBA images composited onto the same colour.
    pub fn info(&self) -> PathBuf {
        self.root.join("render.json")
    }
}

/// A render folder's `render.json`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RenderInfo {
    /// The background colour the splats were composited over (linear [0, 1] RGB).
    pub background: [f64; 3],
}

/// The three Stage 2 variants a run compares (issue 16), as (folder, label).
pub const VARIANTS: [(&str, &str); 3] = [
    ("train_none", "(1) Def-2DGS (no depth)"),
    ("train_canonical", "(2) + aligned depth, canonical init"),
    ("train_aligned", "(3) + per-frame surfels (UniFusion)"),
];

/// A whole run as `demo` writes it: `scene/`, `align/`, one model directory per variant
/// ([`VARIANTS`]) and `report.html`.
#[derive(Clone, Debug)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: &Path) -> RunDir {
        RunDir { root: root.to_path_buf() }
    }
    pub fn scene(&self) -> PathBuf {
        self.root.join("scene")
    }
    pub fn align(&self) -> AlignDir {
        AlignDir::new(&self.root.join("align"))
    }
    pub fn model(&self, variant: &str) -> ModelDir {
        ModelDir::new(&self.root.join(variant))
    }
    pub fn report(&self) -> PathBuf {
        self.root.join("report.html")
    }
    /// Whether any stage's results are there (what a report needs).
    pub fn has_results(&self) -> bool {
        self.align().metrics().is_file() || VARIANTS.iter().any(|(d, _)| self.model(d).metrics().is_file())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are the interface (docs/INTERFACES.md): spelled out here once more on purpose.
    #[test]
    fn paths_follow_the_documented_layout() {
        let a = AlignDir::new(Path::new("/r/align"));
        assert_eq!(a.depth("cam0", 7), Path::new("/r/align/depth/cam0/00007.npy"));
        assert_eq!(a.confidence("cam0", 7), Path::new("/r/align/confidence/cam0/00007.npy"));
        assert_eq!(a.init("c", 12), Path::new("/r/align/init/c/00012.npy"));
        assert_eq!(a.points(3), Path::new("/r/align/points/00003.ply"));
        let m = ModelDir::new(Path::new("/m"));
        assert_eq!(m.renders_test().image("test00", 0), Path::new("/m/renders/test/test00/00000.png"));
        assert_eq!(m.renders_test().depth("test00", 0), Path::new("/m/renders/test/test00/00000.depth.npy"));
        assert_eq!(m.own_files().len(), 5);
        let r = RunDir::new(Path::new("/r"));
        assert_eq!(r.model("train_none").metrics(), Path::new("/r/train_none/metrics.json"));
        assert_eq!(r.align().root, Path::new("/r/align"));
    }
}
