//! Every TOML file that ships inside the binary, in one table, so `zlik` works outside
//! the checkout and there is one place to look: run configs (`configs/*.toml`), vehicles
//! (`configs/vehicles/*.toml`), dataset presets (`configs/datasets.toml`) and closed-loop
//! driving (`configs/drive*.toml`).

/// (name, text) of the run configs: model sizes, training schedules, data choices.
pub const RUN_CONFIGS: [(&str, &str); 3] = [
    ("paper", include_str!("../configs/paper.toml")),
    ("quick", include_str!("../configs/quick.toml")),
    ("tiny", include_str!("../configs/tiny.toml")),
];

/// (id, text) of the simulated vehicles.
pub const VEHICLES: [(&str, &str); 3] = [
    ("train_4wd", include_str!("../configs/vehicles/train_4wd.toml")),
    ("test_fwd", include_str!("../configs/vehicles/test_fwd.toml")),
    ("scale_10th", include_str!("../configs/vehicles/scale_10th.toml")),
];

/// (name, text) of the closed-loop driving configs (`zlik drive --config`).
pub const DRIVE_CONFIGS: [(&str, &str); 13] = [
    ("drive", include_str!("../configs/drive.toml")),
    ("drive-tiny", include_str!("../configs/drive-tiny.toml")),
    ("drive-paper", include_str!("../configs/drive-paper.toml")),
    ("drive-onset", include_str!("../configs/drive-onset.toml")),
    ("drive-onset-quick", include_str!("../configs/drive-onset-quick.toml")),
    ("drive-onset-tiny", include_str!("../configs/drive-onset-tiny.toml")),
    ("drive-latent", include_str!("../configs/drive-latent.toml")),
    ("drive-latent-quick", include_str!("../configs/drive-latent-quick.toml")),
    ("drive-latent-paper", include_str!("../configs/drive-latent-paper.toml")),
    ("drive-latent-tiny", include_str!("../configs/drive-latent-tiny.toml")),
    ("drive-latent-late", include_str!("../configs/drive-latent-late.toml")),
    ("drive-preannounced", include_str!("../configs/drive-preannounced.toml")),
    ("drive-cold", include_str!("../configs/drive-cold.toml")),
];

/// The dataset presets and their sets.
pub const DATASETS: &str = include_str!("../configs/datasets.toml");

/// The text of the built-in file called `name`.
pub fn find(table: &[(&'static str, &'static str)], name: &str) -> Option<&'static str> {
    table.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The names in `table`, comma-separated (for "built in are …" messages).
pub fn names(table: &[(&str, &str)]) -> String {
    table.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}
