use clap::Parser;

fn main() -> std::process::ExitCode {
    // A closed stdout (`zlik bench model | head -1`) ends the process quietly, as for any
    // Unix tool, instead of `println!` panicking with a backtrace (Rust ignores SIGPIPE).
    #[cfg(unix)]
    // SAFETY: called first thing, before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = zlik::cli::Cli::parse();
    zlik::logger::init();
    match zlik::cpu::on_pool(|| zlik::cli::run(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // 130 = 128 + SIGINT, what a shell reports for a process stopped by Ctrl-C.
            let interrupted =
                e.chain().any(|c| matches!(c.downcast_ref(), Some(zlik::Error::Interrupted(_))));
            std::process::ExitCode::from(if interrupted { 130 } else { 1 })
        }
    }
}
