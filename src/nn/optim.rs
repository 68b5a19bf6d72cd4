//! AdamW with global gradient-norm clipping, entirely on the device: the squared norm
//! of every gradient is accumulated into a small buffer, summed, and read by the AdamW
//! kernel, so a step costs no read-back (PyTorch's `clip_grad_norm_` syncs).
use crate::autograd::{no_grad, Tensor};
use crate::backend::{AdamWStep, AdamWTensors, Storage};
use crate::error::Result;

pub struct AdamW {
    /// The hyper-parameters of the next step; `h.t` counts the steps taken, `h.max_norm`
    /// is the global-norm clip (the paper: 1.0; `<= 0` disables it).
    pub h: AdamWStep,
    params: Vec<Tensor>,
    moments: Vec<(Tensor, Tensor)>,
    /// The last step's gradient-norm slots, held (never read) until the next step so
    /// their buffer is not reused while the recorded step may still be unsubmitted.
    _last_sumsq: Option<Tensor>,
}

impl AdamW {
    /// PyTorch defaults for betas/eps; lr and weight decay from the caller's config.
    pub fn new(params: Vec<Tensor>, lr: f32, weight_decay: f32) -> Result<Self> {
        let moments = params
            .iter()
            .map(|p| Ok((Tensor::zeros(p.shape(), p.device())?, Tensor::zeros(p.shape(), p.device())?)))
            .collect::<Result<_>>()?;
        let h = AdamWStep { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay, t: 0, max_norm: 0.0 };
        Ok(Self { h, params, moments, _last_sumsq: None })
    }

    /// One update of every parameter that has a gradient and is not frozen.
    pub fn step(&mut self) -> Result<()> {
        let Some(first) = self.params.first() else {
            return Ok(());
        };
        let dev = first.device().clone();
        self.h.t += 1;
        crate::autograd::bump_param_epoch();
        no_grad(|| {
            let live: Vec<(&Tensor, Tensor, &(Tensor, Tensor))> = self
                .params
                .iter()
                .zip(&self.moments)
                .filter(|(p, _)| p.requires_grad())
                .filter_map(|(p, mv)| Some((p, p.grad()?, mv)))
                .collect();
            let grads: Vec<&Storage> = live.iter().map(|(_, g, _)| g.data()).collect();
            let sumsq = Tensor::make(&dev, dev.0.sumsq(&grads)?, vec![1], None);
            let h = self.h;
            let ts: Vec<AdamWTensors> = live
                .iter()
                .map(|(p, g, (m, v))| AdamWTensors {
                    param: p.data(),
                    grad: g.data(),
                    m: m.data(),
                    v: v.data(),
                })
                .collect();
            dev.0.adamw(&ts, sumsq.data(), &h)?;
            self._last_sumsq = Some(sumsq);
            Ok(())
        })
    }

    pub fn zero_grad(&self) {
        for p in &self.params {
            p.zero_grad();
        }
    }

    /// First and second moments of every parameter, in `params()` order (checkpoints).
    pub fn moments(&self) -> Vec<Tensor> {
        self.moments.iter().flat_map(|(m, v)| [m.clone(), v.clone()]).collect()
    }

    pub fn params(&self) -> &[Tensor] {
        &self.params
    }
}
