//! Small file helpers shared by every writer of results.
use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Read `path` (a `what`); a missing file is `Error::NotFound`, and both say `fix`.
pub fn read_file(path: &Path, what: &str, fix: &str) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| {
        let m = format!("{}: cannot read {what} ({e}); {fix}", path.display());
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::NotFound(m)
        } else {
            Error::Invalid(m)
        }
    })
}

/// `read_file` for text.
pub fn read_text(path: &Path, what: &str, fix: &str) -> Result<String> {
    String::from_utf8(read_file(path, what, fix)?)
        .map_err(|e| Error::Invalid(format!("{}: {what} is not UTF-8 ({e}); {fix}", path.display())))
}

/// `path` made absolute (for provenance recorded in metadata); as given if it does not exist.
pub fn absolute(path: &Path) -> String {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf()).display().to_string()
}

/// Write `data` to `path` so that a reader (or a resumed run) sees either the old file or
/// the complete new one: write a sibling temp file, fsync it, rename over the target.
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    let fail = |what: &str, e: std::io::Error| Error::Invalid(format!("{}: {what}: {e}", path.display()));
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| fail("cannot create its folder", e))?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(name);
    let mut f = std::fs::File::create(&tmp).map_err(|e| fail("cannot create temp file", e))?;
    f.write_all(data).and_then(|_| f.sync_all()).map_err(|e| fail("cannot write", e))?;
    std::fs::rename(&tmp, path).map_err(|e| fail("cannot rename temp file into place", e))
}
