//! The colour-guided median (`uf_align::prior_median`) on a real photograph with real
//! ground-truth disparity (Middlebury 2014 "Motorcycle", ../shared/data/real): its depth edges
//! are bled as a monocular prior's are (each pixel takes the largest disparity within 2
//! pixels), and the filter, guided by the real image, must move them back toward the truth.

use std::path::PathBuf;

#[test]
fn on_a_real_photograph_the_filter_moves_bled_disparity_edges_toward_the_truth() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real/middlebury_motorcycle");
    if !dir.is_dir() {
        assert!(std::env::var("UNIFUSION_SKIP_SHARED").is_ok(), "{} not found (set UNIFUSION_SKIP_SHARED=1 to skip)", dir.display());
        return;
    }
    let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(dir.join("motorcycle_disp.npz")).unwrap()).unwrap();
    let gt: ndarray::Array2<f32> = npz.by_name("arr_0").unwrap();
    let (h, w) = gt.dim();
    let img = uf_io::images::RgbImage::read(&dir.join("motorcycle_left.png"), Some((w, h))).unwrap();
    let gt: Vec<f32> = gt.iter().copied().collect();
    // Invalid pixels are +inf: they take the median disparity before the bleed and are not scored.
    let valid: Vec<bool> = gt.iter().map(|v| v.is_finite()).collect();
    let mut sorted: Vec<f32> = gt.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let fill = sorted[sorted.len() / 2];
    let filled: Vec<f32> = gt.iter().map(|&v| if v.is_finite() { v } else { fill }).collect();
    let r = 2isize;
    let bled: Vec<f32> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            let mut m = 0.0f32;
            for yy in (y - r).max(0)..=(y + r).min(h as isize - 1) {
                for xx in (x - r).max(0)..=(x + r).min(w as isize - 1) {
                    m = m.max(filled[yy as usize * w + xx as usize]);
                }
            }
            m
        })
        .collect();
    // Mean relative disparity error and the share of pixels more than 5 % off.
    let score = |d: &[f32]| {
        let e: Vec<f64> = (0..w * h).filter(|&i| valid[i]).map(|i| ((d[i] - gt[i]) / gt[i]).abs() as f64).collect();
        (e.iter().sum::<f64>() / e.len() as f64, e.iter().filter(|&&x| x > 0.05).count() as f64 / e.len() as f64)
    };
    let before = score(&bled);
    let after = score(&uf_align::prior_median::filter(&bled, &img.data, w, h, 5, 0.05));
    eprintln!("bled {before:?}, filtered {after:?}");
    // Measured 0.235 -> 0.215 and 16.1 % -> 14.8 % (a numpy mirror of the filter): a real
    // scene's colour edges mark only some of its depth edges, so the gain is modest.
    assert!(after.0 < 0.95 * before.0 && after.1 < 0.95 * before.1, "{before:?} -> {after:?}");
}
