//! Files in and out: reading scenarios with clear errors, and crash-safe writes (temporary file,
//! flush, fsync, rename), so a kill or a failed write leaves either the old file or the
//! complete new one, and never a temporary file.
//!
//! Temporary files are created exclusively under unpredictable names (the `tempfile` crate),
//! so another user of the directory can neither guess nor pre-create them.
//!
//! An existing output file is replaced, as most command-line tools do; writing goes through a
//! symbolic link to its target, and into a device or pipe (`/dev/stdout`, a FIFO) directly,
//! since those cannot be replaced. An output path that is a directory, the same file as an
//! input, or the same file as another output is refused before anything runs.

use std::fs;
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use rmc_engine::Scenario;
use rmc_learners::LoadError;

use crate::InvalidInput;

/// The largest scenario file read: far beyond any cell, small enough to refuse `/dev/zero`.
pub const MAX_INPUT_BYTES: u64 = 64 << 20;

/// Reads a text file, turning a missing file, a directory, an oversized file or one that is
/// not UTF-8 into an `InvalidInput`.
pub fn read_text(path: &Path) -> Result<String> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a file", path.display())).into());
    }
    let cannot = |e: io::Error| InvalidInput(format!("cannot read {}: {e}", path.display()));
    let f = fs::File::open(path).map_err(cannot)?;
    let mut bytes = Vec::new();
    f.take(MAX_INPUT_BYTES + 1).read_to_end(&mut bytes).map_err(cannot)?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(InvalidInput(format!(
            "cannot read {}: larger than {} MiB; a scenario is a small text file",
            path.display(),
            MAX_INPUT_BYTES >> 20
        ))
        .into());
    }
    String::from_utf8(bytes)
        .map_err(|_| InvalidInput(format!("cannot read {}: not UTF-8 text", path.display())).into())
}

/// A JSON file that does not parse, as `file:line:col: what: why`; a file that ends early (an
/// interrupted copy or write) is said to be cut short.
pub fn json_error(file: &Path, e: &serde_json::Error, what: &str) -> String {
    let text = e.to_string();
    // serde_json ends its message with " at line L column C", which the prefix now says.
    let why = text.rsplit_once(" at line ").map_or(text.as_str(), |(why, _)| why);
    let cut = if e.is_eof() { ": the file is cut short" } else { "" };
    format!("{}:{}:{}: {what}: {why}{cut}", file.display(), e.line(), e.column())
}

/// The CLI's error for a saved policy that cannot be loaded: bad input (exit code 2), except a
/// valid checkpoint whose agents did not give their policy.
pub fn policy_error(e: LoadError<anyhow::Error>) -> anyhow::Error {
    match e {
        LoadError::Read(e) => e,
        LoadError::NotAPolicy { file, source } => {
            InvalidInput(json_error(&file, &source, "neither a policy nor a checkpoint")).into()
        }
        LoadError::Policy(e) => anyhow::anyhow!("{}", e.chain()),
        e => InvalidInput(rmc_learners::chain(&e)).into(),
    }
}

/// Reads and validates a scenario file.
pub fn load_scenario(path: &Path) -> Result<Arc<Scenario>> {
    let src = read_text(path)?;
    Scenario::from_ron(&src, &path.display().to_string())
        .map(Arc::new)
        .map_err(|e| InvalidInput(e.to_string()).into())
}

/// Where a write to `path` really goes: through symbolic links to their target.
fn resolve(path: &Path) -> PathBuf {
    fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

/// Whether `path` exists and is something other than a regular file or a directory (a device,
/// a pipe, a socket), which is written in place.
fn is_special(path: &Path) -> bool {
    fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// A new temporary file beside `target`, created exclusively under an unpredictable name
/// (`.NAME.tmpXXXXXX` + `suffix`), with `target`'s permissions if it exists (the umask's
/// default otherwise). Dropped without `persist`, it is removed.
pub fn temp_beside(target: &Path, suffix: &str) -> io::Result<tempfile::NamedTempFile> {
    use std::os::unix::fs::PermissionsExt;
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let dir = target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let old = fs::metadata(target).ok().filter(fs::Metadata::is_file).map(|m| m.permissions());
    let prefix = format!(".{name}.tmp");
    let tmp = tempfile::Builder::new()
        .prefix(&prefix)
        .suffix(suffix)
        .permissions(old.clone().unwrap_or_else(|| fs::Permissions::from_mode(0o666)))
        .tempfile_in(dir)?;
    if let Some(p) = old {
        // Created under the umask: give it the old file's mode exactly.
        tmp.as_file().set_permissions(p)?;
    }
    Ok(tmp)
}

/// Renames `tmp` over `target`, then syncs the directory so the rename survives a crash.
pub fn persist(tmp: tempfile::NamedTempFile, target: &Path) -> io::Result<()> {
    tmp.persist(target).map_err(|e| e.error)?;
    if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Writes what `fill` writes to `path` atomically: into a temporary file beside it, flushed
/// and synced, then renamed over `path`. If `fill` or any step fails, `path` is untouched and
/// the temporary file is removed.
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> io::Result<()>) -> Result<()> {
    if path.is_dir() {
        return Err(InvalidInput(format!("{} is a directory, expected a file path", path.display())).into());
    }
    let target = resolve(path);
    if is_special(&target) {
        let result = (|| -> io::Result<()> {
            let mut w = BufWriter::new(fs::OpenOptions::new().write(true).open(&target)?);
            fill(&mut w)?;
            w.flush()
        })();
        return result.with_context(|| format!("cannot write {}", path.display()));
    }
    // On any error the temporary file is dropped, and so removed.
    let result = (|| -> io::Result<()> {
        let mut tmp =
            temp_beside(&target, "").map_err(|e| io::Error::new(e.kind(), without_temp_name(&e)))?;
        let mut w = BufWriter::new(tmp.as_file_mut());
        fill(&mut w)?;
        w.flush()?;
        drop(w);
        tmp.as_file().sync_all()?;
        persist(tmp, &target)
    })();
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Checks up front that `path` can be written (not a directory, its directory exists and
/// takes files), so a long run does not fail at the end.
pub fn check_writable(path: &Path) -> Result<()> {
    let shown = path.display();
    if path.is_dir() || path.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR) {
        return Err(InvalidInput(format!("{shown} is a directory, expected a file path")).into());
    }
    let target = resolve(path);
    if is_special(&target) {
        return Ok(());
    }
    let dir = target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(InvalidInput(format!(
            "cannot write {shown}: directory {} does not exist",
            dir.display()
        ))
        .into());
    }
    // A probe file, removed when dropped.
    match temp_beside(&target, "") {
        Ok(_) => Ok(()),
        Err(e) => Err(InvalidInput(format!("cannot write {shown}: {}", without_temp_name(&e))).into()),
    }
}

/// Checks each of a verb's `outputs` with [`check_writable`] and refuses one that names the
/// scenario file `input` it reads.
pub fn check_outputs<'a>(outputs: impl IntoIterator<Item = &'a Path>, input: &Path) -> Result<()> {
    for p in outputs {
        check_writable(p)?;
        if same_file(p, input) {
            return Err(InvalidInput(format!(
                "{} is the scenario file; refusing to overwrite an input with an output",
                p.display()
            ))
            .into());
        }
    }
    Ok(())
}

/// An error of creating a temporary file, without the temporary file's name that the
/// `tempfile` crate appends (`… at path "/dir/.NAME.tmpXXXXXX"`): the user named the output,
/// not the probe, and the probe no longer exists.
fn without_temp_name(e: &io::Error) -> String {
    let text = e.to_string();
    text.rsplit_once(" at path \"").map_or_else(|| text.clone(), |(why, _)| why.to_owned())
}

/// Whether two paths name the same file, existing or not (by their resolved parent directory
/// and name).
pub fn same_file(a: &Path, b: &Path) -> bool {
    let key = |p: &Path| -> PathBuf {
        if p.exists() {
            return resolve(p);
        }
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        resolve(dir).join(p.file_name().unwrap_or_default())
    };
    key(a) == key(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory for one test.
    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rmc-output-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    #[test]
    fn a_failing_write_leaves_the_old_file_and_no_temporary() {
        let d = dir("fail");
        let p = d.join("trace.jsonl");
        fs::write(&p, "old complete content\n").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"half of the new")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("cannot write"), "{err:#}");
        assert_eq!(fs::read_to_string(&p).unwrap(), "old complete content\n");
        assert_eq!(entries(&d), ["trace.jsonl"]);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_write_replaces_the_whole_file_and_keeps_its_permissions() {
        use std::os::unix::fs::PermissionsExt;
        let d = dir("replace");
        let p = d.join("g.svg");
        fs::write(&p, "a much longer old content that must not survive at the end\n").unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(0o600)).unwrap();
        write_atomic(&p, b"new\n").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(entries(&d), ["g.svg"]);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_write_goes_through_a_symbolic_link() {
        let d = dir("link");
        let (real, link) = (d.join("real.jsonl"), d.join("link.jsonl"));
        fs::write(&real, "old").unwrap();
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(fs::read_to_string(&real).unwrap(), "new");
        assert_eq!(entries(&d), ["link.jsonl", "real.jsonl"]);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_file_planted_at_a_guessable_temporary_name_is_left_alone() {
        let d = dir("planted");
        let (victim, p) = (d.join("victim"), d.join("t.jsonl"));
        fs::write(&victim, "precious").unwrap();
        // The name the writer once used: a link there must not be followed.
        let guess = d.join(format!(".t.jsonl.tmp{}", std::process::id()));
        std::os::unix::fs::symlink(&victim, &guess).unwrap();
        write_atomic(&p, b"new").unwrap();
        check_writable(&p).unwrap();
        assert_eq!(fs::read_to_string(&victim).unwrap(), "precious");
        assert_eq!(fs::read_to_string(&p).unwrap(), "new");
        let planted = guess.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(entries(&d), [planted.as_str(), "t.jsonl", "victim"]);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_new_file_gets_the_default_mode_not_the_temporary_ones() {
        use std::os::unix::fs::PermissionsExt;
        let d = dir("mode");
        let (a, b) = (d.join("plain"), d.join("atomic"));
        fs::write(&a, "x").unwrap();
        write_atomic(&b, b"x").unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&b), mode(&a));
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_is_refused_and_kept() {
        let d = dir("isdir");
        let sub = d.join("out");
        fs::create_dir(&sub).unwrap();
        fs::write(sub.join("keep"), "x").unwrap();
        assert!(write_atomic(&sub, b"new").unwrap_err().downcast_ref::<InvalidInput>().is_some());
        assert!(check_writable(&sub).unwrap_err().downcast_ref::<InvalidInput>().is_some());
        assert_eq!(entries(&sub), ["keep"]);
        assert_eq!(entries(&d), ["out"]);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn check_writable_leaves_nothing_behind() {
        let d = dir("probe");
        check_writable(&d.join("t.jsonl")).unwrap();
        assert!(entries(&d).is_empty());
        let missing = d.join("no-such-dir").join("t.jsonl");
        let e = check_writable(&missing).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn same_file_sees_through_spelling() {
        let d = dir("same");
        let a = d.join("a.ron");
        fs::write(&a, "x").unwrap();
        assert!(same_file(&a, &d.join(".").join("a.ron")));
        assert!(same_file(&d.join("new.jsonl"), &d.join(".").join("new.jsonl")));
        assert!(!same_file(&a, &d.join("b.ron")));
        fs::remove_dir_all(&d).unwrap();
    }
}
