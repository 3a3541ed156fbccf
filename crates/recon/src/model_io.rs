//! The trained model directory: canonical Gaussians (gaussians.ply, 3DGS/2DGS layout),
//! deformation.json, model.json (settings), and a loss curve.

use crate::model::{DeformCache, Deformation};
use crate::train::{TrainConfig, Trainer};
use serde::{Deserialize, Serialize};
use std::path::Path;
use uf_io::Error;
use uf_splat::Gaussians;

#[derive(Serialize, Deserialize)]
pub struct ModelInfo {
    pub version: u32,
    pub iterations: usize,
    pub sh_degree: usize,
    pub frames: usize,
    /// Iterations of the static coarse stage; a model trained for fewer has no deformation.
    pub deformed: bool,
    pub config: TrainConfig,
    pub loss_curve: Vec<(usize, f64)>,
}

pub struct Model {
    pub gauss: Gaussians,
    pub deform: Option<Deformation>,
}

impl Model {
    /// Gaussians at a frame (canonical when there is no deformation).
    pub fn at(&self, frame: usize) -> Gaussians {
        match &self.deform {
            Some(d) => d.apply(&self.gauss, frame.min(d.frames.saturating_sub(1)), &mut DeformCache::default()),
            None => self.gauss.clone(),
        }
    }

    pub fn load(dir: &Path) -> Result<Model, Error> {
        let info_p = dir.join("model.json");
        let text = std::fs::read_to_string(&info_p).map_err(|e| Error::new(&info_p, format!("cannot read: {e}")))?;
        let info: ModelInfo = serde_json::from_str(&text).map_err(|e| Error::new(&info_p, format!("invalid model.json: {e}")))?;
        let mut gauss = Gaussians::read_ply(&dir.join("gaussians.ply"))?;
        gauss.sh_degree = info.sh_degree;
        let deform = if info.deformed {
            let p = dir.join("deformation.json");
            let t = std::fs::read_to_string(&p).map_err(|e| Error::new(&p, format!("cannot read: {e}")))?;
            Some(serde_json::from_str(&t).map_err(|e| Error::new(&p, format!("invalid deformation: {e}")))?)
        } else {
            None
        };
        Ok(Model { gauss, deform })
    }
}

pub fn save(t: &Trainer, frames: usize, dir: &Path) -> Result<(), Error> {
    t.gauss.write_ply(&dir.join("gaussians.ply"))?;
    let coarse = (t.cfg.coarse_fraction * t.cfg.iterations as f64) as usize;
    let deformed = t.iter > coarse;
    if deformed {
        uf_io::atomic::write_json(&dir.join("deformation.json"), &t.deform)?;
    }
    let info = ModelInfo { version: 1, iterations: t.iter, sh_degree: t.gauss.sh_degree, frames, deformed, config: t.cfg.clone(), loss_curve: t.curve.clone() };
    uf_io::atomic::write_json(&dir.join("model.json"), &info)
}
