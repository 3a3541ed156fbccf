//! Stage 1 settings. Defaults follow the paper (§3, appendix "Losses"); values the paper does
//! not give come from the public code, as docs/METHOD.md §1 lists them. Every preset is a named
//! set of overrides; `--config <toml>` and flags override a preset.

use serde::{Deserialize, Serialize};

/// How time enters the per-view field (paper Table 4 ablations).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Temporal {
    /// (a) per-frame MAtCha: an independent field per (view, frame).
    PerFrame,
    /// (b) one field per view with a Fourier time embedding as extra MLP input.
    TimeEmbedding,
    /// (c)-(e) one field per view with ResField residual weights (paper eq. 5-7).
    ResField,
}

/// Which scale-and-shift-invariant loss (paper eq. 9-10 vs the public code).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SsiKind {
    /// Median / mean-absolute-deviation normalisation of both maps, L1 (paper eq. 9-10).
    MedianMad,
    /// Least-squares scale/shift of the prediction onto the initial depth, then L1 (public code).
    LeastSquares,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignConfig {
    pub iterations: usize,
    /// Timestamps per iteration, each with all its views (public code: 2).
    pub frames_per_iter: usize,
    /// Gradient accumulation steps per Adam update (public code: 2).
    pub accumulation: usize,
    pub temporal: Temporal,
    /// ResField rank R (paper: 8; public code: 4).
    pub rank: usize,
    /// Hidden layer widths (paper: 3 x 64; public code: 5 x 256).
    pub hidden: Vec<usize>,
    /// Whether the output layer also carries a residual (public code: every layer).
    pub resfield_on_output: bool,
    /// Multi-resolution chart encoding levels as fractions of (H, W) (MAtCha).
    pub grid_levels: Vec<f64>,
    pub grid_channels: usize,
    /// Depth-encoding bins (MAtCha 30, UniFusion code 60).
    pub depth_bins: usize,
    /// Scene extent after normalisation (MAtCha: 5).
    pub target_extent: f64,
    /// Loss weights (paper eq. 11 / appendix: 4, 5, 5, 1).
    pub w_struct: f64,
    pub w_match: f64,
    pub w_order: f64,
    pub w_ssi: f64,
    /// The share of L_order's gradient that goes into the surface it is compared with (the
    /// sampled d_j of eq. 8); the point (z_{j<-k}) always gets all of its own. 1 is the
    /// paper's loss as written: it has a trivial minimum where every depth shrinks toward its
    /// camera, which only the fit term holds off, so with a sparse reference far geometry is
    /// compressed; 0 expands it instead (docs/BENCHMARKS.md, "L_order with a sparse
    /// reference").
    pub order_surface_share: f64,
    /// Violations of L_order's relative hinge above this (in (0, 1]) count at this value and
    /// pass no gradient. 1 is the paper's loss (the hinge is below 1 wherever it applies). A
    /// point far in front of another view's surface is mostly a depth that is itself wrong;
    /// its full gradient pulls that surface toward its camera, which can cascade into a
    /// collapse to zero depth (docs/BENCHMARKS.md, session 13).
    pub order_max_violation: f64,
    /// L_consist's weight (our change, not in the paper; 0 = off): the two-sided companion of
    /// L_order that pulls two views' depths together where one's point lies within
    /// `consist_band` of the other's surface (`losses::consistency`).
    pub w_consist: f64,
    /// L_consist's band: relative gaps |h| at or above it (occlusions, gross errors) pass no
    /// gradient, in (0, 1].
    pub consist_band: f64,
    pub ssi: SsiKind,
    /// Confidence regulariser alpha of L_fit (MAtCha: 0.2).
    pub fit_alpha: f64,
    /// Weight L_fit by the reference confidence as well as the learned one.
    pub fit_use_ref_conf: bool,
    /// Our change (not in the paper; 0 = off): L_fit's weight at a reference pixel times the
    /// Cauchy weight 1 / (1 + (ln(D_ref / D0) / s)^2) of its residual to the initial depth D0,
    /// s this. L_fit is an L1 loss, which the field's local capacity meets exactly at every
    /// point, outliers too: a triangulated reference has ~12 % points more than 5 % off, and
    /// Stage 1 moved them from ~3 % (the init) to ~27 % (docs/BENCHMARKS.md, session 27). D0 is
    /// fitted robustly to the reference (`init_smooth`), so its residual tells outliers apart.
    pub fit_init_cauchy: f64,
    /// Structure terms inside L_struct.
    pub w_normal: f64,
    pub w_curvature: f64,
    /// Depth-gradient L1 term (named in the paper, off in the public code).
    pub w_depth_grad: f64,
    /// Regularisers: L2 of spatial encodings, TV of the depth encoding.
    pub w_enc_l2: f64,
    pub w_depth_tv: f64,
    /// Smooth correction of the initial depth (our change, `init_smooth`; not in the paper):
    /// cosine basis functions per axis of a multiplicative field fitted robustly to the
    /// reference after the affine fit (0 = the paper's affine init only).
    pub init_smooth: usize,
    /// Its ridge penalty on the non-constant terms (measured on the synth suite: 1).
    pub init_smooth_ridge: f64,
    /// The affine init's slope by reduced major axis instead of the paper's weighted least
    /// squares (our change, `init::fit_affine`): with a triangulated reference the
    /// least-squares slope comes out flattened.
    pub init_rma: bool,
    /// A per-view response exponent of the prior (our change, `init::response_exponent`; not
    /// in the paper): the affine init fits the prior's value raised to p, one p per view for
    /// all its frames, chosen from [1 - x, 1 + x] in steps of 0.05 by the reference's robust
    /// residual; x = 0 is the paper's affine map of the prior itself. Off in every preset: it
    /// gained on the suite's 3-camera scenes and lost more on a held-out seed
    /// (docs/BENCHMARKS.md, session 34).
    pub init_exponent: f64,
    /// Colour-guided weighted median of the prior before the init (our change, not in the
    /// paper; `prior_median`): the window radius in pixels, 0 = off. Moves the prior's soft or
    /// bled depth edges to the image's colour edges.
    pub prior_median_radius: usize,
    /// Its colour scale s_c (RGB in [0, 1]).
    pub prior_median_colour: f64,
    /// Colour-guided temporal weighted median of the aligned depth (our change, not in the
    /// paper; `temporal_median`): the window's half-width K in frames, 0 = off. Takes out of
    /// each view's depth what changes in one frame under an unchanged colour (a moving
    /// figure's per-frame prior scale, per-frame init error). The cameras are fixed.
    pub temporal_median_frames: usize,
    /// Its spatial radius in pixels (the window is (2r+1)^2 pixels x 2K+1 frames), 0 = each
    /// pixel with itself only.
    pub temporal_median_radius: usize,
    /// Its colour scale s_c (RGB in [0, 1]).
    pub temporal_median_colour: f64,
    /// Match threshold |z_j(P) - D_j| < match_tol * E when building correspondences.
    pub match_tol: f64,
    /// At most this many correspondences per (frame, view pair).
    pub max_matches: usize,
    /// Learning rates (public code: 1e-2 encodings, 1e-3 MLP / ResField / confidence),
    /// cosine decay to lr_final; Adam eps 1e-15.
    pub lr_encoding: f64,
    pub lr_mlp: f64,
    pub lr_final: f64,
    pub adam_eps: f64,
    pub seed: u64,
    /// Write a checkpoint every N iterations (0 = never).
    pub checkpoint_every: usize,
    /// Loss curve sampling interval.
    pub log_every: usize,
}

impl Default for AlignConfig {
    fn default() -> Self {
        AlignConfig {
            iterations: 10_000,
            frames_per_iter: 2,
            accumulation: 1,
            temporal: Temporal::ResField,
            rank: 8,
            hidden: vec![64, 64, 64],
            resfield_on_output: false,
            grid_levels: vec![0.05, 0.1, 0.2, 0.4],
            grid_channels: 8,
            depth_bins: 60,
            target_extent: 5.0,
            w_struct: 4.0,
            w_match: 5.0,
            w_order: 5.0,
            w_ssi: 1.0,
            order_surface_share: 1.0,
            order_max_violation: 1.0,
            w_consist: 0.0,
            consist_band: 0.05,
            ssi: SsiKind::MedianMad,
            fit_alpha: 0.2,
            fit_use_ref_conf: true,
            fit_init_cauchy: 0.0,
            w_normal: 1.0,
            w_curvature: 1.0,
            w_depth_grad: 0.0,
            w_enc_l2: 1e-2,
            w_depth_tv: 1e-2,
            init_smooth: 0,
            init_smooth_ridge: 1.0,
            init_rma: false,
            init_exponent: 0.0,
            prior_median_radius: 0,
            prior_median_colour: 0.05,
            temporal_median_frames: 0,
            temporal_median_radius: 0,
            temporal_median_colour: 0.05,
            match_tol: 0.05,
            max_matches: 4000,
            lr_encoding: 1e-2,
            lr_mlp: 1e-3,
            lr_final: 5e-6,
            adam_eps: 1e-15,
            seed: 0,
            checkpoint_every: 500,
            log_every: 10,
        }
    }
}

/// The preset `align` and `demo` run when none is named: the one that measures best on the
/// `bench quality` suite (docs/BENCHMARKS.md, session 12); `paper` keeps the paper's numbers.
pub const DEFAULT_PRESET: &str = "fast";

/// Names accepted by `--preset`.
pub const PRESETS: [&str; 8] = ["paper", "fast", "official", "ablation-a", "ablation-b", "ablation-c", "ablation-d", "ablation-e"];

/// The `fast` preset takes the reduced-major-axis slope (`init_rma`) on scenes with at most
/// this many training cameras. With 6, where the points of a chart span most of the image's
/// disparity range and Stage 1 moves the depth far from its init, least squares measured
/// better (docs/BENCHMARKS.md, session 29), and on the two 5-camera scenes measured.
pub const RMA_MAX_CAMERAS: usize = 4;

impl AlignConfig {
    /// `preset(name)` for a scene with `cameras` training cameras: the one camera-count rule,
    /// `fast` without `init_rma` above [`RMA_MAX_CAMERAS`]. Overrides (`--config`, flags) go
    /// on top, so `init_rma = true` still takes it on any scene.
    pub fn preset_for(name: &str, cameras: usize) -> Option<AlignConfig> {
        let mut c = AlignConfig::preset(name)?;
        if name == "fast" && cameras > RMA_MAX_CAMERAS {
            c.init_rma = false;
        }
        Some(c)
    }

    pub fn preset(name: &str) -> Option<AlignConfig> {
        let mut c = AlignConfig::default();
        match name {
            "paper" | "ablation-e" => {}
            // The paper's model and losses in the 5-minute budget on the default synth scene:
            // 3000 single-timestamp iterations (the same compute as 1500 of the paper's
            // two-timestamp ones), a stronger depth-order weight (40; the public code uses
            // 25 effective) to make up for the shorter schedule (docs/BENCHMARKS.md), and half
            // the order loss's surface-side gradient.
            "fast" => {
                c.iterations = 3000;
                c.frames_per_iter = 1;
                c.w_order = 40.0;
                // Half of L_order's surface-side gradient: unbiased in scale with a sparse
                // (triangulated) reference, where the exact gradient shrinks far geometry;
                // equal with a dense one (docs/BENCHMARKS.md, "L_order with a sparse reference").
                c.order_surface_share = 0.5;
                // The affine init's smooth scale error removed from the reference first
                // (docs/BENCHMARKS.md, session 12: aligned AbsRel 0.0581 -> 0.0546 with a
                // triangulated reference, 0.0231 -> 0.0222 with the dense simulated one).
                c.init_smooth = 4;
                // The affine init's slope by reduced major axis: a triangulated reference's
                // errors flatten a least-squares slope (docs/BENCHMARKS.md, sessions 26, 29);
                // `preset_for` drops it above RMA_MAX_CAMERAS.
                c.init_rma = true;
                // L_fit's reference points weighted by their agreement with the robust init
                // (3 %, the init's Cauchy scale) (docs/BENCHMARKS.md, session 27).
                c.fit_init_cauchy = 0.03;
                // L_order's hinge truncated at 0.2: with a spatially varying prior scale the
                // full hinge collapses depth toward the cameras (3 cameras: AbsRel 0.197 ->
                // 0.443); truncated, 0.192, and neutral where the prior has no such error
                // (0.0948 -> 0.0955) (docs/BENCHMARKS.md, session 13).
                c.order_max_violation = 0.2;
                // L_consist (ours): every covisible pixel pulls two views' depths together,
                // where L_fit and L_match hold only the reference's pixels. Weight from
                // {400, 2000, 4000, 16000} on four suite scenes; over the suite (45 scenes,
                // triangulated reference) better on nearly every scene (docs/BENCHMARKS.md,
                // session 31).
                c.w_consist = 4000.0;
                // The prior's bled and soft depth edges moved to the image's colour edges
                // (ours): over the suite better on the `bleed` family by 7-13 % and on the
                // mean, -3.8 % (docs/BENCHMARKS.md, session 32). r = 5 removes a 2-pixel bleed.
                c.prior_median_radius = 5;
                // What changes in one frame under an unchanged colour taken out of the aligned
                // depth (ours): over the suite -1.9 / -4.4 / -4.8 % with 3 / 4 / 6 cameras,
                // the `dynamic` family's moving figures most (docs/BENCHMARKS.md, session 33).
                // K from {1, 2, 3, 5} and s_c from {0.05, 0.1, 0.2} at r = 0, then r from {0, 1, 2}.
                c.temporal_median_frames = 3;
                c.temporal_median_radius = 1;
            }
            "official" => {
                c.iterations = 5000;
                c.accumulation = 2;
                c.rank = 4;
                c.w_ssi = 2.0;
                c.w_order = 25.0;
                c.hidden = vec![256; 5];
                c.resfield_on_output = true;
                c.ssi = SsiKind::LeastSquares;
            }
            "ablation-a" => {
                c.temporal = Temporal::PerFrame;
                c.w_order = 0.0;
                c.w_ssi = 0.0;
            }
            "ablation-b" => {
                c.temporal = Temporal::TimeEmbedding;
                c.w_order = 0.0;
                c.w_ssi = 0.0;
            }
            "ablation-c" => {
                c.w_order = 0.0;
                c.w_ssi = 0.0;
            }
            "ablation-d" => c.w_ssi = 0.0,
            _ => return None,
        }
        Some(c)
    }

    /// Applies a TOML file of overrides on top of `self`.
    pub fn with_toml(&self, text: &str) -> Result<AlignConfig, String> {
        let mut base = toml::Value::try_from(self).map_err(|e| e.to_string())?;
        let over: toml::Value = toml::from_str(text).map_err(|e| e.to_string())?;
        if let (Some(b), Some(o)) = (base.as_table_mut(), over.as_table()) {
            for (k, v) in o {
                b.insert(k.clone(), v.clone());
            }
        }
        base.try_into().map_err(|e: toml::de::Error| e.to_string())
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.iterations == 0 || self.frames_per_iter == 0 || self.accumulation == 0 {
            return Err("iterations, frames_per_iter and accumulation must be positive".into());
        }
        if self.hidden.is_empty() || self.grid_levels.is_empty() || self.grid_channels == 0 || self.depth_bins < 2 {
            return Err("model sizes must be positive".into());
        }
        // Upper bounds well beyond any published configuration (the public code's widest is
        // 5 x 256, rank 8, 60 bins), so that a typo cannot ask for unbounded memory.
        for (n, v, max) in [
            ("rank", self.rank, 256),
            ("grid_channels", self.grid_channels, 256),
            ("depth_bins", self.depth_bins, 4096),
            ("frames_per_iter", self.frames_per_iter, 4096),
            ("hidden layers", self.hidden.len(), 32),
            ("init_smooth", self.init_smooth, 8),
            ("prior_median_radius", self.prior_median_radius, 32),
            ("temporal_median_frames", self.temporal_median_frames, 64),
            ("temporal_median_radius", self.temporal_median_radius, 16),
        ] {
            if v > max {
                return Err(format!("{n} = {v} is more than the supported {max}"));
            }
        }
        if let Some(&w) = self.hidden.iter().find(|&&w| w == 0 || w > 4096) {
            return Err(format!("hidden layer width {w} is not between 1 and 4096"));
        }
        if !(self.order_max_violation > 0.0 && self.order_max_violation <= 1.0) {
            return Err(format!("order_max_violation must be in (0, 1], got {}", self.order_max_violation));
        }
        if !(self.consist_band > 0.0 && self.consist_band <= 1.0) {
            return Err(format!("consist_band must be in (0, 1], got {}", self.consist_band));
        }
        if !(self.target_extent > 0.0 && self.target_extent.is_finite()) {
            return Err(format!("target_extent must be a positive number, got {}", self.target_extent));
        }
        if let Some(&g) = self.grid_levels.iter().find(|&&g| !(g > 0.0 && g <= 4.0)) {
            return Err(format!("grid level {g} is not a fraction of the image size in (0, 4]"));
        }
        for (n, v) in [
            ("w_struct", self.w_struct),
            ("w_match", self.w_match),
            ("w_order", self.w_order),
            ("w_consist", self.w_consist),
            ("w_ssi", self.w_ssi),
            ("lr_mlp", self.lr_mlp),
            ("lr_encoding", self.lr_encoding),
            ("init_smooth_ridge", self.init_smooth_ridge),
            ("fit_init_cauchy", self.fit_init_cauchy),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{n} must be finite and non-negative"));
            }
        }
        if !(self.init_exponent >= 0.0 && self.init_exponent < 1.0) {
            return Err(format!("init_exponent must be in [0, 1), got {}", self.init_exponent));
        }
        for (n, v) in [("prior_median_colour", self.prior_median_colour), ("temporal_median_colour", self.temporal_median_colour)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{n} must be a positive number, got {v}"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_toml_overrides() {
        for p in PRESETS {
            AlignConfig::preset(p).unwrap().validate().unwrap();
        }
        let paper = AlignConfig::preset("paper").unwrap();
        assert_eq!(
            (paper.w_struct, paper.w_match, paper.w_order, paper.w_ssi, paper.rank, paper.iterations),
            (4.0, 5.0, 5.0, 1.0, 8, 10_000)
        );
        let c = paper.with_toml("iterations = 7\nw_order = 2.5\n").unwrap();
        assert_eq!((c.iterations, c.w_order, c.rank), (7, 2.5, 8));
        assert!(paper.with_toml("no_such_field = 1").is_err());
        assert!(AlignConfig::preset("nope").is_none());
        assert!(AlignConfig::preset_for("nope", 4).is_none());
        // The paper's L_order is the untruncated hinge; the cap must stay in (0, 1].
        assert_eq!((paper.order_max_violation, paper.order_surface_share), (1.0, 1.0));
        for bad in [0.0, -0.1, 1.5, f64::NAN] {
            let c = AlignConfig { order_max_violation: bad, ..AlignConfig::default() };
            assert!(c.validate().unwrap_err().contains("order_max_violation"), "{bad}");
        }
        // L_consist is ours: off in the paper's and the public code's presets; its band in (0, 1].
        for p in ["paper", "official"] {
            assert_eq!(AlignConfig::preset(p).unwrap().w_consist, 0.0, "{p}");
        }
        for bad in [0.0, -0.1, 1.5, f64::NAN] {
            let c = AlignConfig { consist_band: bad, ..AlignConfig::default() };
            assert!(c.validate().unwrap_err().contains("consist_band"), "{bad}");
        }
        assert!(AlignConfig { w_consist: -1.0, ..AlignConfig::default() }.validate().unwrap_err().contains("w_consist"));
        // The prior's colour-guided median is ours: off in the paper's and the public code's
        // presets and in the ablation rows (on in `fast`); its colour scale positive, its
        // radius bounded.
        assert_eq!(AlignConfig::preset("fast").unwrap().prior_median_radius, 5);
        for p in PRESETS.iter().filter(|&&p| p != "fast") {
            assert_eq!(AlignConfig::preset(p).unwrap().prior_median_radius, 0, "{p}");
        }
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            let c = AlignConfig { prior_median_colour: bad, ..AlignConfig::default() };
            assert!(c.validate().unwrap_err().contains("prior_median_colour"), "{bad}");
        }
        assert!(AlignConfig { prior_median_radius: 33, ..AlignConfig::default() }.validate().unwrap_err().contains("prior_median_radius"));
        // So is the temporal median of the aligned depth, likewise.
        let fast = AlignConfig::preset("fast").unwrap();
        assert_eq!((fast.temporal_median_frames, fast.temporal_median_radius), (3, 1));
        for p in PRESETS.iter().filter(|&&p| p != "fast") {
            assert_eq!(AlignConfig::preset(p).unwrap().temporal_median_frames, 0, "{p}");
        }
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            let c = AlignConfig { temporal_median_colour: bad, ..AlignConfig::default() };
            assert!(c.validate().unwrap_err().contains("temporal_median_colour"), "{bad}");
        }
        let c = AlignConfig { temporal_median_frames: 65, ..AlignConfig::default() };
        assert!(c.validate().unwrap_err().contains("temporal_median_frames"));
        let c = AlignConfig { temporal_median_radius: 17, ..AlignConfig::default() };
        assert!(c.validate().unwrap_err().contains("temporal_median_radius"));
        for bad in [-0.1, 1.0, f64::NAN] {
            let c = AlignConfig { init_exponent: bad, ..AlignConfig::default() };
            assert!(c.validate().unwrap_err().contains("init_exponent"), "{bad}");
        }
    }

    #[test]
    fn every_preset_keeps_the_prior_as_it_is() {
        // `init_exponent` measured worse on a held-out seed than it gained on the suite
        // (docs/BENCHMARKS.md, session 34): off in every preset at every camera count, and a
        // config turns it on.
        for p in PRESETS {
            for cams in [3, 4, 6] {
                assert_eq!(AlignConfig::preset_for(p, cams).unwrap().init_exponent, 0.0, "{p} {cams}");
            }
        }
        assert_eq!(AlignConfig::preset("fast").unwrap().with_toml("init_exponent = 0.4").unwrap().init_exponent, 0.4);
    }

    #[test]
    fn the_fast_preset_drops_the_reduced_major_axis_above_four_cameras_only() {
        let fast = AlignConfig::preset("fast").unwrap();
        assert!(fast.init_rma);
        for cams in 1..=RMA_MAX_CAMERAS {
            assert!(AlignConfig::preset_for("fast", cams).unwrap().init_rma, "{cams}");
        }
        for cams in [RMA_MAX_CAMERAS + 1, 6, 8] {
            let c = AlignConfig::preset_for("fast", cams).unwrap();
            assert!(!c.init_rma, "{cams}");
            // Nothing else moves, and an override puts it back.
            assert_eq!(AlignConfig { init_rma: true, ..c.clone() }, fast);
            assert!(c.with_toml("init_rma = true").unwrap().init_rma);
        }
        for p in PRESETS.iter().filter(|&&p| p != "fast") {
            assert_eq!(AlignConfig::preset_for(p, 6), AlignConfig::preset(p), "{p}");
        }
    }
}
