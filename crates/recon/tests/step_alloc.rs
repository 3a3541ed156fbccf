//! The Stage 2 step allocates nothing per iteration once its buffers have grown (issue 17):
//! a counting global allocator, read by the training loop's per-step progress callback.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use uf_recon::{train, DepthSource, TrainConfig};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static BYTES: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Relaxed);
        BYTES.fetch_add(l.size(), Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Relaxed);
        BYTES.fetch_add(n, Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn a_training_step_allocates_nothing_that_grows_with_the_model_once_warm() {
    let d = tempfile::tempdir().unwrap();
    let sc = uf_synth::SynthConfig::preset("tiny").unwrap();
    uf_synth::generate(&sc, d.path(), &|| {}).unwrap();
    let scene = uf_io::Scene::open(d.path()).unwrap();
    let gt = d.path().join("gt");
    // No density control (it reshapes the model, so its rounds allocate); the deformation
    // stage from iteration 40; depth supervision and the normal priors on (the aligned depth is
    // the ground truth's), normal consistency from the start.
    let cfg = TrainConfig {
        iterations: 80,
        densify_from: 30_000,
        densify_until: 30_000,
        coarse_fraction: 0.5,
        normal_from: 0,
        ..Default::default()
    };
    let mut per_step: Vec<(usize, usize, usize)> = Vec::new();
    let mut last = (0, 0);
    train(
        &scene,
        DepthSource::Aligned(&gt),
        &cfg,
        None,
        &mut |t, _| {
            let now = (ALLOCS.load(Relaxed), BYTES.load(Relaxed));
            per_step.push((t.iter, now.0 - last.0, now.1 - last.1));
            last = (ALLOCS.load(Relaxed), BYTES.load(Relaxed));
        },
        &mut |_| {},
    )
    .unwrap();
    // Step 1 also counts the loading and the initialisation. Buffers grow to the largest view
    // seen, so a stage is warm after one epoch of its views (the tiny scene has fewer than 20).
    let first = per_step[0].2;
    for &(it, n, bytes) in &per_step {
        if (20..=40).contains(&it) {
            // The static stage: rasteriser, losses and optimiser reuse every buffer. What is
            // left is a few small lists (the optimiser's tensor list, rayon's queue blocks).
            assert!(n <= 8 && bytes <= 4096, "step {it}: {n} allocations, {bytes} bytes");
        } else if it >= 60 {
            // The deformation stage adds the field's GEMMs: matrixmultiply allocates a
            // packing buffer per call (sized by its block sizes, not by the model) and the
            // MLP keeps per-block slice lists. Nothing sized by the splats or the pixels.
            assert!(n <= 64 && bytes * 20 < first, "step {it}: {n} allocations, {bytes} bytes (first step {first})");
        }
    }
}
