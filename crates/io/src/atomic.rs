//! Atomic file writes: write next to the target under a temporary name, flush, then rename, so
//! that a run killed mid-write never leaves a half-written file under the final name.

use crate::error::{ctx, Error, Result};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

fn tmp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes a file atomically through a buffered writer given to `f`.
pub fn write_with<F>(path: &Path, f: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
{
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            ctx(std::fs::create_dir_all(dir), dir)?;
        }
    }
    let tmp = tmp_path(path);
    let file = ctx(std::fs::File::create(&tmp), &tmp)?;
    let mut w = BufWriter::new(file);
    let res = f(&mut w).and_then(|_| w.flush()).and_then(|_| w.get_ref().sync_all());
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::new(path, format!("write failed: {e}")));
    }
    drop(w);
    ctx(std::fs::rename(&tmp, path), path)
}

/// Writes bytes atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes a value as pretty JSON atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(value).map_err(|e| Error::new(path, e.to_string()))?;
    write_bytes(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    #[test]
    fn atomic_write_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/a.txt");
        super::write_bytes(&p, b"hello").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"hello");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1);
        // A failing writer leaves neither the target nor a temporary.
        let q = d.path().join("sub/b.txt");
        let r = super::write_with(&q, |_| Err(std::io::Error::other("boom")));
        assert!(r.is_err());
        assert!(!q.exists());
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
    }
}
