//! Stage 2 on a tiny synth scene: training from a checkpoint continues the same run (same
//! splats, lifespans, same loss curve); densification keeps the optimizer state and the
//! lifespans aligned with the splats.

use uf_recon::{train, DepthSource, TrainConfig, Trainer};

#[test]
fn resumed_training_continues_the_same_loss_curve() {
    // The tiny scene's few cameras train SH degree 0 (3 SH columns per splat through Adam);
    // without the camera rule, degree 3 (3 + 45).
    resume_case(2.0, 0);
    resume_case(0.0, 3);
}

fn resume_case(sh_cameras_per_coefficient: f64, degree: usize) {
    let d = tempfile::tempdir().unwrap();
    let mut sc = uf_synth::SynthConfig::preset("tiny").unwrap();
    sc.seed = 9;
    uf_synth::generate(&sc, d.path(), &|| {}).unwrap();
    let scene = uf_io::Scene::open(d.path()).unwrap();
    // Density control at 10 and 20 (5,000 and 15,000 reference iterations scaled to 60), an
    // opacity reset at 20 and size pruning after it.
    let cfg = TrainConfig {
        iterations: 60,
        densify_from: 5_000,
        densify_until: 15_000,
        densify_every: 10,
        opacity_reset_every: 20,
        checkpoint_every: 30,
        sh_cameras_per_coefficient,
        ..Default::default()
    };
    // The ground-truth depth stands in for an alignment (same layout: depth/<camera>/<frame>.npy),
    // so the per-frame surfels of the moving actor and their lifespans are part of the state.
    let gt = d.path().join("gt");
    let full = train(&scene, DepthSource::Aligned(&gt), &cfg, None, &mut |_, _| {}, &mut |_| {}).unwrap();
    let mut saved: Option<Trainer> = None;
    let ck = d.path().join("ck.bin");
    let _ = train(&scene, DepthSource::Aligned(&gt), &cfg, None, &mut |_, _| {}, &mut |t| {
        if saved.is_none() {
            t.save_checkpoint(&ck, scene.fingerprint()).unwrap();
            saved = Some(t.clone());
        }
    })
    .unwrap();
    let resumed = Trainer::load_checkpoint(&ck, &cfg, scene.fingerprint()).unwrap();
    assert_eq!(resumed.iter, 30);
    // A trainer read from a checkpoint densifies with its own SH table: the Adam state of the
    // SH row keeps (degree + 1)^2 coefficients per splat.
    let mut pruned = resumed.clone();
    pruned.densify_and_prune();
    assert_eq!(pruned.adam.v[4].len(), 3 * (degree + 1) * (degree + 1) * pruned.gauss.len());
    let done = train(&scene, DepthSource::Aligned(&gt), &cfg, Some(resumed), &mut |_, _| {}, &mut |_| {}).unwrap();
    assert_eq!(done.curve, full.curve, "loss curve differs after resume");
    assert_eq!(done.gauss, full.gauss);
    // Densification happened and the Adam moments follow the splat count.
    let n = done.gauss.len();
    assert_eq!(done.adam.m[0].len(), 3 * n);
    assert_eq!(done.adam.m[3].len(), n);
    // SH DC plus the coefficients up to the scene's degree in one tensor.
    assert_eq!(cfg.sh_degree_for(scene.train_indices().len()), degree, "{} training cameras", scene.train_indices().len());
    assert_eq!(done.adam.v[4].len(), 3 * (degree + 1) * (degree + 1) * n);
    assert_eq!(done.gauss.sh_degree, degree);
    assert_eq!(done.rounds.iter().map(|r| r.0).collect::<Vec<_>>(), vec![10, 20]);
    assert_eq!(done.rounds, full.rounds);
    assert_eq!(done.life.len(), n);
    assert!(done.life.iter().any(|l| l[1] > 0.0), "no per-frame surfels for the moving actor");
    assert_eq!(done.life, full.life);
    let other = TrainConfig { iterations: 61, ..cfg };
    assert!(Trainer::load_checkpoint(&ck, &other, scene.fingerprint()).err().unwrap().to_string().contains("different"));
}

#[test]
fn opacity_logits_stay_under_their_cap() {
    let d = tempfile::tempdir().unwrap();
    let sc = uf_synth::SynthConfig::preset("tiny").unwrap();
    uf_synth::generate(&sc, d.path(), &|| {}).unwrap();
    let scene = uf_io::Scene::open(d.path()).unwrap();
    let gt = d.path().join("gt");
    let run = |cap: Option<f64>| {
        let cfg = TrainConfig { iterations: 80, max_opacity_logit: cap, ..Default::default() };
        let t = train(&scene, DepthSource::Aligned(&gt), &cfg, None, &mut |_, _| {}, &mut |_| {}).unwrap();
        t.gauss.opacity.iter().copied().fold(f64::MIN, f64::max)
    };
    // Without a cap (3DGS, the `official` preset), opaque surfaces drive some logits past 1
    // (opacity 0.73) in 80 steps.
    let free = run(None);
    assert!(free > 1.0, "uncapped maximum logit {free}");
    let capped = run(Some(1.0));
    assert!(capped <= 1.0, "capped maximum logit {capped}");
}
