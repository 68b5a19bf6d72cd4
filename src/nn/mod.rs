//! Layers with parameters, losses and the optimizer, built on the autograd ops.
mod derived;
mod layers;
mod loss;
mod optim;

pub use derived::Derived;
pub use layers::{BatchNorm1d, LayerNorm, Linear, MultiHeadAttention};
pub use loss::{vicreg, VicregTerms, VicregWeights};

/// The individual VICReg terms of one branch.
pub mod loss_terms {
    pub use super::loss::{covariance_term as covariance, variance_term as variance};
}
pub use optim::AdamW;

use crate::autograd::Tensor;

/// Whether a named tensor is trained or only saved (BatchNorm running statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Param,
    Buffer,
    /// A count saved as int64 (BatchNorm's `num_batches_tracked`, so a PyTorch
    /// `load_state_dict(strict=True)` finds it); a 0-d host tensor, never trained.
    Counter,
}

/// Walks a module tree and names every tensor by its path, as PyTorch's `state_dict()`
/// keys do (`decoder.3.head.bias`): the one list that parameter order, checkpoint names
/// and the CLI's parameter breakdown all come from.
pub struct Visitor<'a> {
    prefix: String,
    f: &'a mut dyn FnMut(&str, &Tensor, Role),
}

impl<'a> Visitor<'a> {
    pub fn new(f: &'a mut dyn FnMut(&str, &Tensor, Role)) -> Self {
        Self { prefix: String::new(), f }
    }
    pub fn param(&mut self, name: &str, t: &Tensor) {
        let full = format!("{}{name}", self.prefix);
        (self.f)(&full, t, Role::Param);
    }
    pub fn buffer(&mut self, name: &str, t: &Tensor) {
        let full = format!("{}{name}", self.prefix);
        (self.f)(&full, t, Role::Buffer);
    }
    pub fn counter(&mut self, name: &str, t: &Tensor) {
        let full = format!("{}{name}", self.prefix);
        (self.f)(&full, t, Role::Counter);
    }
    /// `m`'s tensors under `name.`.
    pub fn module(&mut self, name: &str, m: &dyn Module) {
        let len = self.prefix.len();
        self.prefix.push_str(name);
        self.prefix.push('.');
        m.visit(self);
        self.prefix.truncate(len);
    }
    /// A list of modules as `name.0.`, `name.1.`, … (`nn.ModuleList`).
    pub fn list<'m, M: Module + 'm>(&mut self, name: &str, ms: impl IntoIterator<Item = &'m M>) {
        for (i, m) in ms.into_iter().enumerate() {
            self.module(&format!("{name}.{i}"), m);
        }
    }
}

/// A named tensor: its `state_dict` path, the tensor, whether it is trained.
pub type Named = (String, Tensor, Role);

/// The tensors of several modules, each under its own prefix (`model.`, `text_head.`).
pub fn named_under(parts: &[(&str, &dyn Module)]) -> Vec<Named> {
    let mut out = Vec::new();
    let mut push = |n: &str, t: &Tensor, r| out.push((n.to_string(), t.clone(), r));
    let mut v = Visitor::new(&mut push);
    for (prefix, m) in parts {
        v.module(prefix, *m);
    }
    out
}

/// Anything holding trainable tensors. Implementors list their tensors once, in
/// [`Module::visit`]; everything else is derived from it.
pub trait Module {
    fn visit(&self, v: &mut Visitor);

    /// Every tensor with its path and role, in visit order.
    fn named_tensors(&self) -> Vec<Named> {
        let mut out = Vec::new();
        let mut push = |n: &str, t: &Tensor, r| out.push((n.to_string(), t.clone(), r));
        self.visit(&mut Visitor::new(&mut push));
        out
    }

    fn named_params(&self) -> Vec<(String, Tensor)> {
        self.named_tensors().into_iter().filter(|x| x.2 == Role::Param).map(|(n, t, _)| (n, t)).collect()
    }

    fn params(&self) -> Vec<Tensor> {
        self.named_params().into_iter().map(|(_, t)| t).collect()
    }

    /// State that is not trained but must be saved (BatchNorm running statistics).
    fn buffers(&self) -> Vec<Tensor> {
        self.named_tensors().into_iter().filter(|x| x.2 == Role::Buffer).map(|(_, t, _)| t).collect()
    }

    fn num_params(&self) -> usize {
        self.params().iter().map(|p| p.numel()).sum()
    }

    /// Freeze (or unfreeze) every parameter.
    fn set_trainable(&self, on: bool) {
        for p in self.params() {
            p.set_requires_grad(on);
        }
    }
}
