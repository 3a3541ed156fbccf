//! Bounds checked before anything is allocated from a number a file declares, and the
//! regular-file rule for inputs (a FIFO or a device would block or never end).

use crate::error::{Error, Result};
use std::path::Path;

/// Frames in a scene (a 30 fps capture of an hour is 108,000).
pub const MAX_FRAMES: usize = 200_000;
/// Cameras in a scene.
pub const MAX_CAMERAS: usize = 4096;
/// Image side in pixels (16K video is 15360 wide).
pub const MAX_SIDE: usize = 16_384;
/// Pixels in one image (16384 x 8192; one such image is 1.6 GB as f32 RGB).
pub const MAX_PIXELS: usize = 1 << 27;

/// Fails unless `path` names a regular file (symlinks are followed).
pub fn regular_file(path: &Path) -> Result<()> {
    let m = std::fs::metadata(path).map_err(|e| Error::new(path, format!("cannot read: {e}")))?;
    if !m.is_file() {
        return Err(Error::new(path, "is not a regular file (a directory, FIFO or device cannot be an input)"));
    }
    Ok(())
}

/// The whole of a regular file.
pub fn read_regular(path: &Path) -> Result<Vec<u8>> {
    regular_file(path)?;
    std::fs::read(path).map_err(|e| Error::new(path, format!("cannot read: {e}")))
}

/// The whole of a regular file as UTF-8 text (a leading byte-order mark is dropped).
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = read_regular(path)?;
    let text = String::from_utf8(bytes).map_err(|_| Error::new(path, "is not UTF-8 text"))?;
    Ok(text.strip_prefix('\u{feff}').map(str::to_string).unwrap_or(text))
}

/// Fails when an image of `w` x `h` exceeds the bounds above.
pub fn image_size(path: &Path, w: usize, h: usize) -> Result<()> {
    if w > MAX_SIDE || h > MAX_SIDE || w.saturating_mul(h) > MAX_PIXELS {
        return Err(Error::new(path, format!("{w}x{h} is larger than the {MAX_SIDE}-pixel side / {MAX_PIXELS}-pixel limit")));
    }
    Ok(())
}

/// `p` made absolute with symlinks resolved as far as it exists (the rest appended as given).
fn resolved(p: &Path) -> std::path::PathBuf {
    let abs = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    let mut existing = abs.as_path();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_owned());
                existing = parent;
            }
            _ => break,
        }
    }
    let mut out = std::fs::canonicalize(existing).unwrap_or_else(|_| existing.to_path_buf());
    out.extend(rest.iter().rev());
    out
}

/// Fails when the output `out` is, or lies inside, the input `input` (a scene directory, an
/// alignment output, a model file): outputs never overwrite what a run reads.
pub fn output_outside(out: &Path, input: &Path, what: &str) -> Result<()> {
    let (o, i) = (resolved(out), resolved(input));
    if o == i || o.starts_with(&i) {
        return Err(Error::new(out, format!("is inside the {what} {}; choose an output outside it", input.display())));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_regular_files_are_inputs() {
        let d = tempfile::tempdir().unwrap();
        assert!(read_regular(d.path()).unwrap_err().to_string().contains("not a regular file"));
        let f = d.path().join("a.json");
        std::fs::write(&f, "\u{feff}{}").unwrap();
        assert_eq!(read_text(&f).unwrap(), "{}");
        #[cfg(unix)]
        {
            let fifo = d.path().join("fifo");
            let ok = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
            if ok {
                // Must answer at once instead of blocking on the open.
                assert!(read_regular(&fifo).unwrap_err().to_string().contains("not a regular file"));
            }
            assert!(read_regular(Path::new("/dev/zero")).unwrap_err().to_string().contains("not a regular file"));
        }
    }

    #[test]
    fn outputs_never_land_in_inputs() {
        let d = tempfile::tempdir().unwrap();
        let scene = d.path().join("scene");
        std::fs::create_dir_all(scene.join("images")).unwrap();
        assert!(output_outside(&scene.join("images"), &scene, "scene").is_err());
        assert!(output_outside(&scene.join("new/deeper"), &scene, "scene").is_err());
        assert!(output_outside(&scene.join("images/../images"), &scene, "scene").is_err());
        assert!(output_outside(&scene, &scene, "scene").is_err());
        assert!(output_outside(&d.path().join("out"), &scene, "scene").is_ok());
        assert!(output_outside(&d.path().join("scene2"), &scene, "scene").is_ok());
        #[cfg(unix)]
        {
            let link = d.path().join("link");
            std::os::unix::fs::symlink(&scene, &link).unwrap();
            assert!(output_outside(&link.join("images"), &scene, "scene").is_err());
        }
    }

    #[test]
    fn image_bounds() {
        assert!(image_size(Path::new("x.png"), 640, 360).is_ok());
        assert!(image_size(Path::new("x.png"), 100_000, 10).is_err());
        assert!(image_size(Path::new("x.png"), 16_384, 8_192).is_ok());
        assert!(image_size(Path::new("x.png"), 16_384, 8_193).is_err());
        assert!(image_size(Path::new("x.png"), 8_192, 16_385).is_err());
    }
}
