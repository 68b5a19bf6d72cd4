//! `zlik drive`: closed-loop MPPI with each trained model of a study folder as its
//! dynamics, on damaged cars in the simulator (`crate::plan::drive_study`).
use crate::deploy::Predictor;
use crate::device::{Device, DeviceKind};
use crate::plan::drive::DriveFile;
use crate::plan::drive_study::{run, write_report, DriveModel, Told};
use std::path::PathBuf;

#[derive(clap::Args, Clone)]
pub struct DriveArgs {
    /// The folder of trained runs (`zlik reproduce`'s <runs>/<preset>): zlik, clean, anycar.
    #[arg(long, value_name = "DIR")]
    pub runs: PathBuf,
    /// A built-in drive config (drive, drive-tiny; `zlik config list`) or a TOML path.
    #[arg(long, default_value = "drive")]
    pub config: String,
    /// Where drive.md, drive.json and the figures go (default: <runs>/drive).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Sentence-encoder folder (ZLIK embeds each draw's description; they are new sentences).
    #[arg(long = "encoder", env = "ZLIK_ENCODER", value_name = "DIR")]
    pub encoder: Option<PathBuf>,
    /// Backend of the models.
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
    pub device: DeviceKind,
}

pub fn drive(a: &DriveArgs) -> anyhow::Result<()> {
    let f = DriveFile::load_named(&a.config)?;
    let dev = Device::open(a.device)?;
    let load = |name: &str| -> anyhow::Result<Option<Predictor>> {
        let dir = a.runs.join(name);
        if !dir.join(crate::persist::BEST).exists() {
            log::warn!("{}: no trained run, left out of the drive", dir.display());
            return Ok(None);
        }
        Ok(Some(Predictor::load(&dir, &dev, a.encoder.as_deref())?))
    };
    let (zlik, clean, anycar) = (load("zlik")?, load("clean")?, load("anycar")?);
    let mut models = vec![];
    if let Some(p) = &zlik {
        models.push(DriveModel {
            label: "zlik (true description)".into(),
            predictor: Some(p),
            told: Told::Truth,
        });
        models.push(DriveModel {
            label: "zlik (\"no damage\")".into(),
            predictor: Some(p),
            told: Told::NoDamage,
        });
    }
    if let Some(p) = &clean {
        models.push(DriveModel { label: "clean".into(), predictor: Some(p), told: Told::Truth });
    }
    if let Some(p) = &anycar {
        models.push(DriveModel { label: "anycar (zero-shot)".into(), predictor: Some(p), told: Told::Truth });
    }
    // The ceiling: the simulator itself as the planner's model (the same MPPI).
    models.push(DriveModel { label: "oracle (simulator)".into(), predictor: None, told: Told::Truth });
    if models.len() == 1 {
        anyhow::bail!(
            "{}: none of zlik, clean, anycar is trained there; run `zlik reproduce` first",
            a.runs.display()
        );
    }
    let d = &f.drive;
    let total = d.courses.len() * d.classes.len() * d.draws * models.len();
    let bar = super::progress(total as u64, "driving");
    let t = std::time::Instant::now();
    let episodes = run(&f, &models, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let out = a.out.clone().unwrap_or_else(|| a.runs.join("drive"));
    write_report(&f, &episodes, &out)?;
    println!(
        "{} episodes in {:.1} s -> {}",
        episodes.len(),
        t.elapsed().as_secs_f64(),
        out.join("drive.md").display()
    );
    Ok(())
}
