//! Files in and out: reading scenarios with clear errors, and crash-safe writes (temporary file,
//! flush, fsync, rename), so a kill leaves either the old file or the complete new one.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use rmc_engine::Scenario;

use crate::InvalidInput;

/// Reads a text file, turning a missing file or a directory into an `InvalidInput`.
pub fn read_text(path: &Path) -> Result<String> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a file", path.display())).into());
    }
    fs::read_to_string(path).map_err(|e| InvalidInput(format!("cannot read {}: {e}", path.display())).into())
}

/// Reads and validates a scenario file.
pub fn load_scenario(path: &Path) -> Result<Arc<Scenario>> {
    let src = read_text(path)?;
    Scenario::from_ron(&src, &path.display().to_string())
        .map(Arc::new)
        .map_err(|e| InvalidInput(e.to_string()).into())
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a file path", path.display())).into());
    }
    let tmp = temp_path(path);
    let result = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.flush()?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Ok(d) = fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// Checks up front that `path` can be written (its directory exists and is not a file), so a
/// long run does not fail at the end.
pub fn check_writable(path: &Path) -> Result<()> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a file path", path.display())).into());
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(InvalidInput(format!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            dir.display()
        ))
        .into());
    }
    let probe = temp_path(path);
    match fs::File::create(&probe) {
        Ok(_) => {
            let _ = fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(InvalidInput(format!("cannot write {}: {e}", path.display())).into()),
    }
}
