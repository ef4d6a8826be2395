//! Files written whole or not at all: every export (CSV, JSON, PNG, TOML, .rrd) is written to
//! `NAME.partial` beside its target and renamed into place once complete, so a failed or
//! interrupted export never leaves a half-written file under the name the user asked for.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The temporary name `path` is written under until it is complete: `NAME.partial` in the
/// same folder (a rename within one folder is atomic on the file systems we run on).
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!("{name}.partial"))
}

/// Renames a finished `partial` file to `target`; on failure the partial file is removed.
pub fn commit_partial(partial: &Path, target: &Path) -> std::io::Result<()> {
    std::fs::rename(partial, target).inspect_err(|_| {
        let _ = std::fs::remove_file(partial);
    })
}

/// Writes `bytes` to `path` through its partial file (synced before the rename).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = PartialFile::create(path)?;
    file.write_all(bytes)?;
    file.finish()
}

/// A file written in pieces under its partial name and renamed into place by [`finish`];
/// dropped unfinished (an error on the way), the partial file is removed.
///
/// [`finish`]: PartialFile::finish
pub struct PartialFile {
    partial: PathBuf,
    target: PathBuf,
    writer: Option<std::io::BufWriter<std::fs::File>>,
}

impl PartialFile {
    pub fn create(path: &Path) -> std::io::Result<PartialFile> {
        let partial = partial_path(path);
        let file = std::fs::File::create(&partial)?;
        Ok(PartialFile {
            partial,
            target: path.to_path_buf(),
            writer: Some(std::io::BufWriter::new(file)),
        })
    }

    /// The name the file will have once finished.
    pub fn target(&self) -> &Path {
        &self.target
    }

    pub fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self.writer.as_mut() {
            Some(w) => w.write_all(bytes),
            None => Err(std::io::Error::other("file already finished")),
        }
    }

    /// Flushes, syncs and renames the file to its target.
    pub fn finish(mut self) -> std::io::Result<()> {
        if let Some(w) = self.writer.take() {
            let file = w.into_inner().map_err(|e| e.into_error())?;
            file.sync_all()?;
        }
        commit_partial(&self.partial, &self.target)
    }
}

impl Drop for PartialFile {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("atomic-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn a_finished_file_has_its_name_and_no_partial_is_left() {
        let path = scratch("done.csv");
        write_atomically(&path, b"a,b\n1,2\n").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"a,b\n1,2\n");
        assert!(!partial_path(&path).exists());
    }

    #[test]
    fn an_unfinished_file_leaves_neither_the_target_nor_the_partial() {
        let path = scratch("abandoned.csv");
        {
            let mut file = PartialFile::create(&path).unwrap();
            file.write_all(b"half").unwrap();
            assert!(partial_path(&path).exists());
        }
        assert!(!path.exists());
        assert!(!partial_path(&path).exists());
    }

    #[test]
    fn a_file_in_a_missing_folder_is_an_error_and_writes_nothing() {
        let path = scratch("no-such-folder").join("x.csv");
        assert!(write_atomically(&path, b"x").is_err());
        assert!(!path.exists());
    }
}
