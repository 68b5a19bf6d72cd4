//! One error type for the whole crate: every message names what failed and how to fix it.
use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    #[error("{op}: shape mismatch: {lhs:?} vs {rhs:?} ({why})")]
    Shape { op: &'static str, lhs: Vec<usize>, rhs: Vec<usize>, why: String },
    #[error("{op}: tensors live on different devices ({a} vs {b}); move one with .to_device()")]
    DeviceMismatch { op: &'static str, a: String, b: String },
    #[error("{0}")]
    NoAdapter(String),
    #[error("wgpu error in {context}: {message}")]
    Gpu { context: String, message: String },
    #[error("non-finite value (NaN/Inf) first produced by op `{op}` at element {index}: {value}")]
    NonFinite { op: String, index: usize, value: f32 },
    #[error("{0}")]
    Invalid(String),
    /// Ctrl-C or SIGTERM during training: the checkpoint was saved first.
    #[error("{0}")]
    Interrupted(String),
    /// A config value out of range: `field` is `[section] key`.
    #[error("{field} = {value}: must be {allowed}")]
    Config { field: String, value: String, allowed: String },
    /// A checkpoint, embedding table or other saved state at `path` that cannot be used
    /// as it is (corrupt, truncated, of another model or format); `problem` says how to fix it.
    #[error("{}: {problem}", path.display())]
    Checkpoint { path: std::path::PathBuf, problem: String },
    /// A dataset folder or shard at `path` that cannot be read as one; `problem` names the
    /// record or field and the fix.
    #[error("{}: {problem}", path.display())]
    Data { path: std::path::PathBuf, problem: String },
    /// Arrays handed to `op` (predict, rollout, …) of the wrong size or with non-finite
    /// values; Python raises `ValueError`.
    #[error("{op}: {problem}")]
    Input { op: &'static str, problem: String },
    /// A config file (a path, or a built-in `configs/…` label) that does not parse or
    /// does not validate.
    #[error("config {file}: {problem}")]
    ConfigFile { file: String, problem: String },
    /// A file the user named (or a stage left behind) is not there; the message says
    /// which and what makes it.
    #[error("{0}")]
    NotFound(String),
    /// A file-system operation on `path` failed; `action` says what was being done (and
    /// how to fix it where we know); the OS error is kept as the source.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        action: String,
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// `Error::Io` for `path`: `map_err(Error::io(path, "cannot create the folder"))`.
    pub fn io(path: &std::path::Path, action: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
        let (path, action) = (path.to_path_buf(), action.into());
        move |source| Error::Io { path, action, source }
    }
}

impl Error {
    pub fn checkpoint(path: &std::path::Path, problem: impl Into<String>) -> Error {
        Error::Checkpoint { path: path.to_path_buf(), problem: problem.into() }
    }

    pub fn data(path: &std::path::Path, problem: impl Into<String>) -> Error {
        Error::Data { path: path.to_path_buf(), problem: problem.into() }
    }
}

pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn shape_err<T>(
    op: &'static str,
    lhs: &[usize],
    rhs: &[usize],
    why: impl Into<String>,
) -> Result<T> {
    Err(Error::Shape { op, lhs: lhs.to_vec(), rhs: rhs.to_vec(), why: why.into() })
}
