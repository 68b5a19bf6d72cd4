//! What keeps a run folder safe while a trainer owns it: an advisory lock (a second
//! trainer gets an error naming the holder's pid instead of silently overwriting its
//! checkpoints), removal of temp files a killed writer left, and Ctrl-C/SIGTERM turned
//! into "save a checkpoint, then stop".
use crate::error::{Error, Result};
use std::io::Write;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

pub const LOCK: &str = ".lock";

/// Held while a trainer writes a run folder; dropping it releases the lock (so does the
/// kernel when the process dies, even by kill -9).
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    pub fn acquire(run_dir: &Path) -> Result<Self> {
        let path = run_dir.join(LOCK);
        let io = |what: &str, e: std::io::Error| Error::io(&path, what)(e);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| io("cannot open the run lock", e))?;
        // SAFETY: flock on a file descriptor we own; no memory is shared with the kernel.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            return Err(Error::Invalid(format!(
                "{} is in use by another trainer ({}); wait for it to finish, or train into \
                 another run folder (--name)",
                run_dir.display(),
                if holder.trim().is_empty() { "pid unknown".to_string() } else { holder.trim().to_string() }
            )));
        }
        file.set_len(0).map_err(|e| io("cannot write the run lock", e))?;
        write!(file, "pid {}", std::process::id()).map_err(|e| io("cannot write the run lock", e))?;
        Ok(Self { _file: file })
    }
}

/// Fault injection for the cluster test (`python/tests/test_study.py`, docs/reliability.md):
/// with `ZLIK_TEST_HOLD=<run folder suffix>@<step>`, the trainer of a run folder whose path
/// ends so, having just saved its checkpoint at that step, writes `<run>/held.pid`
/// ("<pid> <parent pid>") and waits to be killed: a worker dying mid-training at a known
/// point. Once per folder (the marker stays); after 10 minutes it trains on. Without the
/// variable: nothing.
pub fn hold_if_asked(run_dir: &Path, step: usize) {
    let Ok(v) = std::env::var("ZLIK_TEST_HOLD") else { return };
    let Some((suffix, at)) = v.rsplit_once('@') else { return };
    if at.parse() != Ok(step) || !run_dir.ends_with(suffix) {
        return;
    }
    // Once per run folder: the retried trainer finds the marker and trains on.
    let marker = std::fs::OpenOptions::new().write(true).create_new(true).open(run_dir.join("held.pid"));
    let me = format!("{} {}", std::process::id(), std::os::unix::process::parent_id());
    if marker.and_then(|mut f| f.write_all(me.as_bytes())).is_ok() {
        log::warn!("ZLIK_TEST_HOLD: holding {} at step {step}", run_dir.display());
        std::thread::sleep(std::time::Duration::from_secs(600));
    }
}

/// `*.tmp<pid>` files of `write_atomic` left by a writer that died (kill -9, full disk);
/// only safe to call while holding the folder's lock. Returns what was removed.
pub fn remove_stale_temp_files(run_dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(run_dir) else { return vec![] };
    let stale = |p: &Path| {
        let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        n.rsplit_once(".tmp")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
    };
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && stale(p))
        .filter(|p| std::fs::remove_file(p).is_ok())
        .collect()
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(sig: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
    // A second Ctrl-C kills at once, as users expect when a save hangs.
    // SAFETY: signal() is async-signal-safe.
    unsafe {
        libc::signal(sig, libc::SIG_DFL);
    }
}

/// From now on SIGINT/SIGTERM only set a flag that [`interrupted`] reads.
pub fn catch_interrupts() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores an atomic and calls signal(), both async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_names_the_holder_and_stale_temp_files_go() {
        let dir = std::env::temp_dir().join(format!("zlik-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let held = RunLock::acquire(&dir).unwrap();
        let e = RunLock::acquire(&dir).err().expect("second lock refused").to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())) && e.contains("--name"), "{e}");
        drop(held);
        let _again = RunLock::acquire(&dir).expect("released on drop");
        std::fs::write(dir.join("checkpoint.safetensors.tmp4242"), b"half").unwrap();
        std::fs::write(dir.join("notes.tmp"), b"mine").unwrap();
        let removed = remove_stale_temp_files(&dir);
        assert_eq!(removed, vec![dir.join("checkpoint.safetensors.tmp4242")]);
        assert!(dir.join("notes.tmp").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
