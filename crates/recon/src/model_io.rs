//! The trained model directory: canonical Gaussians (gaussians.ply, 3DGS/2DGS layout),
//! deformation.json, lifespans.npy when some splats live only near one frame, model.json
//! (settings), and a loss curve.

use crate::config::TrainConfig;
use crate::deformation::{DeformCache, Deformation};
use crate::temporal::{self, Lifespan};
use crate::train::Trainer;
use serde::{Deserialize, Serialize};
use std::path::Path;
use uf_io::layout::ModelDir;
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

impl ModelInfo {
    /// `<dir>/model.json`.
    pub fn read(dir: &Path) -> Result<ModelInfo, Error> {
        let p = ModelDir::new(dir).model_json();
        let text = uf_io::limits::read_text(&p)?;
        serde_json::from_str(&text).map_err(|e| Error::new(&p, format!("invalid model.json: {e}")))
    }
}

pub struct Model {
    pub gauss: Gaussians,
    pub deform: Option<Deformation>,
    /// Per-splat lifespans (`lifespans.npy`, N x 2: centre frame, 1/sigma); empty = all static.
    pub life: Vec<Lifespan>,
    /// The background colour the model was trained with.
    pub background: [f64; 3],
    /// Frames of the scene it was trained on.
    pub frames: usize,
}

impl Model {
    /// Gaussians at a frame: the splats alive then, deformed (canonical when there is no
    /// deformation), opacity scaled by their lifespan.
    pub fn at(&self, frame: usize) -> Gaussians {
        let (idx, fac) = if self.life.is_empty() {
            ((0..self.gauss.len()).collect(), vec![1.0; self.gauss.len()])
        } else {
            temporal::active(&self.life, frame)
        };
        let sub = temporal::select(&self.gauss, &idx);
        let mut g = match &self.deform {
            Some(d) => d.apply(&sub, frame.min(d.frames.saturating_sub(1)), &mut DeformCache::default()),
            None => sub,
        };
        temporal::fade(&mut g, &fac);
        g
    }

    pub fn load(dir: &Path) -> Result<Model, Error> {
        let layout = ModelDir::new(dir);
        let info_p = layout.model_json();
        let info = ModelInfo::read(dir)?;
        if info.sh_degree > 3 {
            return Err(Error::new(&info_p, format!("sh_degree {} is not 0-3", info.sh_degree)));
        }
        let mut gauss = Gaussians::read_ply(&layout.gaussians())?;
        gauss.sh_degree = info.sh_degree;
        let deform = if info.deformed {
            let p = layout.deformation();
            let t = uf_io::limits::read_text(&p)?;
            Some(serde_json::from_str(&t).map_err(|e| Error::new(&p, format!("invalid deformation: {e}")))?)
        } else {
            None
        };
        let lp = layout.lifespans();
        let life = if lp.exists() {
            let a = uf_io::arrays::read_f32_2d(&lp, Some((gauss.len(), 2)))?;
            // Centre frame and 1/sigma (0 = static): finite, 1/sigma never negative.
            if let Some(k) = a.rows().into_iter().position(|r| !(r[0].is_finite() && r[1].is_finite() && r[1] >= 0.0)) {
                return Err(Error::new(&lp, format!("lifespan of splat {k} is not a finite frame and a non-negative 1/sigma")));
            }
            a.rows().into_iter().map(|r| [r[0] as f64, r[1] as f64]).collect()
        } else {
            Vec::new()
        };
        Ok(Model { gauss, deform, life, background: info.config.background, frames: info.frames.max(1) })
    }

    /// The model a trainer holds now, as `save` then `load` would give it (in f64: the PLY
    /// stores f32), to score a run while it trains.
    pub fn from_trainer(t: &Trainer, frames: usize) -> Model {
        Model {
            gauss: t.gauss.clone(),
            deform: deformed(t).then(|| t.deform.clone()),
            life: if t.life.iter().any(|l| l[1] > 0.0) { t.life.clone() } else { Vec::new() },
            background: t.cfg.background,
            frames: frames.max(1),
        }
    }
}

/// Whether the trainer is past its static coarse stage (its model has a deformation).
fn deformed(t: &Trainer) -> bool {
    t.iter > (t.cfg.coarse_fraction * t.cfg.iterations as f64) as usize
}

pub fn save(t: &Trainer, frames: usize, dir: &Path) -> Result<(), Error> {
    let layout = ModelDir::new(dir);
    t.gauss.write_ply(&layout.gaussians())?;
    let deformed = deformed(t);
    if deformed {
        uf_io::atomic::write_json(&layout.deformation(), &t.deform)?;
    }
    let lp = layout.lifespans();
    if t.life.iter().any(|l| l[1] > 0.0) {
        let v: Vec<f32> = t.life.iter().flat_map(|l| [l[0] as f32, l[1] as f32]).collect();
        uf_io::arrays::write_f32_2d(&lp, &uf_io::arrays::from_vec(t.life.len(), 2, v))?;
    } else if lp.exists() {
        std::fs::remove_file(&lp).map_err(|e| Error::new(&lp, format!("cannot remove stale file: {e}")))?;
    }
    let info = ModelInfo {
        version: 1,
        iterations: t.iter,
        sh_degree: t.gauss.sh_degree,
        frames,
        deformed,
        config: t.cfg.clone(),
        loss_curve: t.curve.clone(),
    };
    uf_io::atomic::write_json(&layout.model_json(), &info)
}
