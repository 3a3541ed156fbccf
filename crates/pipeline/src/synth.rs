//! The ground-truth benchmark scene as a job: checks the sizes, then `uf_synth::generate`.

use anyhow::{bail, Result};
use std::path::Path;
use uf_synth::SynthConfig;

/// Writes the scene `cfg` describes into `out`; returns what was written.
pub fn run(cfg: &SynthConfig, out: &Path) -> Result<uf_synth::SynthReport> {
    use uf_io::limits::{MAX_CAMERAS, MAX_FRAMES};
    uf_io::limits::image_size(out, cfg.width, cfg.height)?;
    if cfg.frames == 0 || cfg.frames > MAX_FRAMES || cfg.cams + cfg.test_cams > MAX_CAMERAS {
        bail!("--frames must be 1-{MAX_FRAMES} and the cameras at most {MAX_CAMERAS} in all");
    }
    let pb = crate::progress::bar((cfg.cams + cfg.test_cams) as u64 * cfg.frames as u64, "synth");
    let rep = uf_synth::generate(cfg, out, &|| pb.inc(1)).map_err(anyhow::Error::msg)?;
    pb.finish_and_clear();
    Ok(rep)
}

/// The line `synth` prints.
pub fn summary(rep: &uf_synth::SynthReport, cfg: &SynthConfig, out: &Path) -> String {
    format!(
        "wrote {} ({} cameras x {} frames, {}x{}, {}{})",
        out.display(),
        rep.cameras,
        rep.frames,
        cfg.width,
        cfg.height,
        cfg.difficulty,
        rep.gltf_animation.as_ref().map(|n| format!(", glTF animation '{n}'")).unwrap_or_default(),
    )
}
