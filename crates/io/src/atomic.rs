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

/// A folder written as a whole: files go to `<root>/<name>` inside a staging root beside
/// `target` (`.<name>.staging.<pid>`), and `commit` swaps it in with two renames, so that a run
/// killed half-way leaves the previous folder whole instead of a mix of old and new files. The
/// staging root stands in for `target`'s parent, so a scene `Layout` rooted at `root` names the
/// staged files. Staging and backup folders of dead processes are removed when the next starts.
pub struct StagedDir {
    /// The staged folder (`root/<name>`).
    pub path: PathBuf,
    /// Its parent, standing in for `target`'s parent.
    pub root: PathBuf,
    target: PathBuf,
}

impl StagedDir {
    pub fn new(target: &Path) -> Result<StagedDir> {
        let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let parent = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        ctx(std::fs::create_dir_all(parent), parent)?;
        for e in std::fs::read_dir(parent).into_iter().flatten().flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            let pid =
                [".staging.", ".old."].iter().find_map(|k| n.strip_prefix(&format!(".{name}{k}"))).and_then(|p| p.parse::<u32>().ok());
            if pid.is_some_and(|p| !crate::run_dir::alive(p)) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        let root = parent.join(format!(".{name}.staging.{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let path = root.join(&name);
        ctx(std::fs::create_dir_all(&path), &path)?;
        Ok(StagedDir { path, root, target: target.to_path_buf() })
    }

    /// Copies into the staged folder whatever the current folder holds that the staged one does
    /// not (e.g. other cameras' maps), so that the commit replaces only what was rewritten.
    pub fn keep_others(&self) -> Result<()> {
        fn fill(from: &Path, to: &Path) -> Result<()> {
            for e in ctx(std::fs::read_dir(from), from)?.flatten() {
                let (src, dst) = (e.path(), to.join(e.file_name()));
                if src.is_dir() {
                    ctx(std::fs::create_dir_all(&dst), &dst)?;
                    fill(&src, &dst)?;
                } else if !dst.exists() {
                    ctx(std::fs::copy(&src, &dst).map(|_| ()), &dst)?;
                }
            }
            Ok(())
        }
        if self.target.is_dir() {
            fill(&self.target, &self.path)?;
        }
        Ok(())
    }

    /// Replaces `target` by the staged folder.
    pub fn commit(self) -> Result<()> {
        let old = self.root.with_file_name(format!(
            ".{}.old.{}",
            self.target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            std::process::id()
        ));
        if self.target.exists() {
            ctx(std::fs::rename(&self.target, &old), &self.target)?;
        }
        ctx(std::fs::rename(&self.path, &self.target), &self.target)?;
        let _ = std::fs::remove_dir_all(&old);
        let _ = std::fs::remove_dir_all(&self.root);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn staged_dir_replaces_the_whole_folder_and_cleans_up() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("reference");
        std::fs::create_dir_all(t.join("cam0")).unwrap();
        std::fs::write(t.join("cam0/00000.npy"), b"old").unwrap();
        std::fs::write(t.join("cam0/00001.npy"), b"old").unwrap();
        // An abandoned staging folder of a process that no longer runs.
        let stale = d.path().join(".reference.staging.4000000000");
        std::fs::create_dir_all(&stale).unwrap();
        let s = super::StagedDir::new(&t).unwrap();
        assert!(!stale.exists());
        std::fs::create_dir_all(s.path.join("cam0")).unwrap();
        std::fs::write(s.path.join("cam0/00000.npy"), b"new").unwrap();
        // Before the commit the old folder is whole.
        assert_eq!(std::fs::read(t.join("cam0/00001.npy")).unwrap(), b"old");
        s.commit().unwrap();
        assert_eq!(std::fs::read(t.join("cam0/00000.npy")).unwrap(), b"new");
        assert!(!t.join("cam0/00001.npy").exists(), "no file of the old folder survives");
        // keep_others: what the new folder does not write stays (another camera's maps).
        std::fs::create_dir_all(t.join("cam9")).unwrap();
        std::fs::write(t.join("cam9/00000.npy"), b"other").unwrap();
        let s = super::StagedDir::new(&t).unwrap();
        std::fs::create_dir_all(s.path.join("cam0")).unwrap();
        std::fs::write(s.path.join("cam0/00000.npy"), b"newer").unwrap();
        s.keep_others().unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read(t.join("cam0/00000.npy")).unwrap(), b"newer");
        assert_eq!(std::fs::read(t.join("cam9/00000.npy")).unwrap(), b"other");
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["reference"], "staging and backup folders are gone");
    }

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
