//! `zlik config list|show`: the TOML files built into the binary (`crate::builtin`).
use clap::Subcommand;

#[derive(Subcommand)]
pub enum ConfigWhat {
    /// Every built-in config with where its source lives in the checkout.
    List,
    /// Print one built-in config's TOML (copy it, edit it, pass the path to `--config`).
    Show {
        /// A run config (`quick`, `paper`), `vehicles/<id>` or `datasets`.
        name: String,
    },
}

/// Every built-in config as (name for `zlik config show`, checkout path, text).
fn builtin_configs() -> Vec<(String, String, &'static str)> {
    use crate::builtin::{DATASETS, DRIVE_CONFIGS, RUN_CONFIGS, VEHICLES};
    let runs = RUN_CONFIGS
        .iter()
        .chain(&DRIVE_CONFIGS)
        .map(|(n, t)| (n.to_string(), format!("configs/{n}.toml"), *t));
    let vehicles =
        VEHICLES.iter().map(|(n, t)| (format!("vehicles/{n}"), format!("configs/vehicles/{n}.toml"), *t));
    let datasets = std::iter::once(("datasets".to_string(), "configs/datasets.toml".to_string(), DATASETS));
    runs.chain(vehicles).chain(datasets).collect()
}

pub fn run(what: ConfigWhat) -> anyhow::Result<()> {
    let all = builtin_configs();
    match what {
        ConfigWhat::List => {
            for (name, path, _) in &all {
                println!("{name:<22} {path}");
            }
        }
        ConfigWhat::Show { name } => {
            let Some((_, _, text)) = all.iter().find(|(n, _, _)| *n == name) else {
                let names: Vec<&str> = all.iter().map(|(n, _, _)| n.as_str()).collect();
                anyhow::bail!("no built-in config {name:?}: built in are {}", names.join(", "));
            };
            print!("{text}");
        }
    }
    Ok(())
}
