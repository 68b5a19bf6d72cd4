//! Library code reports progress and skipped inputs through `log`; the front ends (this
//! CLI, the Python module) decide where it goes. This one prints each message on stderr
//! as it was written, `warning: ` before warnings; `ZLIK_LOG=warn|error|off|debug`
//! changes the level (default `info`).
use log::{Level, LevelFilter, Log, Metadata, Record};

struct Stderr;

impl Log for Stderr {
    fn enabled(&self, m: &Metadata) -> bool {
        m.level() <= log::max_level() && m.target().starts_with("zlik")
    }
    fn log(&self, r: &Record) {
        if self.enabled(r.metadata()) {
            match r.level() {
                Level::Warn => eprintln!("warning: {}", r.args()),
                Level::Error => eprintln!("error: {}", r.args()),
                _ => eprintln!("{}", r.args()),
            }
        }
    }
    fn flush(&self) {}
}

/// Install the stderr logger (a second call is a no-op).
pub fn init() {
    let level = match std::env::var("ZLIK_LOG").ok().as_deref().map(str::to_ascii_lowercase).as_deref() {
        Some("off") => LevelFilter::Off,
        Some("error") => LevelFilter::Error,
        Some("warn") => LevelFilter::Warn,
        Some("debug") => LevelFilter::Debug,
        Some("trace") => LevelFilter::Trace,
        _ => LevelFilter::Info,
    };
    if log::set_logger(&Stderr).is_ok() {
        log::set_max_level(level);
    }
}
