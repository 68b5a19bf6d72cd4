//! `cargo bench` entry point: the same measurements as `zlik bench kernels`
//! (flags: --json, --quick, --large, --only SECTION; device from ZLIK_DEVICE).
fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let only = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1).cloned());
    let opts = zlik::bench::BenchOptions {
        json: args.iter().any(|a| a == "--json"),
        quick: args.iter().any(|a| a == "--quick"),
        large: args.iter().any(|a| a == "--large"),
        only,
    };
    let kind = std::env::var("ZLIK_DEVICE").unwrap_or_default().parse()?;
    zlik::bench::kernels(kind, &opts)
}
