//! Small file helpers shared by every writer of results.
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Read `path` (a `what`); a missing file is `Error::NotFound`, and both say `fix`.
pub fn read_file(path: &Path, what: &str, fix: &str) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::NotFound(format!("{}: cannot read {what} ({e}); {fix}", path.display()))
        } else {
            Error::io(path, format!("cannot read {what} ({fix})"))(e)
        }
    })
}

/// `read_file` for text.
pub fn read_text(path: &Path, what: &str, fix: &str) -> Result<String> {
    String::from_utf8(read_file(path, what, fix)?)
        .map_err(|e| Error::Invalid(format!("{}: {what} is not UTF-8 ({e}); {fix}", path.display())))
}

/// `path` made absolute (for provenance recorded in metadata); as given if it does not exist.
/// 64-bit FNV-1a: a content fingerprint for files a later stage must match (not a
/// cryptographic hash).
pub fn fnv1a(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| (h ^ x as u64).wrapping_mul(0x100_0000_01b3))
}

pub fn absolute(path: &Path) -> String {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf()).display().to_string()
}

/// `target` as a path relative to the folder `base` (`../../models/x`), both made
/// absolute against the working directory and normalised lexically (neither needs to
/// exist); `None` on Windows path prefixes (another drive).
pub fn relative_to(target: &Path, base: &Path) -> Option<std::path::PathBuf> {
    use std::path::Component;
    let parts = |p: &Path| -> Option<Vec<std::ffi::OsString>> {
        let full = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().ok()?.join(p) };
        let mut out = Vec::new();
        for c in full.components() {
            match c {
                Component::Prefix(_) => return None,
                Component::RootDir | Component::CurDir => {}
                Component::ParentDir => {
                    out.pop();
                }
                Component::Normal(s) => out.push(s.to_os_string()),
            }
        }
        Some(out)
    };
    let (t, b) = (parts(target)?, parts(base)?);
    let common = t.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let ups = std::iter::repeat_n(std::ffi::OsString::from(".."), b.len() - common);
    Some(ups.chain(t[common..].iter().cloned()).collect())
}

/// Write `data` to `path` so that a reader (or a resumed run) sees either the old file or
/// the complete new one: write a sibling temp file, fsync it, rename over the target.
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    let fail = |what: &str, e: std::io::Error| Error::io(path, what)(e);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| fail("cannot create its folder", e))?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(name);
    let mut f = std::fs::File::create(&tmp).map_err(|e| fail("cannot create temp file", e))?;
    let written = f
        .write_all(data)
        .and_then(|_| f.sync_all())
        .map_err(|e| fail("cannot write (disk full?); the previous file, if any, is unchanged", e))
        .and_then(|_| {
            std::fs::rename(&tmp, path).map_err(|e| {
                fail("cannot rename temp file into place; the previous file, if any, is unchanged", e)
            })
        });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp); // never leave half a file behind
    }
    written
}

/// `p` as the filesystem resolves it (relative to the working folder, through symlinks and
/// `..`), also when it does not exist yet: its nearest existing ancestor is resolved and
/// the rest appended.
fn resolved(p: &Path) -> std::path::PathBuf {
    let abs = std::env::current_dir().map(|d| d.join(p)).unwrap_or_else(|_| p.to_path_buf());
    let mut tail = vec![];
    let mut head = abs.as_path();
    loop {
        if let Ok(mut r) = head.canonicalize() {
            r.extend(tail.iter().rev());
            return r;
        }
        match (head.parent(), head.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_owned());
                head = parent;
            }
            _ => return abs,
        }
    }
}

/// Refuses a command whose output is one of its own inputs (`import-torch --run a
/// --out a`, `predict --input r.json --out r.json`): writing over what it reads destroys
/// the original, and an error half-way would leave neither. `(flag, path)` pairs; the
/// error names both.
pub fn refuse_overwriting(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<()> {
    for (oflag, o) in outputs {
        let ro = resolved(o);
        if let Some((iflag, i)) = inputs.iter().find(|(_, i)| resolved(i) == ro) {
            return Err(Error::Invalid(format!(
                "{oflag} {} is the {iflag} {} this command reads: writing it would destroy the input; \
                 choose another {oflag}",
                o.display(),
                i.display()
            )));
        }
    }
    Ok(())
}

/// Fails fast, before minutes of work, when the file `out` could not be written at the
/// end: its folder is created and a probe file written and removed there.
pub fn ensure_writable(out: &Path) -> Result<()> {
    if out.is_dir() {
        return Err(Error::Invalid(format!("{}: is a folder; name the output file", out.display())));
    }
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    ensure_writable_dir(dir).map_err(|e| Error::Invalid(format!("{}: cannot be written: {e}", out.display())))
}

/// As [`ensure_writable`], for an output folder.
pub fn ensure_writable_dir(dir: &Path) -> Result<()> {
    let fail = |e: std::io::Error| Error::Invalid(format!("output folder {}: {e}", dir.display()));
    std::fs::create_dir_all(dir).map_err(fail)?;
    let probe = dir.join(format!(".zlik-write-probe{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(fail)?;
    std::fs::remove_file(&probe).map_err(fail)
}

/// `runs/<name>`, where `name` must be one plain folder name: `../x` or `/abs` would
/// write outside `runs`.
pub fn run_folder(runs: &Path, name: &str) -> Result<std::path::PathBuf> {
    let mut parts = Path::new(name).components();
    match (parts.next(), parts.next()) {
        (Some(std::path::Component::Normal(_)), None) => Ok(runs.join(name)),
        _ => Err(Error::Invalid(format!(
            "--name {name:?}: must be a plain folder name (no `/`, `..` or absolute path); the run goes to {}/<name>",
            runs.display()
        ))),
    }
}

/// A progress-bar factory the CLI injects into long library calls (training, eval):
/// the total and a label → an `indicatif` bar. Library callers pass `None`.
pub type ProgressBarFn = fn(u64, &str) -> indicatif::ProgressBar;

/// The first number in a parsed TOML config that is NaN or infinite, as `[table] key`
/// (`[mppi.weights] path`, `[tune] temperature[2]`): config validation refuses these
/// before any range check, so a key added later is covered without code of its own.
pub fn non_finite_number(v: &toml::Value) -> Option<String> {
    fn walk(v: &toml::Value, table: &str, key: &str) -> Option<String> {
        match v {
            toml::Value::Float(x) if !x.is_finite() => Some(format!("[{table}] {key}")),
            toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
                let inner = match (table.is_empty(), v.is_table()) {
                    (true, true) => (k.clone(), String::new()),
                    (true, false) => (String::new(), k.clone()),
                    (false, true) => (format!("{table}.{k}"), String::new()),
                    (false, false) => (table.to_string(), k.clone()),
                };
                walk(v, &inner.0, &inner.1)
            }),
            toml::Value::Array(a) => {
                a.iter().enumerate().find_map(|(i, v)| walk(v, table, &format!("{key}[{i}]")))
            }
            _ => None,
        }
    }
    walk(v, "", "")
}

/// A file written under a temporary name beside its target: renamed into place by
/// [`TempFile::commit`], removed when dropped uncommitted (an error or a full disk half
/// way), so a failed writer leaves neither half a file nor a stray temp file.
pub struct TempFile {
    pub path: std::path::PathBuf,
    committed: bool,
}

impl TempFile {
    pub fn new(path: std::path::PathBuf) -> Self {
        Self { path, committed: false }
    }

    /// Rename onto `target` (atomic on one file system).
    pub fn commit(mut self, target: &Path) -> Result<()> {
        std::fs::rename(&self.path, target)
            .map_err(Error::io(target, "cannot move the finished file into place"))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_between_folders() {
        let r = |t: &str, b: &str| relative_to(Path::new(t), Path::new(b)).unwrap();
        assert_eq!(r("/p/models/enc", "/p/runs/quick/zlik"), Path::new("../../../models/enc"));
        assert_eq!(r("/p/runs/x/enc", "/p/runs/x"), Path::new("enc"));
        assert_eq!(r("/p/./a/../enc", "/p/runs"), Path::new("../enc"));
        assert_eq!(r("/enc", "/p"), Path::new("../enc"));
    }

    #[test]
    fn a_failed_atomic_write_leaves_no_temp_file_and_run_names_stay_inside_runs() {
        let dir = std::env::temp_dir().join(format!("zlik-util-{}", std::process::id()));
        let target = dir.join("checkpoint.safetensors");
        std::fs::create_dir_all(target.join("in-the-way")).unwrap(); // rename onto a non-empty folder fails
        let e = write_atomic(&target, b"new").unwrap_err().to_string();
        assert!(e.contains("previous file") && e.contains("unchanged"), "{e}");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, vec![std::ffi::OsString::from("checkpoint.safetensors")], "no temp file left");
        let e = ensure_writable(&target.join("in-the-way")).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        std::fs::write(dir.join("file"), b"").unwrap();
        assert!(ensure_writable_dir(&dir.join("file/sub")).is_err(), "a folder under a file");
        for bad in ["../../x", "/tmp/x", "a/b", "..", ""] {
            assert!(run_folder(Path::new("runs"), bad).is_err(), "{bad:?}");
        }
        assert_eq!(run_folder(Path::new("runs"), "q-zlik").unwrap(), Path::new("runs/q-zlik"));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A failed write names the path and what was being done, and keeps the OS error as
    /// its source (for `{:#}` chains and `downcast_ref`).
    #[test]
    fn io_errors_name_the_path_and_keep_the_os_error() {
        let blocker = std::env::temp_dir().join(format!("zlik-io-{}", std::process::id()));
        std::fs::write(&blocker, b"a file where a folder should be").expect("temp file");
        let target = blocker.join("results.json");
        let e = super::write_atomic(&target, b"{}").expect_err("a file as parent folder");
        let _ = std::fs::remove_file(&blocker);
        assert!(matches!(e, crate::error::Error::Io { .. }), "{e:?}");
        assert!(e.to_string().contains(&blocker.display().to_string()), "{e}");
        let source = std::error::Error::source(&e).expect("the io::Error is kept");
        assert!(source.is::<std::io::Error>(), "{source}");
    }

    /// A writer that fails half way (here: returns before `commit`) leaves no temp
    /// file; a committed one is in place (what `generate` and `import-ros2` rely on).
    #[test]
    fn an_uncommitted_temp_file_is_removed() {
        let dir = std::env::temp_dir().join(format!("zlik-tempfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |fail: bool| -> Result<()> {
            let tmp = TempFile::new(dir.join("shard-0000.mcap.tmp"));
            std::fs::write(&tmp.path, b"half a shard").unwrap();
            if fail {
                return Err(Error::Invalid("no space left on device".into()));
            }
            tmp.commit(&dir.join("shard-0000.mcap"))
        };
        assert!(write(true).is_err());
        assert!(!dir.join("shard-0000.mcap.tmp").exists() && !dir.join("shard-0000.mcap").exists());
        write(false).unwrap();
        assert!(!dir.join("shard-0000.mcap.tmp").exists() && dir.join("shard-0000.mcap").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
