//! Benchmarks that print figures (never timed unit tests): [`field`] times one Stage 1 field
//! training step against the PyTorch peer, [`splat`] the 2DGS rasteriser (f64 reference, f32
//! path, GPU), [`quality`] runs the Stage 1 ablation rows and the Stage 2 variants on synth
//! scenes and prints the tables docs/BENCHMARKS.md records.

pub mod field;
pub mod quality;
pub mod splat;

use std::time::Instant;

/// GFLOP/s of sgemm on a large product, one product per thread in parallel (the MLP runs one
/// single-threaded GEMM per block on every core, so this is its ceiling).
pub fn gemm_peak() -> f64 {
    let n = 512;
    let threads = rayon::current_num_threads();
    let a = vec![1.0f32; n * n];
    let b = vec![0.5f32; n * n];
    let reps = 6;
    // Best of 5 trials: the machine is shared, and a peak is what we compare against.
    (0..5)
        .map(|_| {
            let t0 = Instant::now();
            rayon::broadcast(|_| {
                let mut c = vec![0.0f32; n * n];
                for _ in 0..reps {
                    <f32 as uf_field::Real>::gemm(n, n, n, 1.0, &a, n as isize, 1, &b, n as isize, 1, 0.0, &mut c, n as isize, 1);
                }
                std::hint::black_box(&c);
            });
            2.0 * (n * n * n) as f64 * reps as f64 * threads as f64 / t0.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

/// GFLOP/s (best of 5) of one thread on the MLP's three product shapes for a 1024-point block
/// of a 64-wide layer (forward, dW, dX), with the narrow kernel and with `matrixmultiply`.
pub fn gemm_shapes() {
    let (m, k, n) = (1024usize, 64usize, 64usize);
    let a: Vec<f32> = (0..m * k).map(|i| (i % 13) as f32 * 0.01).collect();
    let w: Vec<f32> = (0..k * n).map(|i| (i % 7) as f32 * 0.01).collect();
    let mut c = vec![0.0f32; m * n];
    let reps = 400;
    for (name, shape) in [("forward", 0), ("dW", 1), ("dX", 2)] {
        let mut line = format!("gemm shape={name} {m}x{k}x{n}");
        // (m, k, n, A strides, B, B strides, beta, C length) of each product.
        type Shape<'a> = (usize, usize, usize, isize, isize, &'a [f32], isize, isize, f32, usize);
        let (mm, kk, nn, ars, acs, b, brs, bcs, beta, cl): Shape = match shape {
            // out = inp W^T + out
            0 => (m, k, n, k as isize, 1, &w, 1, k as isize, 1.0, m * n),
            // dW = d^T inp
            1 => (n, m, k, 1, n as isize, &a, k as isize, 1, 1.0, n * k),
            // dX = d W
            _ => (m, n, k, n as isize, 1, &w, k as isize, 1, 0.0, m * k),
        };
        for plain in [false, true] {
            let gemm = if plain { uf_field::scalar::sgemm_plain } else { <f32 as uf_field::Real>::gemm };
            let mut best = f64::INFINITY;
            for _trial in 0..5 {
                let t0 = Instant::now();
                for _ in 0..reps {
                    gemm(mm, kk, nn, 1.0, &a, ars, acs, b, brs, bcs, beta, &mut c[..cl], nn as isize, 1);
                }
                best = best.min(t0.elapsed().as_secs_f64());
            }
            let gf = 2.0 * (m * k * n) as f64 * reps as f64 / best / 1e9;
            let label = if plain {
                "matrixmultiply"
            } else if uf_field::gemm_narrow::available() {
                "narrow"
            } else {
                "default(matrixmultiply)"
            };
            line += &format!(" {label}_gflops={gf:.1}");
        }
        println!("{line}");
        std::hint::black_box(&c);
    }
}

/// Median of timings: robust to other jobs on a shared machine (the PyTorch peer does the same).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
