//! Library code reports progress and skipped inputs through `log`; the front ends (the
//! CLI, the Python module) decide where it goes. Both install this sink: each message on
//! stderr as it was written, `warning: ` before warnings; `ZLIK_LOG=warn|error|off|debug`
//! changes the level (default `info`).
//! With `ZLIK_VULKAN_VALIDATION=1` it also takes the Vulkan validation layer's messages
//! from wgpu (`crate::gpu::validation`).
use crate::gpu::validation;
use log::{Level, LevelFilter, Log, Metadata, Record};
use std::sync::atomic::{AtomicBool, Ordering};

static VALIDATION: AtomicBool = AtomicBool::new(false);

struct Stderr;

impl Log for Stderr {
    fn enabled(&self, m: &Metadata) -> bool {
        let validation = VALIDATION.load(Ordering::Relaxed) && validation::is_validation_target(m.target());
        (m.level() <= log::max_level() && m.target().starts_with("zlik")) || validation
    }
    fn log(&self, r: &Record) {
        if VALIDATION.load(Ordering::Relaxed) && validation::is_validation_target(r.target()) {
            // The Vulkan validation layer: errors fail the next GPU check; the rest is
            // shown at ZLIK_LOG=debug.
            if r.level() == Level::Error {
                let message = r.args().to_string();
                if validation::record(&message) {
                    eprintln!("error: Vulkan validation: {message}");
                }
            } else if log::max_level() >= LevelFilter::Debug {
                eprintln!("Vulkan validation ({}): {}", r.level(), r.args());
            }
            return;
        }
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
        VALIDATION.store(validation::enabled(), Ordering::Relaxed);
        // The layer's errors must reach the sink whatever ZLIK_LOG says.
        log::set_max_level(if validation::enabled() { level.max(LevelFilter::Error) } else { level });
    }
}
