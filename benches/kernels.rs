//! `cargo bench` entry point: the same measurements as `zlik bench kernels`.
fn main() -> anyhow::Result<()> {
    let json = std::env::args().any(|a| a == "--json");
    let quick = std::env::args().any(|a| a == "--quick");
    let kind = std::env::var("ZLIK_DEVICE").unwrap_or_default().parse()?;
    zlik::bench::kernels(kind, json, quick)
}
