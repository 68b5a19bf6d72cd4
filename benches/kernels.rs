//! `cargo bench` entry point: exactly `zlik bench kernels` (same flags: --json, --quick,
//! --large, --only SECTION, --device; device also from ZLIK_DEVICE). `cargo bench` adds
//! `--bench`, which is dropped.
use clap::Parser;

fn main() -> anyhow::Result<()> {
    let args = std::env::args().skip(1).filter(|a| a != "--bench");
    let cli =
        zlik::cli::Cli::parse_from(["zlik", "bench", "kernels"].into_iter().map(String::from).chain(args));
    zlik::logger::init();
    zlik::cli::run(cli)
}
