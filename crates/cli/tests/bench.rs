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

#[test]
fn bench_quality_runs_the_rows_on_a_triangulated_reference() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().to_str().unwrap();
    let args = ["bench", "quality", "--synth-preset", "small", "--seeds", "0", "--cams", "3", "--reference", "triangulate"];
    let out = common::run_ok(&[&args[..], &["--align-iters", "2", "--train-iters", "0", "--dir", dir]].concat());
    assert!(out.contains("3 training cameras") && out.contains("reference triangulated from the images"), "{out}");
    // The scene went through `prepare`: its reference is the triangulation's.
    let scene = d.path().join("small_seed0_c3_tri/scene");
    assert!(scene.join("reference/prepare.json").is_file() && !d.path().join("small_seed0_c3_tri/scene.partial").exists());
    assert_eq!(uf_io::Scene::open(&scene).unwrap().train_indices().len(), 3);
    // The init row and the five ablation rows, each with finite AbsRel and ratios.
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with("| affine init") || l.starts_with("| (")).collect();
    assert_eq!(rows.len(), 6, "{out}");
    for r in rows {
        let cells: Vec<&str> = r.split('|').map(str::trim).collect();
        for c in [2, 3] {
            let v: f64 = cells[c].parse().unwrap_or_else(|e| panic!("{r}: {e}"));
            assert!(v.is_finite() && v > 0.0, "{r}");
        }
    }
    let e = common::bin().args(["bench", "quality", "--reference", "guess", "--dir", dir]).output().unwrap();
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("oracle or triangulate"));
}
