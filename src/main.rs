use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = zlik::cli::Cli::parse();
    match zlik::cpu::on_pool(|| zlik::cli::run(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
