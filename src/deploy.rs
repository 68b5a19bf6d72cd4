//! A trained model ready for a planner: load a checkpoint alone, turn a damage
//! description into z_x (table lookup, else the sentence encoder + frozen text head found
//! through the tables' provenance), predict raw (un-normalised) deltas from raw inputs,
//! and roll them out into world poses. The CLI (`zlik predict`) and the Python package
//! both sit on this.
use crate::autograd::{no_grad, Tensor};
use crate::data::pose::rollout;
use crate::data::window::{CHANNELS, CMD_DIM, POSE_DIM};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::models::vicreg::TextHead;
use crate::models::Ctx;
use crate::nn::Module;
use crate::persist::{load_text_head, model_file, model_from, Loaded};
use crate::text::{EmbeddingTable, SentenceEncoder};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub struct Predictor {
    pub model: Loaded,
    pub device: Device,
    z_table: Option<EmbeddingTable>,
    /// The text head embedded in the checkpoint (format 2), if any.
    head: Option<TextHead>,
    /// The encoder (and, for older checkpoints, the text head) for sentences the table
    /// lacks, loaded on first use.
    encoder: OnceLock<std::result::Result<(SentenceEncoder, Option<TextHead>), String>>,
    minilm: Option<PathBuf>,
    /// `SentenceEncoder::content` of the encoder the z_x rows were made with (runs
    /// trained since it was recorded).
    encoder_content: Option<String>,
    pretrain: Option<PathBuf>,
    /// Planning calls encode the shared history once (`Predictor::rollouts`); off only
    /// to compare with the per-sample path (tests, `zlik bench plan`).
    pub shared_encoder: bool,
}

/// The z_x rows and text head a format-2 checkpoint carries (`damage.z`,
/// `damage.sentences`, `text_head.*`).
fn embedded(
    model: &Loaded,
    c: &crate::persist::checkpoint::Checkpoint,
    file: &Path,
    dev: &Device,
) -> Result<(Option<EmbeddingTable>, Option<TextHead>)> {
    let Some((sentences, rows)) = crate::persist::damage_rows(c, &model.cfg, file)? else {
        return Ok((None, None));
    };
    let dim = model.cfg.zlik.damage_dim;
    let mut table = EmbeddingTable::new(model.meta.get("encoder").map_or("unknown", String::as_str), dim);
    for (i, s) in sentences.iter().enumerate() {
        table.push_raw(s, &rows[i * dim..(i + 1) * dim])?;
    }
    let head = match (c.tensors.get("text_head.l1.weight"), c.tensors.get("text_head.l3.weight")) {
        (Some((s1, _)), Some((s3, _))) if s1.len() == 2 && s3.len() == 2 => {
            let head = TextHead::new(s1[1], s3[0], &mut crate::rng::SplitMix64(0), dev)?;
            c.take_named(&crate::nn::named_under(&[("text_head", &head)]), false, file)?;
            head.set_trainable(false);
            Some(head)
        }
        _ => None,
    };
    Ok((Some(table), head))
}

impl Predictor {
    /// `path`: a run folder or checkpoint. `minilm` overrides the encoder folder recorded
    /// in the sentence table (needed when the model moved to another machine).
    pub fn load(path: &Path, device: &Device, minilm: Option<&Path>) -> Result<Self> {
        // Read once: the model, and (format 2) the z_x rows and text head it carries;
        // older runs point at the z_x table instead.
        let file = model_file(path);
        let c = crate::persist::checkpoint::Checkpoint::load(&file)?;
        let model = model_from(&c, &file, device)?;
        let (inside, head) = embedded(&model, &c, &file, device)?;
        let recorded_table = match model.meta.get("damage_table") {
            Some(p) if model.kind.uses_damage() && (inside.is_none() || Path::new(p).exists()) => {
                Some(EmbeddingTable::load(Path::new(p))?)
            }
            _ => None,
        };
        let pretrain = recorded_table.as_ref().and_then(|z| z.source.get("pretrain")).map(PathBuf::from);
        // The encoder for new sentences: the caller's, else $ZLIK_ENCODER, else the first
        // recorded folder that exists: beside the run as it was (relative: the project
        // moved together), where it was (absolute), or through an older run's tables.
        let from_tables = recorded_table
            .as_ref()
            .and_then(|z| z.source.get("sentence_table"))
            .and_then(|t| EmbeddingTable::read_source(Path::new(t)).ok())
            .and_then(|s| s.get("model_path").cloned())
            .map(PathBuf::from);
        let run_dir = file.parent().unwrap_or(Path::new("."));
        let meta = &model.meta;
        let recorded = [
            meta.get("encoder_path_relative").map(|r| run_dir.join(r)),
            meta.get("encoder_path").map(PathBuf::from),
            from_tables,
        ]
        .into_iter()
        .flatten()
        .find(|p| p.join("config.json").is_file());
        let encoder_content = meta.get("encoder_content").cloned();
        let z_table = inside.or(recorded_table);
        let minilm = minilm
            .map(Path::to_path_buf)
            .or_else(|| {
                std::env::var_os("ZLIK_ENCODER")
                    .or_else(|| std::env::var_os("ZLIK_MINILM"))
                    .map(PathBuf::from)
            })
            .or(recorded);
        Ok(Self {
            model,
            device: device.clone(),
            z_table,
            head,
            encoder: OnceLock::new(),
            minilm,
            encoder_content,
            pretrain,
            shared_encoder: true,
        })
    }

    /// A predictor around a model with no tables or text head (benchmarks, tests): z_x
    /// must be given as vectors.
    pub fn from_loaded(model: Loaded, device: &Device) -> Self {
        Self {
            model,
            device: device.clone(),
            z_table: None,
            head: None,
            encoder: OnceLock::new(),
            minilm: None,
            encoder_content: None,
            pretrain: None,
            shared_encoder: true,
        }
    }

    pub fn uses_damage(&self) -> bool {
        self.model.kind.uses_damage()
    }
    /// Whether a sentence outside the model's table can be embedded (an encoder is known).
    pub fn can_embed_new(&self) -> bool {
        self.uses_damage() && self.minilm.is_some()
    }
    pub fn history(&self) -> usize {
        self.model.cfg.zlik.history
    }
    pub fn horizon(&self) -> usize {
        self.model.cfg.zlik.horizon
    }
    /// Width of the conditioning input: z_x's, or the health vector's (`zlik-health`).
    pub fn damage_dim(&self) -> usize {
        self.model.kind.condition_dim(&self.model.cfg).unwrap_or(self.model.cfg.zlik.damage_dim)
    }

    /// The conditioning input for a car in `health` that the monitor describes as
    /// `sentence`: z_x for a text-conditioned kind, the health vector for `zlik-health`,
    /// none for the others (a planner's call).
    pub fn condition(&self, sentence: &str, health: &crate::sim::damage::Health) -> Result<Option<Vec<f32>>> {
        match self.model.kind.conditioning() {
            crate::models::Conditioning::Text => self.embed(&[sentence.to_string()]).map(Some),
            crate::models::Conditioning::Health => {
                Ok(Some(crate::models::health::health_vector(health).to_vec()))
            }
            _ => Ok(None),
        }
    }

    fn encoder(&self) -> Result<(&SentenceEncoder, &TextHead)> {
        let (enc, loaded) = self
            .encoder
            .get_or_init(|| {
                let Some(m) = &self.minilm else {
                    return Err(
                        "this sentence is not in the model's z_x table and no sentence encoder is known; \
                                pass --encoder DIR (Python: minilm=DIR) or set ZLIK_ENCODER to embed new sentences"
                            .to_string(),
                    );
                };
                let head = match (&self.head, &self.pretrain) {
                    (Some(_), _) => None,
                    (None, Some(p)) => Some(
                        load_text_head(p, &self.device)
                            .map_err(|e| format!("{e} (the text head that embeds new sentences)"))?
                            .0,
                    ),
                    (None, None) => {
                        return Err(
                            "this checkpoint carries no text head and names no pre-training run, so new \
                                    sentences cannot be embedded; retrain it with this version of zlik"
                                .to_string(),
                        )
                    }
                };
                let enc = SentenceEncoder::load(m, &self.device).map_err(|e| {
                    format!(
                        "{e}; new sentences need the run's sentence encoder: pass --encoder DIR \
                         (Python: minilm=DIR) or set ZLIK_ENCODER"
                    )
                })?;
                match &self.encoder_content {
                    Some(want) if *want != enc.content => Err(format!(
                        "{}: this sentence encoder is {}, but the model's descriptions were embedded with \
                         {want}; new sentences would land elsewhere in z_x space: pass --encoder (Python: \
                         minilm=DIR) with the encoder the run was trained with",
                        m.display(),
                        enc.content
                    )),
                    _ => Ok((enc, head)),
                }
            })
            .as_ref()
            .map_err(|e| Error::Invalid(e.clone()))?;
        let head =
            self.head.as_ref().or(loaded.as_ref()).ok_or_else(|| Error::Invalid("no text head".into()))?;
        Ok((enc, head))
    }

    /// z_x `[n, damage_dim]` of each text: the table's row if present, else encoded now.
    pub fn embed(&self, texts: &[String]) -> Result<Vec<f32>> {
        if !self.uses_damage() {
            let what = match self.model.kind.reads_health() {
                true => "it is told the simulator's health vector (models::health), not a sentence",
                false => "it reads no description",
            };
            return Err(Error::Invalid(format!("{} cannot embed a description: {what}", self.model.kind)));
        }
        let dim = self.damage_dim();
        let index = self.z_table.as_ref().map(|t| t.index()).unwrap_or_default();
        let missing: Vec<String> =
            texts.iter().filter(|t| !index.contains_key(t.as_str())).cloned().collect();
        let fresh = if missing.is_empty() {
            vec![]
        } else {
            let (enc, head) = self.encoder()?;
            let e = enc.embed(&missing, 64, &|_| {})?;
            no_grad(|| {
                head.forward(&Tensor::from_vec(e, &[missing.len(), enc.dim], &self.device)?, false)?.to_vec()
            })?
        };
        let mut out = Vec::with_capacity(texts.len() * dim);
        let mut k = 0;
        for t in texts {
            match (index.get(t.as_str()), &self.z_table) {
                (Some(&i), Some(tab)) => out.extend_from_slice(tab.row(i)),
                _ => {
                    out.extend_from_slice(&fresh[k * dim..(k + 1) * dim]);
                    k += 1;
                }
            }
        }
        Ok(out)
    }

    /// Raw history `[B, H, 8]` and future commands `[B, P, 2]` (+ z `[B, damage_dim]`)
    /// → raw predicted deltas `[B, P, 6]`; the model applies its own statistics. A
    /// non-finite prediction is an error naming its row.
    /// Inputs no vehicle can produce (`physical_inputs`) are refused by row, step and channel.
    pub fn predict(&self, b: usize, history: &[f32], future: &[f32], z: Option<&[f32]>) -> Result<Vec<f32>> {
        let (h, p) = (self.history(), self.horizon());
        if history.len() == b * h * CHANNELS && future.len() == b * p * CMD_DIM {
            physical_inputs(history, future, h, p)?;
        }
        let raw = self.predict_unchecked(b, history, future, z)?;
        let p = self.horizon();
        if let Some(i) = raw.iter().position(|x| !x.is_finite()) {
            return Err(Error::Input {
                op: "predict",
                problem: format!(
                    "the prediction for row {} is not finite (step {}, channel {}); the inputs are \
                 far outside what the model was trained on",
                    i / (p * 6),
                    i / 6 % p,
                    i % 6
                ),
            });
        }
        Ok(raw)
    }

    /// [`Predictor::predict`] that passes a non-finite prediction through: a planner
    /// scores that sample as infinitely costly instead of failing the whole call.
    pub fn predict_unchecked(
        &self,
        b: usize,
        history: &[f32],
        future: &[f32],
        z: Option<&[f32]>,
    ) -> Result<Vec<f32>> {
        self.infer(b, b, history, future, z)
    }

    /// [`Predictor::predict_unchecked`] for `k` command sequences `[K, P, 2]` from one
    /// history `[H, 8]` and z `[damage_dim]`: the encoder runs once (`Model::forward_shared`).
    pub fn predict_shared_unchecked(
        &self,
        k: usize,
        history: &[f32],
        future: &[f32],
        z: Option<&[f32]>,
    ) -> Result<Vec<f32>> {
        self.infer(1, k, history, future, z)
    }

    /// `hb` histories (1, or one per sequence) and `b` command sequences.
    fn infer(
        &self,
        hb: usize,
        b: usize,
        history: &[f32],
        future: &[f32],
        z: Option<&[f32]>,
    ) -> Result<Vec<f32>> {
        let (h, p, zd) = (self.history(), self.horizon(), self.damage_dim());
        if b == 0 {
            return Err(Error::Input {
                op: "predict",
                problem: "an empty batch (B = 0); give at least one history".into(),
            });
        }
        if history.len() != hb * h * CHANNELS || future.len() != b * p * CMD_DIM {
            return Err(Error::Input {
                op: "predict",
                problem: format!(
                    "history must be [{hb}, {h}, 8] and future_cmds [{b}, {p}, 2]; got {} and {} values",
                    history.len(),
                    future.len()
                ),
            });
        }
        if let Some(i) = history.iter().chain(future).position(|x| !x.is_finite()) {
            return Err(Error::Input {
                op: "predict",
                problem: format!("non-finite input value at flat index {i}"),
            });
        }
        let n = &self.model.norm;
        let hn: Vec<f32> = history.iter().enumerate().map(|(i, &x)| n.apply(i % CHANNELS, x)).collect();
        let fut: Vec<f32> =
            future.iter().enumerate().map(|(i, &x)| n.apply(POSE_DIM + i % CMD_DIM, x)).collect();
        let d = &self.device;
        let takes = self.model.kind.takes_condition();
        let needs = if self.model.kind.reads_health() { "the health vector" } else { "a damage description" };
        let zt = match (takes, z) {
            (true, Some(z)) if z.len() == hb * zd => Some(Tensor::from_vec(z.to_vec(), &[hb, zd], d)?),
            (true, Some(z)) => {
                return Err(Error::Input {
                    op: "predict",
                    problem: format!("the damage input must be [B, {zd}], got {} values", z.len()),
                })
            }
            (true, None) => {
                return Err(Error::Input {
                    op: "predict",
                    problem: format!("{} needs {needs}", self.model.kind),
                })
            }
            (false, _) => None,
        };
        let y = no_grad(|| -> Result<Vec<f32>> {
            let ht = Tensor::from_vec(hn, &[hb, h, CHANNELS], d)?;
            let ft = Tensor::from_vec(fut, &[b, p, 2], d)?;
            let m = &self.model.model;
            let y = if hb == b {
                m.forward(&ht, &ft, zt.as_ref(), &Ctx::eval())?
            } else {
                m.forward_shared(&ht, &ft, zt.as_ref(), &Ctx::eval())?
            };
            y.to_vec()
        })?;
        Ok(y.iter()
            .enumerate()
            .map(|(i, &v)| (v as f64 * n.std[i % POSE_DIM] + n.mean[i % POSE_DIM]) as f32)
            .collect())
    }
}

/// The most a ground vehicle moves in one step, any step rate from 1 Hz up (our choice:
/// 100 m/s is 360 km/h), and the fastest command it takes: past these an input is a unit
/// or sign error, not a state (docs/reliability.md, "Bad input").
const MAX_STEP_M: f32 = 100.0;
const MAX_COMMAND: f32 = 100.0;
/// A world position beyond 10 000 km, or an angle beyond 10^4 rad (unwrapped yaw after
/// about 1600 turns), is no pose on Earth a model's deltas can be integrated from.
const MAX_POSITION_M: f64 = 1e7;
const MAX_ANGLE_RAD: f64 = 1e4;

/// `|x| <= limit`; true for NaN and infinities, which `predict_unchecked` refuses as
/// non-finite with its own message.
fn within(x: f64, limit: f64) -> bool {
    !x.is_finite() || x.abs() <= limit
}

/// History `[B, H, 8]` and future commands `[B, P, 2]` a vehicle can produce: a
/// translation delta within ±[`MAX_STEP_M`], a rotation delta wrapped into [−π, π]
/// (docs/data.md, "Conventions"), commands within ±[`MAX_COMMAND`].
pub fn physical_inputs(history: &[f32], future: &[f32], h: usize, p: usize) -> Result<()> {
    let bad = |what: &str, i: usize, steps: usize, width: usize, x: f32, rule: &str| Error::Input {
        op: "predict",
        problem: format!(
            "{what} row {} step {} channel {} is {x}; {rule}",
            i / (steps * width),
            i / width % steps,
            i % width
        ),
    };
    let pi = std::f32::consts::PI * (1.0 + 1e-6);
    for (i, &x) in history.iter().enumerate() {
        let c = i % CHANNELS;
        let (limit, rule) = match c {
            0..=2 => (MAX_STEP_M, "a step's translation is within ±100 m"),
            3..=5 => (pi, "a step's rotation is wrapped into [−π, π]"),
            _ => (MAX_COMMAND, "a command is within ±100"),
        };
        if !within(x as f64, limit as f64) {
            return Err(bad("history", i, h, CHANNELS, x, rule));
        }
    }
    if let Some(i) = future.iter().position(|x| !within(*x as f64, MAX_COMMAND as f64)) {
        return Err(bad("future_cmds", i, p, CMD_DIM, future[i], "a command is within ±100"));
    }
    Ok(())
}

/// World poses `[B, P, 6]` reached from `pose` `[B, 6]` by `deltas` `[B, P, 6]` (docs/data.md, "Conventions").
pub fn rollout_batch(pose: &[f64], deltas: &[f32], p: usize) -> Result<Vec<f64>> {
    let b = pose.len() / 6;
    if pose.len() % 6 != 0 || deltas.len() != b * p * 6 {
        return Err(Error::Input {
            op: "rollout",
            problem: format!(
                "{} pose values and {} delta values; poses must be [B, 6] and deltas [B, {p}, 6]",
                pose.len(),
                deltas.len()
            ),
        });
    }
    for (i, &x) in pose.iter().enumerate() {
        let (limit, what) = if i % 6 < 3 {
            (MAX_POSITION_M, "positions within ±1e7 m")
        } else {
            (MAX_ANGLE_RAD, "angles within ±1e4 rad")
        };
        if !(x.is_finite() && x.abs() <= limit) {
            return Err(Error::Input {
                op: "rollout",
                problem: format!(
                    "pose row {} channel {} is {x}; a start pose is [x, y, z, roll, pitch, yaw] with \
                     {what}",
                    i / 6,
                    i % 6
                ),
            });
        }
    }
    let mut out = Vec::with_capacity(b * p * 6);
    for i in 0..b {
        let start: [f64; 6] = std::array::from_fn(|c| pose[i * 6 + c]);
        let ds: Vec<[f64; 6]> =
            (0..p).map(|k| std::array::from_fn(|c| deltas[(i * p + k) * 6 + c] as f64)).collect();
        for q in &rollout(&start, &ds)[1..] {
            out.extend_from_slice(q);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::rollout_batch;

    #[test]
    fn rollout_batch_integrates_each_row_and_rejects_mismatched_shapes() {
        // Two poses, 2 steps of 1 m forward each; the second car faces +y (yaw π/2).
        let pose = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2];
        let mut d = vec![0.0f32; 2 * 2 * 6];
        for k in 0..4 {
            d[k * 6] = 1.0;
        }
        let out = rollout_batch(&pose, &d, 2).unwrap();
        assert_eq!(out.len(), 2 * 2 * 6);
        assert!((out[6] - 2.0).abs() < 1e-9 && out[7].abs() < 1e-9, "first car: 2 m along x");
        let last = &out[18..24];
        assert!(
            (last[0] - 5.0).abs() < 1e-9 && (last[1] - 2.0).abs() < 1e-9,
            "second car: 2 m along y: {last:?}"
        );
        let e = rollout_batch(&pose[..6], &d, 2).unwrap_err().to_string();
        assert!(e.contains("[B, 2, 6]"), "{e}");
        assert!(rollout_batch(&pose[..5], &d[..12], 2).is_err());
    }
}
