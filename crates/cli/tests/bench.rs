//! `unifusion bench field` and `bench splat` print one line per size with finite, positive
//! timings, the GEMM peak, and the f32-over-f64 ratio (the figures docs/BENCHMARKS.md records).

mod common;

/// The value of `key=` in the first line that starts with `prefix` and holds `must`.
fn value(out: &str, prefix: &str, must: &str, key: &str) -> f64 {
    let line =
        out.lines().find(|l| l.starts_with(prefix) && l.contains(must)).unwrap_or_else(|| panic!("no '{prefix}...{must}' line in:\n{out}"));
    let tok = line.split_whitespace().find_map(|t| t.strip_prefix(key)).unwrap_or_else(|| panic!("no {key} in '{line}'"));
    tok.trim_end_matches(['x', '%']).parse().unwrap_or_else(|e| panic!("{key}{tok}: {e}"))
}

#[test]
fn bench_splat_prints_both_paths_and_their_ratio() {
    let out = common::run_ok(&["bench", "splat", "--points", "300,600", "--steps", "1"]);
    assert!(value(&out, "bench splat", "", "gemm_peak_gflops=") > 0.0);
    for n in ["300", "600"] {
        let tag = format!("splats={n} ");
        for path in ["path=f64-reference", "path=f32"] {
            let must = format!("{tag}{path} ");
            let (f, fb) = (value(&out, "splat", &must, "forward_ms="), value(&out, "splat", &must, "forward_backward_ms="));
            assert!(f.is_finite() && f > 0.0 && fb.is_finite() && fb > 0.0, "{must}: {f} {fb}");
            assert!(value(&out, "splat", &must, "coverage=") > 0.0, "{must}: the random surfels must cover the image");
        }
        let must = format!("{tag}speedup_f32_over_f64");
        assert!(value(&out, "splat", &must, "forward_backward=") > 0.0);
    }
}

#[test]
fn bench_field_prints_a_step_time_per_point_count() {
    let out = common::run_ok(&["bench", "field", "--points", "2048,4096", "--steps", "1", "--no-peer"]);
    assert!(value(&out, "bench field", "", "gemm_peak_gflops=") > 0.0);
    for n in ["2048", "4096"] {
        let must = format!("points={n} ");
        for key in ["ms_per_step=", "mlp_ms=", "encodings_ms=", "adam_ms="] {
            let v = value(&out, "field", &must, key);
            assert!(v.is_finite() && v > 0.0, "{must}{key}{v}");
        }
    }
    assert!(!out.contains("peer torch"), "--no-peer runs no peer");
}
