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
    assert!(out.contains("| default preset (fast) |"), "{out}");
    // The init row is the paper's affine init (row (a)'s), not the default preset's smooth one.
    let init_of = |row: &str| {
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path().join("small_seed0_c3_tri").join(row).join("metrics.json")).unwrap()).unwrap();
        format!("{:.4}", m["init"]["abs_rel"].as_f64().unwrap())
    };
    assert_eq!(rows[0].split('|').nth(2).unwrap().trim(), init_of("ablation-a"), "{out}");
    assert_ne!(init_of("ablation-a"), init_of("default-fast"), "the smooth init differs from the affine one");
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

#[test]
fn bench_quality_scores_every_row_and_the_rank_rows_by_stage2() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().to_str().unwrap();
    let args = ["bench", "quality", "--synth-preset", "tiny", "--seeds", "0", "--cams", "3", "--align-iters", "2", "--train-iters", "3"];
    let out = common::run_ok(&[&args[..], &["--ranks", "4,8,16", "--score-rows", "--dir", dir]].concat());
    // Rank 8 is row (e) itself; 4 and 16 add one row each, aligned with that rank.
    for r in [4, 16] {
        let run: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path().join(format!("tiny_seed0_c3/ablation-e-rank{r}/metrics.json"))).unwrap())
                .unwrap();
        assert_eq!(run["config"]["rank"], r, "{run}");
    }
    assert!(!out.contains("rank R = 8"), "{out}");
    // Depth table: init + 5 + 2 rank rows; the scored table: the same 7 Stage 1 rows, each with
    // a finite held-out PSNR from its own Stage 2 run (row (e) reuses variant (2)'s).
    let table = |title: &str| -> Vec<Vec<String>> {
        let start = out.find(title).unwrap_or_else(|| panic!("no '{title}' in:\n{out}"));
        out[start..]
            .lines()
            .skip(2)
            .take_while(|l| l.starts_with('|'))
            .map(|l| l.split('|').map(|c| c.trim().to_string()).collect())
            .collect()
    };
    assert_eq!(table("| row | AbsRel").len(), 9, "{out}");
    let scored = table("| Stage 1 row, scored by Stage 2 variant (2)");
    assert_eq!(scored.len(), 8, "{out}");
    for r in &scored {
        let psnr: f64 = r[2].parse().unwrap_or_else(|e| panic!("{r:?}: {e}"));
        assert!(psnr.is_finite() && psnr > 0.0, "{r:?}");
    }
    assert!(d.path().join("tiny_seed0_c3/ablation-a-stage2/metrics.json").is_file());
    assert!(!d.path().join("tiny_seed0_c3/ablation-e-stage2").exists(), "row (e) is variant (2)'s run");
    let variants = table("| Stage 2 variant");
    assert_eq!(scored[5][2], variants[1][2], "row (e) scored = variant (2)");
    // The default preset visits as many (view, frame) pairs as the two-frame paper rows.
    let run = |row: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.path().join(format!("tiny_seed0_c3/{row}/metrics.json"))).unwrap()).unwrap()
    };
    assert_eq!(run("default-fast")["config"]["iterations"], 4);
    assert_eq!(run("ablation-c")["config"]["iterations"], 2);
}

#[test]
fn bench_quality_suite_prints_one_table_over_cameras_and_families() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().to_str().unwrap();
    let args = ["bench", "quality", "--suite", "--synth-preset", "tiny", "--seeds", "0", "--align-iters", "1", "--dir", dir];
    let out = common::run_ok(&args);
    let rows: Vec<Vec<&str>> =
        out.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| cameras")).map(|l| l.split('|').map(str::trim).collect()).collect();
    // 3 camera counts x (no family + each of the 4 families), then the summary row.
    assert_eq!(rows.len(), 3 * (1 + uf_synth::prior_errors::NAMES.len()) + 1, "{out}");
    for (k, r) in rows.iter().enumerate() {
        // AbsRel: the paper's affine init, the preset's init, aligned, aligned / affine, and
        // the same on the covisible pixels.
        for c in [3, 4, 5, 6, 7, 8, 9] {
            let v: f64 = r[c].parse().unwrap_or_else(|e| panic!("{r:?}: {e}"));
            assert!(v.is_finite() && v > 0.0, "{r:?}");
        }
        if k < rows.len() - 1 {
            assert_eq!(r[1], ["3", "4", "6"][k / 5], "{r:?}");
        }
    }
    assert_eq!(rows[1][2], "scale");
    assert!(d.path().join("tiny_seed0_c6_dynamic/default-fast/metrics.json").is_file());
    let e = common::bin().args(["bench", "quality", "--suite", "--prior-errors", "scale", "--dir", dir]).output().unwrap();
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("drop --prior-errors"));
}
