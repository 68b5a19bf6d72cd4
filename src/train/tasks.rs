//! The two things we train: a kinodynamics model on windows (MSE of normalised deltas,
//! docs/method.md step 3) and the VICReg damage representation (docs/method.md step 2).
use super::data::{batches_per_epoch, epoch_stream, eval_batches, gather, grouped_eval_batches, Draw, Split};
use super::fit::Task;
use crate::autograd::{no_grad, Tensor};
use crate::data::window::{Batch, WindowSpec};
use crate::device::Device;
use crate::error::Result;
use crate::models::config::{RunConfig, TrainConfig};
use crate::models::vicreg::{TextHead, TrajectoryEncoder};
use crate::models::{Ctx, Model, ModelKind};
use crate::nn::{vicreg, Module, VicregWeights};
use std::collections::BTreeMap;

/// Validation and evaluation run in batches of this many windows.
const EVAL_BATCH: usize = 256;

pub struct KinoTask {
    pub kind: ModelKind,
    pub model: Model,
    pub cfg: RunConfig,
    pub train_cfg: TrainConfig,
    pub data: Split,
    pub spec: WindowSpec,
    /// Per training trial z_x rows (damage-conditioned models; health vectors for
    /// `zlik-health`), and per validation trial.
    pub z_train: Option<Vec<f32>>,
    pub z_val: Option<Vec<f32>>,
    pub z_dim: usize,
    pub val_batches: Vec<Batch>,
    pub device: Device,
    pub meta: BTreeMap<String, String>,
    /// Saved beside the weights: the embedded z_x rows and text head.
    pub extra: Vec<crate::train::fit::Extra>,
}

impl KinoTask {
    pub fn window_spec(cfg: &RunConfig, stride: usize) -> WindowSpec {
        WindowSpec { history: cfg.zlik.history, horizon: cfg.zlik.horizon, stride }
    }

    /// Model inputs of a batch on the device: history, future commands, targets, z.
    pub fn inputs(
        &self,
        b: &Batch,
        z_rows: Option<&[f32]>,
    ) -> Result<(Tensor, Tensor, Tensor, Option<Tensor>)> {
        let (h, p, n) = (self.spec.history, self.spec.horizon, b.size);
        let d = &self.device;
        let z = match z_rows {
            Some(rows) => Some(Tensor::from_vec(gather(rows, self.z_dim, &b.text), &[n, self.z_dim], d)?),
            None => None,
        };
        Ok((
            Tensor::from_vec(b.history.clone(), &[n, h, 8], d)?,
            Tensor::from_vec(b.future_cmds.clone(), &[n, p, 2], d)?,
            Tensor::from_vec(b.targets.clone(), &[n, p, 6], d)?,
            z,
        ))
    }

    fn draw(&self) -> Draw {
        let c = &self.train_cfg;
        // Paraphrases are other sentences for one trial: only a text-conditioned kind has them.
        let paraphrases = if self.kind.uses_damage() { c.paraphrases } else { 0 };
        Draw { batch: c.batch, seed: c.seed, paraphrases, group: 1 }
    }

    pub fn build_val(&mut self) {
        self.val_batches = eval_batches(
            &self.data.val,
            &self.spec,
            &self.data.norm,
            EVAL_BATCH,
            self.train_cfg.max_val_windows,
        );
    }
}

impl Task for KinoTask {
    fn tensors(&self) -> Vec<crate::nn::Named> {
        crate::nn::named_under(&[("model", &self.model)])
    }
    fn extra(&self) -> &[crate::train::fit::Extra] {
        &self.extra
    }
    fn batches_per_epoch(&self) -> usize {
        batches_per_epoch(&self.data, &self.spec, &self.draw())
    }
    fn epoch(&self, epoch: usize) -> Box<dyn Iterator<Item = Batch> + '_> {
        Box::new(epoch_stream(&self.data, self.spec, self.draw(), epoch))
    }
    fn loss(&self, b: &Batch, ctx: &Ctx) -> Result<Tensor> {
        let (h, u, y, z) = self.inputs(b, self.z_train.as_deref())?;
        self.model.forward(&h, &u, z.as_ref(), ctx)?.mse(&y)
    }
    fn validate(&self) -> Result<Option<f64>> {
        if self.val_batches.is_empty() {
            return Ok(None);
        }
        let ctx = Ctx::eval();
        let (mut sum, mut n) = (0.0f64, 0usize);
        no_grad(|| -> Result<()> {
            for b in &self.val_batches {
                let (h, u, y, z) = self.inputs(b, self.z_val.as_deref())?;
                let l = self.model.forward(&h, &u, z.as_ref(), &ctx)?.mse(&y)?.item()?;
                sum += l as f64 * b.size as f64;
                n += b.size;
            }
            Ok(())
        })?;
        Ok(Some(sum / n.max(1) as f64))
    }
    fn describe(&self) -> BTreeMap<String, String> {
        let mut m = self.meta.clone();
        m.insert("format".into(), "zlik-model-1".into());
        m.insert("kind".into(), self.kind.name().into());
        m.insert("config".into(), toml::to_string(&self.cfg).unwrap_or_default());
        m.insert("normalizer".into(), serde_json::to_string(&self.data.norm).unwrap_or_default());
        m.insert("window".into(), serde_json::to_string(&self.spec).unwrap_or_default());
        m
    }
}

pub struct VicregTask {
    pub text: TextHead,
    pub traj: TrajectoryEncoder,
    pub cfg: RunConfig,
    pub data: Split,
    pub spec: WindowSpec,
    /// Sentence embedding of each training / validation trial's description.
    pub e_train: Vec<f32>,
    pub e_val: Vec<f32>,
    pub e_dim: usize,
    pub val_batches: Vec<Batch>,
    pub device: Device,
    pub meta: BTreeMap<String, String>,
}

impl VicregTask {
    fn weights(&self) -> VicregWeights {
        let v = &self.cfg.vicreg;
        VicregWeights { invariance: v.invariance, variance: v.variance, covariance: v.covariance }
    }

    /// Windows of one trial per VICReg example (`[vicreg] pool`).
    fn group(&self) -> usize {
        self.cfg.vicreg.pool.max(1)
    }

    fn draw(&self) -> Draw {
        let p = &self.cfg.pretrain;
        Draw { batch: p.batch, seed: p.seed, paraphrases: p.paraphrases, group: self.group() }
    }

    /// With per-trial pooling, z_τ of an example is the mean of h_ζ over its `group`
    /// windows (all of one trial), paired with that trial's sentence once.
    fn loss_with(&self, b: &Batch, rows: &[f32], ctx: &Ctx) -> Result<Tensor> {
        let (d, g) = (&self.device, self.group());
        let n = b.size / g;
        let tau = Tensor::from_vec(b.history.clone(), &[b.size, self.spec.history, 8], d)?;
        let mut z_tau = self.traj.forward(&tau, ctx)?;
        if g > 1 {
            let w = z_tau.shape()[1];
            z_tau = z_tau.reshape(&[n, g, w])?.mean(1)?;
        }
        let text: Vec<u32> = b.text.iter().step_by(g).copied().collect();
        let e = Tensor::from_vec(gather(rows, self.e_dim, &text), &[n, self.e_dim], d)?;
        Ok(vicreg(&z_tau, &self.text.forward(&e, ctx.training)?, self.weights())?.total)
    }

    pub fn build_val(&mut self) {
        // Full batches only: VICReg's variance and covariance terms depend on batch size.
        let (b, g) = (self.cfg.pretrain.batch, self.group());
        let cap = self.cfg.pretrain.max_val_windows;
        self.val_batches = grouped_eval_batches(&self.data.val, &self.spec, &self.data.norm, (b, g), cap);
        self.val_batches.retain(|x| x.size == b * g);
    }
}

impl Task for VicregTask {
    fn tensors(&self) -> Vec<crate::nn::Named> {
        crate::nn::named_under(&[("text_head", &self.text), ("trajectory", &self.traj)])
    }
    fn batches_per_epoch(&self) -> usize {
        batches_per_epoch(&self.data, &self.spec, &self.draw())
    }
    fn epoch(&self, epoch: usize) -> Box<dyn Iterator<Item = Batch> + '_> {
        // A batch of 1 example has no variance: drop a short last batch.
        let g = self.group();
        Box::new(epoch_stream(&self.data, self.spec, self.draw(), epoch).filter(move |b| b.size > g))
    }
    fn loss(&self, b: &Batch, ctx: &Ctx) -> Result<Tensor> {
        self.loss_with(b, &self.e_train, ctx)
    }
    /// A validation batch holds only a handful of distinct sentences (windows of few
    /// trials), so its variance/covariance terms are not comparable to training's: log
    /// the loss, keep the final weights.
    fn select_on_validation(&self) -> bool {
        false
    }
    fn validate(&self) -> Result<Option<f64>> {
        if self.val_batches.is_empty() {
            return Ok(None);
        }
        let ctx = Ctx::eval();
        let mut sum = 0.0;
        no_grad(|| -> Result<()> {
            for b in &self.val_batches {
                sum += self.loss_with(b, &self.e_val, &ctx)?.item()? as f64;
            }
            Ok(())
        })?;
        Ok(Some(sum / self.val_batches.len() as f64))
    }
    fn describe(&self) -> BTreeMap<String, String> {
        let mut m = self.meta.clone();
        m.insert("format".into(), "zlik-vicreg-1".into());
        m.insert("config".into(), toml::to_string(&self.cfg).unwrap_or_default());
        m.insert("normalizer".into(), serde_json::to_string(&self.data.norm).unwrap_or_default());
        m.insert("window".into(), serde_json::to_string(&self.spec).unwrap_or_default());
        m.insert("text_dim".into(), self.e_dim.to_string());
        m.insert("text_params".into(), self.text.params().len().to_string());
        m.insert("text_buffers".into(), self.text.buffers().len().to_string());
        m
    }
}
