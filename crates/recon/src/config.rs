//! Stage 2 training configuration (paper §3.3, appendix A.1; 2DGS, 3DGS and 4DGaussians
//! defaults), its schedules and its validation. Where density control starts and stops, the SH
//! schedule and the start of the normal terms are given at 2DGS's 30,000-iteration schedule and
//! scale with `iterations` (gsplat's `steps_scaler`); the density-control interval (one epoch of
//! the training views, at most 100) and the opacity-reset interval (3,000) do not: scaled down,
//! each round sees too few views and the resets leave too little recovery (measured on lego,
//! docs/BENCHMARKS.md).

use serde::{Deserialize, Serialize};

/// The iteration count the schedule fields below are stated at (2DGS / 3DGS: 30,000).
pub const REFERENCE_ITERATIONS: usize = 30_000;

/// Named training lengths (`--schedule`). `full` is 2DGS / 3DGS's 30,000; `default` and `fast`
/// are the lengths chosen by measurement on this CPU (docs/BENCHMARKS.md); `default` grows
/// with the training cameras of a capture that has many ([`ScheduleName::iterations_for`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ScheduleName {
    Fast,
    Default,
    Full,
}

impl ScheduleName {
    pub fn iterations(self) -> usize {
        match self {
            ScheduleName::Fast => 1_500,
            ScheduleName::Default => 5_000,
            ScheduleName::Full => REFERENCE_ITERATIONS,
        }
    }

    /// The length for a scene with `cameras` training cameras. `default`: 5,000 iterations,
    /// or [`DEFAULT_ITERATIONS_PER_CAMERA`] per camera where that is more, up to
    /// [`DEFAULT_MAX_ITERATIONS`]. Each step trains on one view, so a capture's views are
    /// visited `iterations / views` times: 5,000 suits the 3-8 cameras the tool is for, and an
    /// object seen by 100 cameras (NeRF-synthetic; 3DGS visits each 300 times) needs more
    /// (lego: 29.5 dB at 5,000, 30.2 at 12,000; docs/BENCHMARKS.md, session 28). `fast` and
    /// `full` are fixed.
    pub fn iterations_for(self, cameras: usize) -> usize {
        match self {
            ScheduleName::Default => (cameras * DEFAULT_ITERATIONS_PER_CAMERA).clamp(self.iterations(), DEFAULT_MAX_ITERATIONS),
            _ => self.iterations(),
        }
    }
}

/// Iterations per training camera of the `default` schedule on a capture with many cameras.
pub const DEFAULT_ITERATIONS_PER_CAMERA: usize = 120;
/// The `default` schedule's longest length (lego's 100 cameras reach it).
pub const DEFAULT_MAX_ITERATIONS: usize = 12_000;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Steps, one training view each. `train` without a length takes the `default` schedule
    /// for the scene's camera count (`ScheduleName::iterations_for`); this default is its
    /// 5,000.
    pub iterations: usize,
    /// Fraction of iterations in the static coarse stage (4DGaussians' coarse stage). A scene
    /// with one frame trains without deformation whatever this is.
    pub coarse_fraction: f64,
    /// D-SSIM weight (3DGS and 2DGS: 0.2). 0.6 gives lego +0.9 dB at 3,000 iterations and
    /// +0.7 at 12,000, but on the 4-camera Panoptic capture held-out SSIM 0.573 -> 0.512 with
    /// 2.9x the splats, and the demo scene's PSNR within 0.06 dB (docs/BENCHMARKS.md, session
    /// 28): the `dense` preset (the one for many cameras) takes 0.4. Its larger gradients also
    /// raise the densification statistic (more splats).
    pub lambda_dssim: f64,
    /// Depth supervision weight at the start and at the end (exponential decay).
    pub depth_weight: f64,
    pub depth_weight_final: f64,
    /// 2DGS distortion weight (0 = off).
    pub distortion_weight: f64,
    /// 2DGS normal-consistency weight (2DGS `lambda_normal` = 0.05).
    pub normal_weight: f64,
    /// Iteration (of the reference schedule) from which normal consistency is on (2DGS: 7,000).
    pub normal_from: usize,
    /// Priors from the aligned depth's normals (docs/METHOD.md §2, MAtCha's schedule): on the
    /// rendered normal and on the normal of the rendered depth; they decay with the depth weight.
    pub normal_prior_weight: f64,
    pub depth_normal_prior_weight: f64,
    /// Pixel stride of the initialisation from depth.
    pub init_stride: usize,
    /// Per-frame surfels for moving parts (`temporal`; our extension for large motion): static
    /// splats from the per-pixel temporal median of the aligned depth, and at every training
    /// frame splats where that frame's depth is nearer than the median by `dynamic_depth_tol`
    /// or its colour differs by `dynamic_colour_tol`, shown near their frame with a Gaussian
    /// lifespan of `dynamic_sigma` frames. `false`: the paper's single canonical-time init.
    pub dynamic_splats: bool,
    pub dynamic_depth_tol: f64,
    pub dynamic_colour_tol: f64,
    pub dynamic_stride: usize,
    pub dynamic_sigma: f64,
    /// Splats of the random initialisation (`--depth none` without reference geometry; 3DGS
    /// uses 100,000 on NeRF-synthetic).
    pub random_init: usize,
    /// Pixel stride of the initialisation from per-camera reference depth maps (scenes without
    /// reference points: the synth scenes' simulated references), as before this setting existed.
    pub reference_stride: usize,
    /// Highest SH degree (3DGS: 3).
    pub max_sh_degree: usize,
    /// Training cameras asked per SH coefficient of a colour channel (ours; 0 = off, as in the
    /// `official` / `paper` presets): the degree stops at the highest l whose (l + 1)^2
    /// coefficients have this many cameras each, since a view-dependent colour is fit from the
    /// directions a surface is seen from. 2 gives degree 0 for 3-7 cameras, 1 for 8-17, 2 for
    /// 18-31 and 3 from 32 (lego's 100 views). On the 4-camera demo scene degree 0 scores
    /// +0.3 dB held out over degree 3, where the extra bands fit the four views' colours
    /// (docs/BENCHMARKS.md, session 16).
    pub sh_cameras_per_coefficient: f64,
    /// Raise the SH degree every N reference iterations (3DGS: 1000).
    pub sh_interval: usize,
    /// Adaptive density control (3DGS / 2DGS `densify_and_prune`) from 500 until 15,000
    /// reference iterations (scaled; the `dense` preset: until 22,500), every `densify_every` iterations (absolute; 0 = one epoch
    /// of the training views, at most 100: 3DGS's 100 is one epoch of NeRF-synthetic's 100 views,
    /// and a round should average the gradient over the views once).
    pub densify_from: usize,
    pub densify_until: usize,
    pub densify_every: usize,
    /// Opacity reset interval in iterations (absolute; 3DGS: 3,000), while densifying.
    pub opacity_reset_every: usize,
    /// Mean norm of the screen-space gradient of a splat's projected centre over the views it
    /// was visible in, in NDC units (pixels x 2 / W and 2 / H, as 3DGS's viewspace gradient),
    /// above which it is cloned or split (3DGS / 2DGS: 0.0002; the default 0.0005 gives half the
    /// splats for 0.2 dB on lego at equal iterations, and more iterations at equal time on a CPU;
    /// the `dense` preset: 0.0008 with `densify_absgrad`, gsplat's pairing).
    pub densify_grad_threshold: f64,
    /// Densify by the sum of the pixels' absolute centre gradients (AbsGS, gsplat `absgrad`)
    /// rather than the norm of their sum: large splats over fine detail, whose pixel gradients
    /// cancel, split too (the `dense` preset; on lego more PSNR per splat than a lower threshold,
    /// on the sparse-view demo only more splats).
    pub densify_absgrad: bool,
    /// Clone when the larger scale is at most this fraction of the extent, else split into two
    /// children sampled from the splat with scales / 1.6 (3DGS percent_dense 0.01).
    pub percent_dense: f64,
    /// Prune splats below this opacity (3DGS and gsplat: 0.005, under the 0.01 an opacity reset
    /// leaves, so a reset does not prune by itself; 2DGS: 0.05, which relies on 100 iterations of
    /// recovery before the next round, too few in a scaled schedule).
    pub prune_opacity: f64,
    /// Opacity logits are kept at or below this after every step (ours; None = off, as in
    /// 3DGS and the `official` / `paper` presets). Rendering caps alpha at 0.99, so logits past
    /// ~7 (opacity 0.999) change a pixel by under 0.1 %, but there the sigmoid's slope (~e^-x)
    /// leaves a splat's opacity without a gradient: a floater that saturated stays opaque
    /// (docs/BENCHMARKS.md, "Floaters on lego": 7 keeps lego's test views free of them).
    pub max_opacity_logit: Option<f64>,
    /// After the first opacity reset, also prune splats whose screen radius exceeded this many
    /// pixels (3DGS / 2DGS: 20) or whose larger scale exceeds this fraction of the extent (0.1).
    pub prune_screen_radius: f64,
    pub prune_world_fraction: f64,
    /// Memory guard only: densification stops growing the model here (reported when hit).
    pub max_splats: usize,
    /// 3DGS learning rates; positions are scaled by the scene extent.
    pub lr_position: f64,
    pub lr_position_final: f64,
    pub lr_rotation: f64,
    pub lr_scaling: f64,
    pub lr_opacity: f64,
    pub lr_sh: f64,
    /// SH coefficients above degree 0. 3DGS: the DC rate / 20 (1.25e-4, the `official` and
    /// `paper` presets), for 30,000 iterations with degree 3 from 3,000; Adam moves a
    /// coefficient by about its rate per step, so in a schedule of a few thousand the bands
    /// barely leave zero. Default: the DC rate, +0.55 dB on lego at 1,500 iterations and +0.48
    /// at 5,000 (docs/BENCHMARKS.md, session 16); the highlights of lego's side views need it.
    pub lr_sh_rest: f64,
    /// A schedule shorter than 3DGS's 30,000 iterations multiplies the per-splat learning
    /// rates above by (30,000 / iterations)^this (never below 1): Adam moves a parameter by
    /// about lr per step, so a tenth of the steps at 3DGS's rates covers a tenth of the ground
    /// (measured on lego, docs/BENCHMARKS.md; the `dense` preset: 0.4). 0 (the default) =
    /// 3DGS's rates whatever the length: with 4 cameras the raised rates overfit the training
    /// views (-0.6 dB held out on the demo scene).
    pub lr_short_schedule_exponent: f64,
    /// 4DGaussians: grid 1.6e-3 -> 1.6e-4, deformation MLP 1.6e-4 -> 1.6e-5 (exponential),
    /// both times the scene extent (its `spatial_lr_scale`).
    pub lr_grid: f64,
    pub lr_grid_final: f64,
    pub lr_deform: f64,
    pub lr_deform_final: f64,
    /// Sizes of the deformation field (`[deform]` in TOML; `DeformSizes::four_dgaussians()`
    /// for 4DGaussians' own).
    pub deform: crate::deformation::DeformSizes,
    pub background: [f64; 3],
    /// Train on the rasteriser's unclamped colour, as 3DGS and 2DGS do (their loss reads the
    /// CUDA rasteriser's output, which is never clamped; only saved images are). false: the
    /// loss sees the colour clamped to [0, 1], which passes no gradient where a render
    /// overshoots (a bright splat over a white background).
    pub unclamped_colour: bool,
    /// Where a training image has an alpha map (scenes imported from RGBA sources, `alpha/`),
    /// render each step over a uniform random background colour and composite the target onto
    /// the same colour (nerfstudio splatfacto's `background_color = "random"`, gsplat's
    /// `random_bkgd`): a splat that paints the background is then seen against a colour it
    /// cannot match and fades, instead of filling the empty space with background-coloured
    /// surfels that veil the object from other views, and the model's alpha follows the
    /// photographs' (2.1x closer on lego at 50x50, crates/cli/tests/random_background.rs), so
    /// that it composites onto any background in a viewer. Off by default: on lego it scores
    /// 0.56 dB (1,500 iterations) and 0.35 dB (5,000) lower on the white test views, and
    /// 3DGS / 2DGS train NeRF-synthetic on the fixed `background` (`--white_background`; the
    /// `official` / `paper` presets) (docs/BENCHMARKS.md, session 20).
    pub random_background: bool,
    /// Rasteriser: "f32" (the SIMD path, default) or "f64" (the scalar reference the
    /// gradient tests check; 2-4x slower, for comparisons).
    pub rasteriser: uf_splat::Precision,
    pub seed: u64,
    /// Hold out every frame with index % stride == 1 (0 = none).
    pub holdout_frame_stride: usize,
    /// Checkpoint every N iterations (0 = never).
    pub checkpoint_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            iterations: ScheduleName::Default.iterations(),
            coarse_fraction: 0.2,
            lambda_dssim: 0.2,
            depth_weight: 1.0,
            depth_weight_final: 0.05,
            distortion_weight: 0.0,
            normal_weight: 0.05,
            normal_from: 7_000,
            normal_prior_weight: 0.2,
            depth_normal_prior_weight: 0.2,
            init_stride: 4,
            dynamic_splats: true,
            dynamic_depth_tol: 0.1,
            dynamic_colour_tol: 0.1,
            dynamic_stride: 2,
            dynamic_sigma: 0.6,
            random_init: 100_000,
            reference_stride: 8,
            max_sh_degree: 3,
            sh_cameras_per_coefficient: 2.0,
            sh_interval: 1_000,
            densify_from: 500,
            densify_until: 15_000,
            densify_every: 0,
            opacity_reset_every: 3_000,
            densify_grad_threshold: 0.0005,
            densify_absgrad: false,
            percent_dense: 0.01,
            prune_opacity: 0.005,
            max_opacity_logit: Some(7.0),
            prune_screen_radius: 20.0,
            prune_world_fraction: 0.1,
            max_splats: 2_000_000,
            lr_position: 1.6e-4,
            lr_position_final: 1.6e-6,
            lr_rotation: 1e-3,
            lr_scaling: 5e-3,
            lr_opacity: 5e-2,
            lr_sh: 2.5e-3,
            lr_sh_rest: 2.5e-3,
            lr_short_schedule_exponent: 0.0,
            lr_grid: 1.6e-3,
            lr_grid_final: 1.6e-4,
            lr_deform: 1.6e-4,
            lr_deform_final: 1.6e-5,
            deform: Default::default(),
            background: [0.0; 3],
            unclamped_colour: false,
            random_background: false,
            rasteriser: uf_splat::Precision::F32,
            seed: 0,
            holdout_frame_stride: 0,
            checkpoint_every: 500,
        }
    }
}

/// Training cameras above which a capture counts as many views of one object: `train`
/// without `--preset` takes `dense` there ([`TrainConfig::preset_for`]), and the `default`
/// schedule grows past its 5,000 iterations at 120 per camera from the next count up.
pub const MANY_CAMERAS: usize = 41;

/// Names `TrainConfig::preset` knows (`unifusion train --preset`).
pub const PRESETS: [&str; 4] = ["default", "dense", "official", "paper"];

impl TrainConfig {
    /// A named configuration. `default`: the defaults above, chosen by measurement on this CPU
    /// on the sparse-camera scenes the tool is for (docs/BENCHMARKS.md). `dense`: for renders of
    /// captures with many views of one object (NeRF-synthetic): D-SSIM weight 0.4, no normal
    /// consistency (a 2DGS geometry term that costs lego 0.2-0.45 dB) and threshold 0.0003
    /// (more splats); lego at the default schedule's 12,000: 31.3 dB in 797 s against the
    /// defaults' 30.2 (docs/BENCHMARKS.md, session 28). Session 22's `dense` (AbsGS at 0.0008,
    /// raised learning rates) gave the defaults' 30.2 with 2.3x the splats. `official`: the
    /// public 2DGS / 3DGS / 4DGaussians training configuration, number for number: 30,000
    /// iterations, D-SSIM 0.2, threshold 0.0002 on the norm of the summed gradient, density
    /// control until 15,000, 2DGS's opacity cull 0.05, 3DGS's learning rates unscaled, the loss
    /// on the unclamped colour, 4DGaussians' deformation field. `paper` is `official` (the
    /// paper: "we follow official training configurations of respective baselines").
    pub fn preset(name: &str) -> Option<TrainConfig> {
        match name {
            "default" => Some(TrainConfig::default()),
            "dense" => {
                Some(TrainConfig { lambda_dssim: 0.4, normal_weight: 0.0, densify_grad_threshold: 0.0003, ..TrainConfig::default() })
            }
            "official" | "paper" => Some(TrainConfig {
                iterations: REFERENCE_ITERATIONS,
                lambda_dssim: 0.2,
                densify_grad_threshold: 0.0002,
                densify_absgrad: false,
                densify_until: 15_000,
                prune_opacity: 0.05,
                max_opacity_logit: None,
                lr_short_schedule_exponent: 0.0,
                unclamped_colour: true,
                random_background: false,
                lr_sh_rest: 2.5e-3 / 20.0,
                sh_cameras_per_coefficient: 0.0,
                deform: crate::deformation::DeformSizes::four_dgaussians(),
                ..TrainConfig::default()
            }),
            _ => None,
        }
    }

    /// The preset of a run that names none, for a scene with `cameras` training cameras:
    /// `dense` above [`MANY_CAMERAS`] (an object seen from all around, as NeRF-synthetic's
    /// 100 views: lego 31.3 dB against `default`'s 30.2), else `default`, measured best on the
    /// sparse-camera scenes the tool is for (docs/BENCHMARKS.md, session 28).
    pub fn preset_for(cameras: usize) -> &'static str {
        if cameras > MANY_CAMERAS {
            "dense"
        } else {
            "default"
        }
    }

    /// Reads TOML overrides of the defaults (unknown fields are errors).
    pub fn from_toml(text: &str) -> Result<TrainConfig, String> {
        Self::from_toml_over(&TrainConfig::default(), text)
    }

    /// Reads TOML overrides of `base` (a preset): fields the text names replace base's, tables
    /// ([deform]) field by field.
    pub fn from_toml_over(base: &TrainConfig, text: &str) -> Result<TrainConfig, String> {
        let describe = |e: toml::de::Error| {
            let line = e.span().map(|s| text.as_bytes()[..s.start.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1);
            let at = line.map(|l| format!("line {l}: ")).unwrap_or_default();
            format!("{at}{}", e.message().lines().next().unwrap_or("invalid TOML"))
        };
        let over: toml::Table = toml::from_str(text).map_err(describe)?;
        let mut merged = toml::Table::try_from(base).map_err(|e| e.to_string())?;
        for (k, v) in over {
            match (merged.get_mut(&k), v) {
                (Some(toml::Value::Table(into)), toml::Value::Table(t)) => into.extend(t),
                (_, v) => {
                    merged.insert(k, v);
                }
            }
        }
        // Errors (unknown fields, wrong types) come from the text's own parse, with its lines.
        toml::from_str::<TrainConfig>(text).map_err(describe)?;
        merged.try_into().map_err(|e: toml::de::Error| e.message().lines().next().unwrap_or("invalid TOML").to_string())
    }

    /// A reference-schedule iteration count scaled to this run (at least 1).
    pub fn steps(&self, reference: usize) -> usize {
        ((reference as f64 * self.iterations as f64 / REFERENCE_ITERATIONS as f64).round() as usize).max(1)
    }

    /// The factor on the per-splat learning rates for this schedule's length
    /// (`lr_short_schedule_exponent`).
    pub fn lr_factor(&self) -> f64 {
        (REFERENCE_ITERATIONS as f64 / self.iterations.max(1) as f64).max(1.0).powf(self.lr_short_schedule_exponent)
    }

    /// The SH degree a scene with `cameras` training cameras trains up to
    /// (`sh_cameras_per_coefficient`, never above `max_sh_degree`).
    pub fn sh_degree_for(&self, cameras: usize) -> usize {
        if self.sh_cameras_per_coefficient <= 0.0 {
            return self.max_sh_degree;
        }
        (0..=self.max_sh_degree)
            .rev()
            .find(|&l| ((l + 1) * (l + 1)) as f64 * self.sh_cameras_per_coefficient <= cameras as f64)
            .unwrap_or(0)
    }

    /// Iterations between density-control rounds with `views` training views.
    pub fn densify_interval(&self, views: usize) -> usize {
        if self.densify_every > 0 {
            self.densify_every
        } else {
            views.clamp(1, 100)
        }
    }

    /// Whether density control runs after iteration `iter` (1-based count of finished steps).
    pub fn densify_now(&self, iter: usize, views: usize) -> bool {
        iter >= self.steps(self.densify_from) && iter < self.steps(self.densify_until) && iter.is_multiple_of(self.densify_interval(views))
    }

    /// Whether opacities are reset after iteration `iter` (3DGS: every `opacity_reset_every`
    /// while densifying, and once at `densify_from` on a white background).
    pub fn reset_now(&self, iter: usize, white_background: bool) -> bool {
        let until = self.steps(self.densify_until);
        iter < until && (iter.is_multiple_of(self.opacity_reset_every) || (white_background && iter == self.steps(self.densify_from)))
    }

    /// Every problem with the values, as one line (the caller names the file).
    pub fn validate(&self) -> Result<(), String> {
        let pos =
            |name: &str, v: f64| if v > 0.0 && v.is_finite() { Ok(()) } else { Err(format!("{name} must be a positive number, got {v}")) };
        let nonneg = |name: &str, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be a non-negative number, got {v}"))
            }
        };
        let frac = |name: &str, v: f64| if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(format!("{name} must lie in [0, 1], got {v}")) };
        if self.iterations == 0 || self.iterations > 10_000_000 {
            return Err(format!("iterations must lie in 1..=10000000, got {}", self.iterations));
        }
        if self.init_stride == 0 || self.dynamic_stride == 0 || self.reference_stride == 0 {
            return Err("init_stride, dynamic_stride and reference_stride must be at least 1".into());
        }
        if self.init_stride > 4096 || self.dynamic_stride > 4096 || self.reference_stride > 4096 {
            return Err("init_stride, dynamic_stride and reference_stride must be at most 4096".into());
        }
        if self.sh_interval == 0 || self.opacity_reset_every == 0 {
            return Err("sh_interval and opacity_reset_every must be at least 1".into());
        }
        if self.max_sh_degree > 3 {
            return Err(format!("max_sh_degree must be at most 3, got {}", self.max_sh_degree));
        }
        if self.random_init > 10_000_000 || self.max_splats > 50_000_000 {
            return Err("random_init must be at most 10000000 and max_splats at most 50000000".into());
        }
        if self.dynamic_sigma <= 0.0 || !self.dynamic_sigma.is_finite() {
            return Err(format!("dynamic_sigma must be a positive number of frames, got {}", self.dynamic_sigma));
        }
        frac("coarse_fraction", self.coarse_fraction)?;
        frac("lr_short_schedule_exponent", self.lr_short_schedule_exponent)?;
        frac("lambda_dssim", self.lambda_dssim)?;
        frac("percent_dense", self.percent_dense)?;
        frac("prune_opacity", self.prune_opacity)?;
        if let Some(m) = self.max_opacity_logit.filter(|m| !m.is_finite() || *m <= 0.0) {
            return Err(format!("max_opacity_logit must be a positive number, got {m}"));
        }
        pos("prune_world_fraction", self.prune_world_fraction)?;
        pos("prune_screen_radius", self.prune_screen_radius)?;
        pos("densify_grad_threshold", self.densify_grad_threshold)?;
        for (n, v) in [
            ("depth_weight", self.depth_weight),
            ("distortion_weight", self.distortion_weight),
            ("normal_weight", self.normal_weight),
            ("normal_prior_weight", self.normal_prior_weight),
            ("depth_normal_prior_weight", self.depth_normal_prior_weight),
            ("dynamic_depth_tol", self.dynamic_depth_tol),
            ("dynamic_colour_tol", self.dynamic_colour_tol),
            ("sh_cameras_per_coefficient", self.sh_cameras_per_coefficient),
        ] {
            nonneg(n, v)?;
        }
        for (n, v) in [
            ("depth_weight_final", self.depth_weight_final),
            ("lr_position", self.lr_position),
            ("lr_position_final", self.lr_position_final),
            ("lr_rotation", self.lr_rotation),
            ("lr_scaling", self.lr_scaling),
            ("lr_opacity", self.lr_opacity),
            ("lr_sh", self.lr_sh),
            ("lr_sh_rest", self.lr_sh_rest),
            ("lr_grid", self.lr_grid),
            ("lr_grid_final", self.lr_grid_final),
            ("lr_deform", self.lr_deform),
            ("lr_deform_final", self.lr_deform_final),
        ] {
            pos(n, v)?;
        }
        self.deform.validate()?;
        if self.background.iter().any(|v| !(0.0..=1.0).contains(v)) {
            return Err("background components must lie in [0, 1]".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_scale_from_the_reference_and_keep_their_shape() {
        let full = TrainConfig { iterations: 30_000, densify_until: 15_000, ..Default::default() };
        assert_eq!(full.steps(500), 500);
        // 100 views (NeRF-synthetic): every 100 iterations, as 3DGS.
        assert!(
            full.densify_now(500, 100) && full.densify_now(14_900, 100) && !full.densify_now(15_000, 100) && !full.densify_now(550, 100)
        );
        // 16 views: one epoch; 400 views: at most 100; a set interval wins.
        assert_eq!((full.densify_interval(16), full.densify_interval(400)), (16, 100));
        assert_eq!(TrainConfig { densify_every: 7, ..Default::default() }.densify_interval(100), 7);
        assert!(full.reset_now(3_000, false) && full.reset_now(500, true) && !full.reset_now(500, false) && !full.reset_now(18_000, false));
        // Shorter: start and stop scale, the intervals do not (no reset before 3,000).
        let short = TrainConfig { iterations: 3_000, densify_until: 15_000, ..Default::default() };
        assert_eq!((short.steps(500), short.steps(15_000)), (50, 1_500));
        assert!(
            !short.densify_now(50, 100)
                && short.densify_now(100, 100)
                && short.densify_now(1_400, 100)
                && !short.densify_now(1_500, 100)
                && !short.densify_now(110, 100)
        );
        assert!(short.reset_now(50, true) && !short.reset_now(300, false) && !short.reset_now(1_000, false));
        // Learning rates: 3DGS's at 30,000 iterations and beyond, raised for shorter runs.
        let boost = |iterations, e| TrainConfig { iterations, lr_short_schedule_exponent: e, ..Default::default() }.lr_factor();
        assert_eq!((boost(30_000, 0.5), boost(60_000, 0.5), boost(3_000, 0.0)), (1.0, 1.0, 1.0));
        assert!((boost(3_000, 0.5) - 10f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_default_schedule_grows_with_many_cameras_only() {
        let d = ScheduleName::Default;
        assert_eq!([d.iterations_for(1), d.iterations_for(8), d.iterations_for(41)], [5_000; 3]);
        assert_eq!(d.iterations_for(50), 50 * DEFAULT_ITERATIONS_PER_CAMERA);
        assert_eq!([d.iterations_for(100), d.iterations_for(10_000)], [DEFAULT_MAX_ITERATIONS; 2]);
        assert_eq!((ScheduleName::Fast.iterations_for(100), ScheduleName::Full.iterations_for(4)), (1_500, 30_000));
        // The schedule starts growing just past the count where the preset turns to dense.
        assert_eq!((d.iterations_for(MANY_CAMERAS), d.iterations_for(MANY_CAMERAS + 1)), (5_000, 5_040));
        let by = TrainConfig::preset_for;
        assert_eq!([by(0), by(8), by(MANY_CAMERAS), by(MANY_CAMERAS + 1), by(100)], ["default", "default", "default", "dense", "dense"]);
    }

    #[test]
    fn presets_and_toml_over_a_preset() {
        let off = TrainConfig::preset("official").unwrap();
        assert_eq!((off.iterations, off.densify_grad_threshold, off.prune_opacity, off.densify_absgrad), (30_000, 0.0002, 0.05, false));
        assert_eq!(off.lambda_dssim, 0.2);
        assert_eq!((off.lr_factor(), off.deform.clone()), (1.0, crate::deformation::DeformSizes::four_dgaussians()));
        assert!(off.unclamped_colour && off.max_opacity_logit.is_none());
        assert!(off.validate().is_ok() && TrainConfig::preset("paper").is_some() && TrainConfig::preset("nope").is_none());
        let dense = TrainConfig::preset("dense").unwrap();
        assert!(dense.validate().is_ok() && dense.normal_weight == 0.0 && dense.lambda_dssim > off.lambda_dssim);
        // The text's fields replace the preset's, [deform] field by field; the rest stays.
        let c = TrainConfig::from_toml_over(&off, "iterations = 700\n[deform]\nwidth = 32\n").unwrap();
        assert_eq!((c.iterations, c.densify_grad_threshold, c.deform.width, c.deform.features), (700, 0.0002, 32, 32));
        let e = TrainConfig::from_toml_over(&off, "\n\nno_such = 1\n").unwrap_err();
        assert!(e.contains("line 3") && e.contains("no_such"), "{e}");
        assert!(TrainConfig::from_toml_over(&off, "iterations = \"many\"\n").is_err());
    }

    #[test]
    fn sh_degree_follows_the_camera_count() {
        // (l + 1)^2 coefficients x 2 cameras each: 1 -> 2, 4 -> 8, 9 -> 18, 16 -> 32 cameras.
        let d = TrainConfig::default();
        let by = |n| d.sh_degree_for(n);
        assert_eq!([by(1), by(4), by(7), by(8), by(17), by(18), by(31), by(32), by(100)], [0, 0, 0, 1, 1, 2, 2, 3, 3]);
        assert_eq!(TrainConfig { max_sh_degree: 1, ..Default::default() }.sh_degree_for(100), 1);
        // Off (the official and paper presets): the maximum whatever the count.
        let off = TrainConfig::preset("official").unwrap();
        assert_eq!((off.sh_degree_for(4), off.lr_sh_rest), (3, 2.5e-3 / 20.0));
    }

    #[test]
    fn validation_names_the_bad_field() {
        assert!(TrainConfig::default().validate().is_ok());
        let bad = TrainConfig { max_sh_degree: 4, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("max_sh_degree"));
        let bad = TrainConfig { lr_opacity: f64::NAN, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("lr_opacity"));
        let bad = TrainConfig { prune_opacity: 1.5, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("prune_opacity"));
        for m in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let bad = TrainConfig { max_opacity_logit: Some(m), ..Default::default() };
            assert!(bad.validate().unwrap_err().contains("max_opacity_logit"), "{m}");
        }
        assert_eq!(TrainConfig::from_toml("max_opacity_logit = 7.0").unwrap().max_opacity_logit, Some(7.0));
        assert!(TrainConfig::from_toml("no_such_field = 1").unwrap_err().contains("no_such_field"));
        // 4DGaussians' field sizes by TOML; sizes that would allocate without bound are refused.
        let c = TrainConfig::from_toml("[deform]\nfeatures = 32\nresolutions = [64, 128]\ntime_resolution = 25\n").unwrap();
        assert_eq!(c.deform, crate::deformation::DeformSizes::four_dgaussians());
        assert!(c.validate().is_ok());
        let c = TrainConfig::from_toml("[deform]\nfeatures = 256\nresolutions = [1024, 1024, 1024]\n").unwrap();
        assert!(c.validate().unwrap_err().contains("200 million"));
    }
}
