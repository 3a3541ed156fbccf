//! Property-based fuzzing of the readers (proptest, bounded case counts so it runs in CI):
//! arbitrary bytes and mutations of valid files must give Ok or a one-line Err naming the
//! file, never a panic. Any crash found becomes a named regression case below.

use proptest::prelude::*;
use std::path::Path;
use uf_io::import::{colmap, nerfstudio};

fn one_line_err<T>(r: Result<T, uf_io::Error>, path: &Path) {
    if let Err(e) = r {
        let s = e.to_string();
        assert!(!s.contains('\n') && s.contains(&path.display().to_string()), "{s}");
    }
}

fn valid_npy() -> Vec<u8> {
    use ndarray_npy::WriteNpyExt;
    let mut v = Vec::new();
    ndarray::Array2::<f32>::from_elem((3, 4), 1.5).write_npy(&mut v).unwrap();
    v
}

fn valid_ply() -> Vec<u8> {
    b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n0 1 2 3 4 5\n1 2 3 4 5 6\n".to_vec()
}

fn valid_cameras_bin() -> Vec<u8> {
    let mut v = Vec::new();
    v.extend(1u64.to_le_bytes());
    v.extend(1u32.to_le_bytes());
    v.extend(1u32.to_le_bytes()); // PINHOLE
    v.extend(40u64.to_le_bytes());
    v.extend(30u64.to_le_bytes());
    for p in [30.0f64, 31.0, 20.0, 15.0] {
        v.extend(p.to_le_bytes());
    }
    v
}

const SCENE_JSON: &str = r#"{"version":1,"frames":2,"fps":10,"mono_kind":"disparity","cameras":[{"name":"a","split":"train","width":4,"height":3,"fx":3,"fy":3,"cx":2,"cy":1.5,"camera_to_world":[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#;
const TRANSFORMS: &str =
    r#"{"camera_angle_x":0.7,"frames":[{"file_path":"a","transform_matrix":[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#;

fn mutate(base: &[u8], flips: &[(usize, u8)], cut: usize) -> Vec<u8> {
    let mut v = base.to_vec();
    for &(i, b) in flips {
        if !v.is_empty() {
            let k = i % v.len();
            v[k] ^= b;
        }
    }
    v.truncate(cut.min(v.len()));
    v
}

fn check_all(dir: &Path, bytes: &[u8]) {
    let p = dir.join("f");
    std::fs::write(&p, bytes).unwrap();
    one_line_err(uf_io::arrays::read_f32_2d(&p, None), &p);
    one_line_err(uf_io::arrays::read_f32_3d(&p, None), &p);
    one_line_err(uf_io::ply::PointCloud::read(&p), &p);
    one_line_err(colmap::read_cameras_bin(&p), &p);
    one_line_err(colmap::read_images_bin(&p), &p);
    one_line_err(colmap::read_points_bin(&p), &p);
    one_line_err(colmap::read_cameras_txt(&p), &p);
    one_line_err(colmap::read_images_txt(&p), &p);
    one_line_err(colmap::read_points_txt(&p), &p);
    one_line_err(uf_io::import::llff::read_poses_bounds(&p), &p);
    let t = dir.join("transforms.json");
    std::fs::write(&t, bytes).unwrap();
    one_line_err(nerfstudio::read(&t).map(|_| ()), &t);
    let s = dir.join("scene");
    std::fs::create_dir_all(&s).unwrap();
    std::fs::write(s.join("scene.json"), bytes).unwrap();
    let r = uf_io::Scene::open(&s);
    if let Err(e) = r {
        assert!(!e.to_string().contains('\n'));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let d = tempfile::tempdir().unwrap();
        check_all(d.path(), &bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(which in 0usize..5, flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6), cut in 0usize..600) {
        let base = match which {
            0 => valid_npy(),
            1 => valid_ply(),
            2 => valid_cameras_bin(),
            3 => SCENE_JSON.as_bytes().to_vec(),
            _ => TRANSFORMS.as_bytes().to_vec(),
        };
        let d = tempfile::tempdir().unwrap();
        check_all(d.path(), &mutate(&base, &flips, cut));
    }
}

#[test]
fn regression_huge_counts_and_truncations() {
    // Counts that would allocate terabytes and truncations inside a record are errors.
    let d = tempfile::tempdir().unwrap();
    let mut big = valid_cameras_bin();
    big[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    check_all(d.path(), &big);
    let v = valid_cameras_bin();
    for cut in 0..v.len() {
        check_all(d.path(), &v[..cut]);
    }
}
