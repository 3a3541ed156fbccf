//! Stage 1 ablation rows (a)-(e) (paper Table 4) beside the default preset, and the three
//! Stage 2 variants, over synth seeds and training-camera counts, with the simulated (oracle)
//! reference or one triangulated from the images; or (`suite`) the default preset over the
//! fixed suite of prior error families x 3 / 4 / 6 cameras as one table. Prints the markdown
//! tables that docs/BENCHMARKS.md records.

use anyhow::Result;
use std::path::{Path, PathBuf};
use uf_align::AlignConfig;
use uf_recon::eval::TrainMetrics;

pub struct QualityBench {
    /// Synth seeds (medium difficulty).
    pub seeds: Vec<u64>,
    /// Training camera counts (the suite: 3, 4, 6); one table per count.
    pub cams: Vec<usize>,
    /// Scene size (`uf_synth::SynthConfig::preset`: tiny, small, default).
    pub synth_preset: String,
    /// Where the reference geometry comes from: the generator's simulated one (an oracle:
    /// derived from ground truth, and so are the matches built from it), or triangulated from
    /// the images by `prepare`, as for a real capture.
    pub reference: Reference,
    /// Error families added to the scenes' simulated prior (`synth --prior-errors`).
    pub prior_errors: Vec<String>,
    /// Stage 1 iterations of every ablation row (equal, so iterations per frame are equal).
    pub align_iters: usize,
    /// Stage 2 iterations of every variant (0 skips Stage 2).
    pub train_iters: usize,
    /// Residual ranks R for extra rows "(e) with R = r" (paper supplement, residual-rank
    /// study: R in {4, 8, 16}; row (e) itself is the paper's R = 8).
    pub ranks: Vec<usize>,
    /// Score every Stage 1 row by Stage 2 as well (paper Table 4 reports rows (a)-(e) by the
    /// backend's held-out PSNR / SSIM / LPIPS): variant (2), Def-2DGS with that row's depth.
    pub score_rows: bool,
    /// Working directory (scenes are generated once per seed and families, then reused).
    pub dir: PathBuf,
    /// Run the fixed suite instead ([`SUITE_CAMS`] x [`suite_families`], the default preset
    /// only, no Stage 2): one table, a row per (cameras, families), means over the seeds.
    pub suite: bool,
}

/// The suite's training-camera counts (issue 20).
pub const SUITE_CAMS: [usize; 3] = [3, 4, 6];

/// The suite's prior error sets: the generator's own error (per-chart affine + smooth bias)
/// alone, then with each family of `uf_synth::prior_errors` in turn.
pub fn suite_families() -> Vec<Vec<String>> {
    std::iter::once(Vec::new()).chain(uf_synth::prior_errors::NAMES.iter().map(|f| vec![f.to_string()])).collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reference {
    Oracle,
    Triangulated,
}

impl Reference {
    pub fn name(self) -> &'static str {
        match self {
            Reference::Oracle => "oracle (simulated from ground truth)",
            Reference::Triangulated => "triangulated from the images",
        }
    }
}

const ROWS: [(&str, &str); 5] = [
    ("ablation-a", "(a) per-frame MAtCha"),
    ("ablation-b", "(b) shared field + time embedding"),
    ("ablation-c", "(c) shared field + residual weights"),
    ("ablation-d", "(d) (c) + L_order"),
    ("ablation-e", "(e) (d) + L_ssi (full)"),
];

/// One Stage 1 row: its output folder, its label, the preset it runs and the rank override.
struct Row {
    dir: String,
    label: String,
    preset: &'static str,
    rank: Option<usize>,
}

/// The default preset's row (what `align` runs unless told otherwise).
fn default_row() -> Row {
    let p = uf_align::config::DEFAULT_PRESET;
    Row { dir: format!("default-{p}"), label: format!("default preset ({p})"), preset: p, rank: None }
}

/// The default preset, the five ablation rows, then one row (e) per extra rank (the paper's
/// R = 8 is row (e)).
fn rows(b: &QualityBench) -> Vec<Row> {
    let mut v = vec![default_row()];
    v.extend(ROWS.iter().map(|&(p, l)| Row { dir: p.to_string(), label: l.to_string(), preset: p, rank: None }));
    let base = AlignConfig::preset("ablation-e").expect("built-in preset").rank;
    let mut ranks = b.ranks.clone();
    ranks.sort_unstable();
    ranks.dedup();
    for r in ranks.into_iter().filter(|&r| r != base) {
        v.push(Row { dir: format!("ablation-e-rank{r}"), label: format!("(e) with rank R = {r}"), preset: "ablation-e", rank: Some(r) });
    }
    v
}

/// Ground-truth depth figures of one alignment: AbsRel (all pixels, and the pixels another
/// training camera sees), order violations, flicker, seconds.
#[derive(Clone, Copy)]
struct Depth {
    abs_rel: f64,
    abs_rel_covisible: f64,
    violations: f64,
    flicker: f64,
    seconds: f64,
}

impl Depth {
    fn of(g: &uf_align::outputs::GtMetrics, seconds: f64) -> Depth {
        Depth { abs_rel: g.abs_rel, abs_rel_covisible: g.abs_rel_covisible, violations: g.order_violation, flicker: g.flicker, seconds }
    }
}

/// The scene of one (seed, camera count), generated when absent (and its reference
/// triangulated when asked): one folder per (size, seed, cameras, families, reference), so
/// cached scenes are never reused across them.
fn scene(b: &QualityBench, families: &[String], seed: u64, cams: usize) -> Result<PathBuf> {
    let fam = if families.is_empty() { String::new() } else { format!("_{}", families.join("+")) };
    let tri = if b.reference == Reference::Triangulated { "_tri" } else { "" };
    let sd = b.dir.join(format!("{}_seed{seed}_c{cams}{fam}{tri}", b.synth_preset));
    let scene_dir = sd.join("scene");
    if !scene_dir.join("scene.json").exists() {
        let mut cfg = uf_synth::SynthConfig::preset(&b.synth_preset)
            .ok_or_else(|| anyhow::anyhow!("unknown synth preset '{}' (tiny, small, default)", b.synth_preset))?;
        (cfg.seed, cfg.cams) = (seed, cams);
        cfg.prior_errors = families.to_vec();
        // Generated and prepared beside the final folder, then moved: an interrupted run
        // leaves no half-prepared scene to be reused.
        let staging = sd.join("scene.partial");
        if staging.exists() {
            std::fs::remove_dir_all(&staging)?;
        }
        crate::synth::run(&cfg, &staging)?;
        if b.reference == Reference::Triangulated {
            let reference = crate::prepare::ReferenceSource::Triangulate(uf_prior::triangulate::TriangulateConfig::default());
            crate::prepare::run(&crate::prepare::PrepareJob { scene: staging.clone(), mono: None, reference })?;
        }
        std::fs::rename(&staging, &scene_dir)?;
    }
    Ok(sd)
}

/// Aligns the scene with every row; returns the init's figures and each row's: the affine
/// init (the paper's) from the first row without `init_smooth`, else the first row's own
/// (the suite's one row, whose init carries the smooth correction). Every row visits the
/// same number of (view, frame) pairs: `iters` of the paper's two-frame iterations, so a
/// one-frame preset (`fast`) runs twice as many.
fn align_rows(sd: &Path, seed: u64, iters: usize, rows: &[Row]) -> Result<(Depth, Vec<Depth>)> {
    let (mut affine, mut first) = (None, None);
    let mut out = Vec::new();
    let cameras = uf_io::Scene::train_cameras(&sd.join("scene"))?;
    for row in rows {
        let mut cfg = AlignConfig::preset_for(row.preset, cameras).expect("built-in preset");
        cfg.iterations = (iters * AlignConfig::default().frames_per_iter).div_ceil(cfg.frames_per_iter);
        cfg.checkpoint_every = 0;
        if let Some(r) = row.rank {
            cfg.rank = r;
        }
        let job = crate::align::AlignJob {
            scene: sd.join("scene"),
            out: sd.join(&row.dir),
            config: cfg,
            preset: row.preset.to_string(),
            resume: false,
            force: true,
            config_file: None,
        };
        let smooth = job.config.init_smooth > 0;
        let o = crate::align::run(&job)?;
        let (gi, ga) =
            (o.metrics.gt_init.expect("synth scenes have ground truth"), o.metrics.gt_aligned.expect("synth scenes have ground truth"));
        let i = Depth::of(&gi, f64::NAN);
        first.get_or_insert(i);
        if !smooth {
            affine.get_or_insert(i);
        }
        let d = Depth::of(&ga, o.seconds);
        eprintln!(
            "seed {seed} {}: AbsRel {:.4} violations {:.2}% flicker {:.4} ({:.0} s)",
            row.dir,
            d.abs_rel,
            100.0 * d.violations,
            d.flicker,
            d.seconds
        );
        out.push(d);
    }
    Ok((affine.or(first).expect("at least one row"), out))
}

/// The three variants of issue 16 (Def-2DGS, + aligned depth with the canonical init, +
/// per-frame surfels) trained on the full row's alignment.
fn train_variants(sd: &Path, seed: u64, iters: usize) -> Result<Vec<TrainMetrics>> {
    (0..uf_io::layout::VARIANTS.len()).map(|k| train_one(sd, ROWS[4].0, k, sd.join(uf_io::layout::VARIANTS[k].0), seed, iters)).collect()
}

/// Stage 2 variant `k` (default preset, black background) on the alignment in `sd/<align>`.
fn train_one(sd: &Path, align: &str, k: usize, out: PathBuf, seed: u64, iters: usize) -> Result<TrainMetrics> {
    let mut config = uf_recon::TrainConfig::preset("default").expect("built-in preset");
    config.iterations = iters;
    config.seed = seed;
    let job = crate::train::variant_job(k, &sd.join("scene"), &sd.join(align), out, config, crate::train::Background::Black, false);
    let m = crate::train::run(&job)?;
    println!("{}", crate::train::summary(&m));
    Ok(m)
}

/// Variant (2) (the paper's backend use: Def-2DGS supervised by the aligned depth, canonical
/// initialisation) on each row's alignment; row (e)'s is the variant run's own.
fn score_rows(sd: &Path, seed: u64, iters: usize, rows: &[Row], variants: &[TrainMetrics]) -> Result<Vec<TrainMetrics>> {
    rows.iter()
        .map(|row| match (row.dir == ROWS[4].0, variants.get(1)) {
            (true, Some(m)) => Ok(m.clone()),
            _ => train_one(sd, &row.dir, 1, sd.join(format!("{}-stage2", row.dir)), seed, iters),
        })
        .collect()
}

/// Means over the seeds; the ratios are the means of each seed's aligned / init.
fn print_depth_table(labels: &[Row], init: &[Depth], rows: &[Vec<Depth>]) {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let of = |v: &[Depth], f: fn(&Depth) -> f64| v.iter().map(f).collect::<Vec<f64>>();
    println!("\n| row | AbsRel | x init | order violations | x init | flicker | wall s |\n|---|---|---|---|---|---|---|");
    let (ia, iv, ifl) = (mean(&of(init, |d| d.abs_rel)), mean(&of(init, |d| d.violations)), mean(&of(init, |d| d.flicker)));
    println!("| affine init | {ia:.4} | 1 | {:.2}% | 1 | {ifl:.4} | - |", 100.0 * iv);
    for (ri, Row { label, .. }) in labels.iter().enumerate() {
        let v: Vec<Depth> = rows.iter().map(|seed| seed[ri]).collect();
        let ratio = |f: fn(&Depth) -> f64| mean(&v.iter().zip(init).map(|(a, i)| f(a) / f(i)).collect::<Vec<f64>>());
        println!(
            "| {label} | {:.4} | {:.2} | {:.2}% | {:.2} | {:.4} | {:.0} |",
            mean(&of(&v, |d| d.abs_rel)),
            ratio(|d| d.abs_rel),
            100.0 * mean(&of(&v, |d| d.violations)),
            ratio(|d| d.violations),
            mean(&of(&v, |d| d.flicker)),
            mean(&of(&v, |d| d.seconds))
        );
    }
}

/// One row per entry (`labels[k]` for `stage2[seed][k]`), means over the seeds; LPIPS (VGG
/// or AlexNet) when UNIFUSION_LPIPS names the weights, else "-".
fn print_stage2_table(title: &str, labels: &[&str], stage2: &[Vec<TrainMetrics>]) {
    println!("\n| {title} | held-out cams PSNR | SSIM | LPIPS | depth AbsRel | held-out frames PSNR | train views PSNR | splats | ms/iter |\n|---|---|---|---|---|---|---|---|---|");
    for (k, l) in labels.iter().enumerate() {
        let m = stage2.len() as f64;
        let avg = |f: &dyn Fn(&TrainMetrics) -> f64| stage2.iter().map(|r| f(&r[k])).sum::<f64>() / m;
        let opt = |present: bool, v: f64, digits: usize| if present { format!("{v:.digits$}") } else { "-".into() };
        let novel_time = opt(stage2[0][k].novel_time.is_some(), avg(&|r| r.novel_time.as_ref().map_or(f64::NAN, |m| m.psnr)), 2);
        let lpips = opt(stage2[0][k].novel_view.lpips.is_some(), avg(&|r| r.novel_view.lpips.unwrap_or(f64::NAN)), 3);
        println!(
            "| {l} | {:.2} | {:.3} | {lpips} | {:.4} | {novel_time} | {:.2} | {:.0} | {:.0} |",
            avg(&|r| r.novel_view.psnr),
            avg(&|r| r.novel_view.ssim),
            avg(&|r| r.novel_view.depth_abs_rel.unwrap_or(f64::NAN)),
            avg(&|r| r.train_views.psnr),
            avg(&|r| r.splats as f64),
            avg(&|r| r.ms_per_iter)
        );
    }
}

/// Runs every camera count and seed; per camera count prints the Stage 1 table (means over
/// the seeds), the Stage 2 variants and, with `score_rows`, every row scored by Stage 2.
pub fn run(b: &QualityBench) -> Result<()> {
    for f in &b.prior_errors {
        uf_synth::prior_errors::Family::named(f).map_err(anyhow::Error::msg)?;
    }
    if b.suite {
        anyhow::ensure!(b.prior_errors.is_empty(), "the suite runs every prior error family itself; drop --prior-errors");
        return run_suite(b);
    }
    let rows = rows(b);
    for &cams in &b.cams {
        let (mut init, mut depth, mut stage2, mut scored) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &seed in &b.seeds {
            let sd = scene(b, &b.prior_errors, seed, cams)?;
            let (i, r) = align_rows(&sd, seed, b.align_iters, &rows)?;
            init.push(i);
            depth.push(r);
            if b.train_iters > 0 {
                let v = train_variants(&sd, seed, b.train_iters)?;
                if b.score_rows {
                    scored.push(score_rows(&sd, seed, b.train_iters, &rows, &v)?);
                }
                stage2.push(v);
            }
        }
        let fam = if b.prior_errors.is_empty() { "none".to_string() } else { b.prior_errors.join(", ") };
        let (seeds, size, reference) = (&b.seeds, &b.synth_preset, b.reference.name());
        println!("\n{cams} training cameras, seeds {seeds:?}, {size} scenes, prior error families: {fam}; reference {reference}");
        print_depth_table(&rows, &init, &depth);
        if !stage2.is_empty() {
            let labels: Vec<&str> = uf_io::layout::VARIANTS.iter().map(|v| v.1).collect();
            print_stage2_table("Stage 2 variant", &labels, &stage2);
        }
        if !scored.is_empty() {
            let labels: Vec<&str> = rows.iter().map(|r| r.label.as_str()).collect();
            print_stage2_table("Stage 1 row, scored by Stage 2 variant (2)", &labels, &scored);
        }
    }
    Ok(())
}

/// The fixed suite: the default preset on every (cameras, families, seed), one table with a
/// row per (cameras, families) (means over the seeds) and the issue's bar counted per scene.
fn run_suite(b: &QualityBench) -> Result<()> {
    let row = default_row();
    let mut table = Vec::new();
    for &cams in &SUITE_CAMS {
        for fam in suite_families() {
            let mut per_seed = Vec::new();
            for &seed in &b.seeds {
                let sd = scene(b, &fam, seed, cams)?;
                let affine = paper_affine_init(&sd)?;
                let (init, d) = align_rows(&sd, seed, b.align_iters, std::slice::from_ref(&row))?;
                per_seed.push(SuiteScene { affine, init, aligned: d[0] });
            }
            table.push((cams, fam, per_seed));
        }
    }
    print_suite_table(b, &row.label, &table);
    Ok(())
}

/// The paper's affine initialisation of a scene (the `paper` preset's init: least squares,
/// no smooth correction), the issue's yardstick for the suite: `align` with one iteration.
fn paper_affine_init(sd: &Path) -> Result<Depth> {
    let mut config = AlignConfig::preset("paper").expect("built-in preset");
    (config.iterations, config.checkpoint_every) = (1, 0);
    let job = crate::align::AlignJob {
        scene: sd.join("scene"),
        out: sd.join("paper-affine-init"),
        config,
        preset: "paper".to_string(),
        resume: false,
        force: true,
        config_file: None,
    };
    let o = crate::align::run(&job)?;
    Ok(Depth::of(&o.metrics.gt_init.expect("synth scenes have ground truth"), f64::NAN))
}

/// One suite scene: the paper's affine init, the preset's own init, the aligned depth.
struct SuiteScene {
    affine: Depth,
    init: Depth,
    aligned: Depth,
}

/// What the suite table prints: per (cameras, families), the seeds' scenes.
type SuiteRow = (usize, Vec<String>, Vec<SuiteScene>);

fn print_suite_table(b: &QualityBench, label: &str, table: &[SuiteRow]) {
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
        s / n.max(1) as f64
    };
    let (size, reference) = (&b.synth_preset, b.reference.name());
    println!(
        "\nSuite: {label}, seeds {:?}, {size} scenes, reference {reference}, {} Stage 1 iterations (paper-equivalent)",
        b.seeds, b.align_iters
    );
    println!("(affine: the paper's affine init, `paper` preset; init: the preset's own, with its smooth correction when init_smooth > 0; covisible: pixels ground truth shows to another training camera)");
    println!("\n| cameras | prior error families | AbsRel affine init | preset init | aligned | x affine | covisible: affine | aligned | x affine | violations affine | aligned | x affine | scenes at the bar | wall s |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // The issue's bar, per scene: AbsRel <= 0.6x and order violations <= 0.5x the paper's
    // affine init.
    let at_bar = |s: &SuiteScene| s.aligned.abs_rel <= 0.6 * s.affine.abs_rel && s.aligned.violations <= 0.5 * s.affine.violations;
    // One table line over a set of scenes: means, ratios of means per scene, the bar count.
    let line = |cams: &str, fam: &str, v: &[&SuiteScene]| {
        let m = |f: &dyn Fn(&SuiteScene) -> f64| mean(&mut v.iter().map(|s| f(s)));
        println!(
            "| {cams} | {fam} | {:.4} | {:.4} | {:.4} | {:.2} | {:.4} | {:.4} | {:.2} | {:.2}% | {:.2}% | {:.2} | {} of {} | {:.0} |",
            m(&|s| s.affine.abs_rel),
            m(&|s| s.init.abs_rel),
            m(&|s| s.aligned.abs_rel),
            m(&|s| s.aligned.abs_rel / s.affine.abs_rel),
            m(&|s| s.affine.abs_rel_covisible),
            m(&|s| s.aligned.abs_rel_covisible),
            m(&|s| s.aligned.abs_rel_covisible / s.affine.abs_rel_covisible),
            100.0 * m(&|s| s.affine.violations),
            100.0 * m(&|s| s.aligned.violations),
            m(&|s| s.aligned.violations / s.affine.violations),
            v.iter().filter(|s| at_bar(s)).count(),
            v.len(),
            m(&|s| s.aligned.seconds),
        );
    };
    for (cams, fam, v) in table {
        let fam = if fam.is_empty() { "none".to_string() } else { fam.join(", ") };
        line(&cams.to_string(), &fam, &v.iter().collect::<Vec<_>>());
    }
    let all: Vec<&SuiteScene> = table.iter().flat_map(|(_, _, v)| v).collect();
    line("all", "all", &all);
}
