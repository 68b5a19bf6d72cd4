//! Tensors and the reverse-mode engine. Every op that records builds a `Node` holding
//! its inputs and a backward closure written next to the forward (in `ops*.rs`);
//! `backward()` walks the recorded graph in reverse topological order (the tape) and
//! accumulates gradients into the leaves that require them.
use crate::backend::{Backend, Storage};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::shape::numel;
use std::cell::Cell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

pub(crate) type BackwardFn = Box<dyn Fn(&Tensor) -> Result<Vec<Option<Tensor>>> + Send + Sync>;
/// A backward that folds the gradient already accumulated for each input (`prev[i]`)
/// into the one it computes (a matmul adding it in its epilogue instead of a separate
/// add), returning the totals.
pub(crate) type AccumulatingBackwardFn =
    Box<dyn Fn(&Tensor, Vec<Option<Tensor>>) -> Result<Vec<Option<Tensor>>> + Send + Sync>;

pub(crate) struct Node {
    pub op: &'static str,
    pub inputs: Vec<Tensor>,
    pub backward: Backward,
}

pub(crate) enum Backward {
    Plain(BackwardFn),
    Accumulating(AccumulatingBackwardFn),
}

pub(crate) struct Inner {
    pub id: u64,
    pub shape: Vec<usize>,
    pub data: Storage,
    pub device: Device,
    pub node: Option<Node>,
    pub requires_grad: AtomicBool,
    pub grad: Mutex<Option<Tensor>>,
}

#[derive(Clone)]
pub struct Tensor(pub(crate) Arc<Inner>);

static NEXT_ID: AtomicU64 = AtomicU64::new(0);

/// Bumped whenever parameter values change in place (an optimizer step, `assign`), so a
/// cache derived from parameters (Linear's transposed weight) knows when it is stale.
static PARAM_EPOCH: AtomicU64 = AtomicU64::new(0);

pub fn param_epoch() -> u64 {
    PARAM_EPOCH.load(Ordering::Acquire)
}

pub(crate) fn bump_param_epoch() {
    PARAM_EPOCH.fetch_add(1, Ordering::AcqRel);
}

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Runs `f` without recording: evaluation, optimizer updates, backward closures.
pub fn no_grad<T>(f: impl FnOnce() -> T) -> T {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            GRAD_ENABLED.with(|g| g.set(self.0));
        }
    }
    let _restore = Restore(GRAD_ENABLED.with(|g| g.replace(false)));
    f()
}

pub fn grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

thread_local! {
    static NAN_CHECK: Cell<Option<bool>> = const { Cell::new(None) };
}

/// `ZLIK_CHECK_NAN=1` (or `with_nan_check`): read back every op's output and name the
/// first non-finite one. A debugging aid: it forces a sync per op.
fn check_nan() -> bool {
    static ENV: OnceLock<bool> = OnceLock::new();
    NAN_CHECK
        .with(|c| c.get())
        .unwrap_or_else(|| *ENV.get_or_init(|| std::env::var("ZLIK_CHECK_NAN").is_ok_and(|v| v == "1")))
}

/// Run `f` with the NaN/Inf check on for this thread, whatever `ZLIK_CHECK_NAN` says.
pub fn with_nan_check<T>(f: impl FnOnce() -> T) -> T {
    struct Restore(Option<bool>);
    impl Drop for Restore {
        fn drop(&mut self) {
            NAN_CHECK.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(NAN_CHECK.with(|c| c.replace(Some(true))));
    f()
}

impl Tensor {
    pub(crate) fn make(device: &Device, data: Storage, shape: Vec<usize>, node: Option<Node>) -> Tensor {
        let requires_grad = node.is_some();
        Tensor(Arc::new(Inner {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            shape,
            data,
            device: device.clone(),
            node,
            requires_grad: AtomicBool::new(requires_grad),
            grad: Mutex::new(None),
        }))
    }

    /// Wrap an op's output; records `backward` when grad mode is on and any input
    /// requires a gradient.
    pub(crate) fn from_op(
        op: &'static str,
        data: Storage,
        shape: Vec<usize>,
        inputs: &[&Tensor],
        backward: impl Fn(&Tensor) -> Result<Vec<Option<Tensor>>> + Send + Sync + 'static,
    ) -> Result<Tensor> {
        Self::record(op, data, shape, inputs, Backward::Plain(Box::new(backward)))
    }

    /// As `from_op`, with a backward that accumulates into the inputs' gradients.
    pub(crate) fn from_op_accumulating(
        op: &'static str,
        data: Storage,
        shape: Vec<usize>,
        inputs: &[&Tensor],
        backward: impl Fn(&Tensor, Vec<Option<Tensor>>) -> Result<Vec<Option<Tensor>>> + Send + Sync + 'static,
    ) -> Result<Tensor> {
        Self::record(op, data, shape, inputs, Backward::Accumulating(Box::new(backward)))
    }

    fn record(
        op: &'static str,
        data: Storage,
        shape: Vec<usize>,
        inputs: &[&Tensor],
        backward: Backward,
    ) -> Result<Tensor> {
        let device = inputs[0].device().clone();
        if check_nan() {
            let v = device.0.download(&data)?;
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(Error::NonFinite { op: op.to_string(), index, value });
            }
        }
        let record = grad_enabled() && inputs.iter().any(|t| t.requires_grad());
        let node =
            record.then(|| Node { op, inputs: inputs.iter().map(|t| (*t).clone()).collect(), backward });
        Ok(Tensor::make(&device, data, shape, node))
    }

    pub fn from_vec(data: Vec<f32>, shape: &[usize], device: &Device) -> Result<Tensor> {
        if data.len() != numel(shape) {
            return Err(Error::Invalid(format!(
                "from_vec: {} values do not fill shape {shape:?} ({} elements)",
                data.len(),
                numel(shape)
            )));
        }
        Ok(Tensor::make(device, device.0.upload(&data)?, shape.to_vec(), None))
    }

    pub fn full(shape: &[usize], value: f32, device: &Device) -> Result<Tensor> {
        Ok(Tensor::make(device, device.0.fill(numel(shape), value)?, shape.to_vec(), None))
    }

    pub fn zeros(shape: &[usize], device: &Device) -> Result<Tensor> {
        Self::full(shape, 0.0, device)
    }

    /// N(0, std²) from a seeded host generator (parameter initialisation).
    pub fn randn(
        shape: &[usize],
        std: f32,
        rng: &mut crate::rng::SplitMix64,
        device: &Device,
    ) -> Result<Tensor> {
        let v = (0..numel(shape)).map(|_| rng.normal() * std).collect();
        Self::from_vec(v, shape, device)
    }

    /// U(-bound, bound), PyTorch's Linear init with bound = 1/sqrt(fan_in).
    pub fn uniform(
        shape: &[usize],
        bound: f32,
        rng: &mut crate::rng::SplitMix64,
        device: &Device,
    ) -> Result<Tensor> {
        let v = (0..numel(shape)).map(|_| (rng.next_f32() * 2.0 - 1.0) * bound).collect();
        Self::from_vec(v, shape, device)
    }

    pub fn shape(&self) -> &[usize] {
        &self.0.shape
    }
    pub fn numel(&self) -> usize {
        numel(&self.0.shape)
    }
    pub fn device(&self) -> &Device {
        &self.0.device
    }
    pub(crate) fn data(&self) -> &Storage {
        &self.0.data
    }
    pub(crate) fn backend(&self) -> &dyn Backend {
        &*self.0.device.0
    }
    pub fn id(&self) -> u64 {
        self.0.id
    }
    pub fn requires_grad(&self) -> bool {
        self.0.requires_grad.load(Ordering::Relaxed)
    }
    /// Mark a leaf as trainable (or freeze it with `false`).
    pub fn set_requires_grad(&self, on: bool) -> &Self {
        self.0.requires_grad.store(on, Ordering::Relaxed);
        self
    }
    /// Copy to the host (a sync point on wgpu).
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.backend().download(self.data())
    }
    /// The single value of a 1-element tensor (a sync point on wgpu).
    pub fn item(&self) -> Result<f32> {
        if self.numel() != 1 {
            return Err(Error::Invalid(format!("item() on a tensor of shape {:?}", self.shape())));
        }
        Ok(self.to_vec()?[0])
    }
    pub fn to_device(&self, device: &Device) -> Result<Tensor> {
        Tensor::from_vec(self.to_vec()?, self.shape(), device)
    }
    /// Overwrite this tensor's values in place (loading a checkpoint into parameters
    /// that an optimizer already holds).
    pub fn assign(&self, values: &[f32]) -> Result<()> {
        if values.len() != self.numel() {
            return Err(Error::Invalid(format!(
                "assign: {} values for a tensor of shape {:?}",
                values.len(),
                self.shape()
            )));
        }
        bump_param_epoch();
        let src = self.backend().upload(values)?;
        let view = crate::shape::StridedView::contiguous(self.shape());
        self.backend().copy_into(&src, self.data(), &view)
    }
    /// A new leaf sharing this tensor's storage, cut from the graph.
    pub fn detach(&self) -> Tensor {
        Tensor::make(self.device(), self.data().clone(), self.shape().to_vec(), None)
    }
    /// The accumulated gradient of a leaf, if any.
    pub fn grad(&self) -> Option<Tensor> {
        self.0.grad.lock().ok().and_then(|g| g.clone())
    }
    pub fn zero_grad(&self) {
        if let Ok(mut g) = self.0.grad.lock() {
            *g = None;
        }
    }
    pub(crate) fn op_name(&self) -> &'static str {
        self.0.node.as_ref().map_or("leaf", |n| n.op)
    }

    /// Reverse-mode pass from a scalar: gradients of every leaf that requires one are
    /// *added* to its `.grad()` (so several calls accumulate, as in PyTorch).
    pub fn backward(&self) -> Result<()> {
        if self.numel() != 1 {
            return Err(Error::Invalid(format!(
                "backward() needs a scalar, got shape {:?} from `{}`",
                self.shape(),
                self.op_name()
            )));
        }
        let order = self.topo_order();
        let mut grads: HashMap<u64, Tensor> = HashMap::new();
        grads.insert(self.id(), Tensor::full(self.shape(), 1.0, self.device())?);
        no_grad(|| -> Result<()> {
            for t in order.iter().rev() {
                let Some(g) = grads.remove(&t.id()) else {
                    continue;
                };
                match &t.0.node {
                    Some(node) => {
                        let ids: Vec<u64> = node.inputs.iter().map(|i| i.id()).collect();
                        let distinct = ids.iter().enumerate().all(|(i, id)| !ids[..i].contains(id));
                        let (gs, accumulated) = match &node.backward {
                            // An input passed twice gets two contributions: add them plainly.
                            Backward::Accumulating(f) if distinct => {
                                // Totals come back for the inputs it returns; the others keep theirs.
                                let prev = ids.iter().map(|id| grads.get(id).cloned()).collect();
                                (f(&g, prev)?, true)
                            }
                            Backward::Accumulating(f) => (f(&g, vec![None; ids.len()])?, false),
                            Backward::Plain(f) => (f(&g)?, false),
                        };
                        for (inp, gi) in node.inputs.iter().zip(gs) {
                            let Some(gi) = gi else { continue };
                            if !inp.requires_grad() {
                                continue;
                            }
                            if gi.shape() != inp.shape() {
                                return Err(Error::Shape {
                                    op: node.op,
                                    lhs: gi.shape().to_vec(),
                                    rhs: inp.shape().to_vec(),
                                    why: "backward produced a gradient of the wrong shape".into(),
                                });
                            }
                            let acc = match grads.remove(&inp.id()) {
                                Some(prev) if !accumulated => prev.add(&gi)?,
                                _ => gi,
                            };
                            grads.insert(inp.id(), acc);
                        }
                    }
                    None => t.accumulate_grad(g)?,
                }
            }
            Ok(())
        })
    }

    fn accumulate_grad(&self, g: Tensor) -> Result<()> {
        let mut slot = self.0.grad.lock().map_err(|_| Error::Invalid("grad lock poisoned".into()))?;
        *slot = Some(match slot.take() {
            Some(prev) => prev.add(&g)?,
            None => g,
        });
        Ok(())
    }

    /// Depth-first post-order over nodes that need gradients (iterative: graphs of
    /// deep models overflow a recursive walk).
    fn topo_order(&self) -> Vec<Tensor> {
        let mut order = Vec::new();
        let mut seen = std::collections::HashSet::new();
        let mut stack: Vec<(Tensor, bool)> = vec![(self.clone(), false)];
        while let Some((t, expanded)) = stack.pop() {
            if expanded {
                order.push(t);
                continue;
            }
            if !seen.insert(t.id()) {
                continue;
            }
            stack.push((t.clone(), true));
            if let Some(node) = &t.0.node {
                for inp in &node.inputs {
                    if inp.requires_grad() && !seen.contains(&inp.id()) {
                        stack.push((inp.clone(), false));
                    }
                }
            }
        }
        order
    }
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor({:?}, op={}, {})", self.shape(), self.op_name(), self.device().name())
    }
}

/// Check two tensors share a device, naming the op.
pub(crate) fn same_device(op: &'static str, a: &Tensor, b: &Tensor) -> Result<()> {
    if a.device().same(b.device()) {
        Ok(())
    } else {
        Err(Error::DeviceMismatch { op, a: a.device().name(), b: b.device().name() })
    }
}
