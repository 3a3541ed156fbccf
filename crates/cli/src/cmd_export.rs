//! `unifusion export`: a trained model's splats at one frame or at every frame of a range as
//! standard 3DGS/2DGS PLY files (a folder of per-frame PLYs is what Brush and other viewers
//! play as 4D), and with `--mesh` per-frame meshes by TSDF fusion of the rendered depth of the
//! training cameras (`uf_recon::mesh`).

use crate::cmd_render::protect_model_files;
use anyhow::{bail, Result};
use std::path::PathBuf;
use uf_io::import::d3dgs::FrameRange;
use uf_recon::mesh::{tsdf_mesh, MeshConfig};
use uf_recon::model_io::Model;

/// `all`, or A:B[:step].
fn parse_frames(s: &str) -> std::result::Result<FrameRange, String> {
    if s == "all" {
        Ok(FrameRange::ALL)
    } else {
        FrameRange::parse(s)
    }
}

#[derive(clap::Args)]
pub struct ExportArgs {
    #[arg(long)]
    model: PathBuf,
    /// One frame: writes one PLY (default <model>/frames/<frame>.ply).
    #[arg(long, conflicts_with = "frames", required_unless_present = "frames")]
    frame: Option<usize>,
    /// A sequence, `all` or A:B[:step]: writes <out>/<frame>.ply for each (default
    /// <model>/frames/).
    #[arg(long, value_parser = parse_frames)]
    frames: Option<FrameRange>,
    /// Output PLY (--frame) or folder (--frames).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write meshes by TSDF fusion of the rendered depth from the scene's training
    /// cameras: <out>.mesh.ply (--frame) or <out>/mesh/<frame>.ply (--frames).
    #[arg(long, requires = "scene")]
    mesh: bool,
    /// The scene the model was trained on (for --mesh).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Mesh grid: voxels along the longest side of the opaque splats' bounds.
    #[arg(long, default_value_t = MeshConfig::default().resolution)]
    mesh_resolution: usize,
    /// Mesh voxel size in scene units (overrides --mesh-resolution).
    #[arg(long)]
    voxel: Option<f64>,
    /// TSDF truncation in voxels (2DGS: 5).
    #[arg(long, default_value_t = MeshConfig::default().trunc_voxels)]
    trunc_voxels: f64,
    /// Rendered depths beyond this are not fused (scene units; default: the far side of the grid).
    #[arg(long)]
    max_depth: Option<f64>,
    /// With --frames: write into an --out that holds another kind of output, the export of
    /// another model, or files of no run.
    #[arg(long)]
    force: bool,
}

pub fn run_export(a: ExportArgs) -> Result<()> {
    let model = Model::load(&a.model)?;
    let frames: Vec<usize> = match (a.frame, a.frames) {
        (Some(f), _) => vec![f],
        (None, Some(r)) => r.select(model.frames),
        (None, None) => unreachable!("clap requires one"),
    };
    if let Some(f) = frames.iter().find(|&&f| f >= model.frames) {
        bail!("frame {f} is outside the model's {} frames", model.frames);
    }
    if frames.is_empty() {
        bail!("the frame selection is empty (the model has {} frames)", model.frames);
    }
    let positive = |v: Option<f64>| v.is_none_or(|v| v > 0.0 && v.is_finite());
    if !(a.mesh_resolution >= 8 && a.trunc_voxels > 0.0 && positive(a.voxel) && positive(a.max_depth)) {
        bail!("--mesh-resolution must be at least 8, --trunc-voxels, --voxel and --max-depth positive");
    }
    let scene = a.scene.as_ref().map(|p| uf_io::Scene::open(p)).transpose()?;
    let cams: Vec<uf_geom::Camera> =
        scene.as_ref().map_or(Vec::new(), |s| s.train_indices().into_iter().map(|i| s.cameras[i].clone()).collect());
    let cfg = MeshConfig {
        resolution: a.mesh_resolution,
        trunc_voxels: a.trunc_voxels,
        voxel: a.voxel,
        max_depth: a.max_depth,
        ..MeshConfig::default()
    };
    let sequence = a.frame.is_none();
    let base = a.out.clone().unwrap_or_else(|| uf_io::layout::ModelDir::new(&a.model).frames());
    let paths = |f: usize| -> (PathBuf, PathBuf) {
        if sequence {
            (base.join(format!("{f:05}.ply")), base.join("mesh").join(format!("{f:05}.ply")))
        } else {
            let p = a.out.clone().unwrap_or_else(|| base.join(format!("{f:05}.ply")));
            let m = p.with_extension("mesh.ply");
            (p, m)
        }
    };
    // Every output checked before anything is written.
    for &f in &frames {
        let (sp, mp) = paths(f);
        protect_model_files(&sp, &a.model)?;
        if let Some(sd) = &a.scene {
            uf_io::limits::output_outside(&sp, sd, "input")?;
            uf_io::limits::output_outside(&mp, sd, "input")?;
        }
    }
    // A sequence's folder belongs to the export of one model (a single PLY is one atomic file).
    let _claim = if sequence {
        let fp = uf_io::run_dir::file_fingerprint(&uf_io::layout::ModelDir::new(&a.model).model_json())?;
        Some(uf_io::run_dir::claim(&base, "export", &a.model, fp, a.force)?)
    } else {
        None
    };
    for &f in &frames {
        let (sp, mp) = paths(f);
        let g = model.at(f);
        g.write_ply(&sp)?;
        if a.mesh {
            let m = tsdf_mesh(&g, &cams, model.background, &cfg).map_err(|e| anyhow::anyhow!("{}: frame {f}: {e}", a.model.display()))?;
            uf_io::ply::write_mesh(&mp, &m.positions, &m.colors, &m.faces)?;
            println!(
                "frame {f}: {} splats -> {}, mesh {} vertices / {} faces -> {}",
                g.len(),
                sp.display(),
                m.positions.len(),
                m.faces.len(),
                mp.display()
            );
        } else if !sequence {
            println!("wrote {} splats at frame {f} -> {}", g.len(), sp.display());
        }
    }
    if sequence {
        println!("wrote {} frames -> {}", frames.len(), base.display());
    }
    Ok(())
}
