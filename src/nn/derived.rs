//! Values derived from parameters for inference (a transposed weight, folded
//! projections), made once and remade when any parameter changed since (an optimizer
//! step, a checkpoint load: `autograd::param_epoch`).
use crate::autograd::{no_grad, param_epoch};
use crate::error::Result;
use std::sync::Mutex;

pub struct Derived<T>(Mutex<Option<(u64, T)>>);

impl<T> Default for Derived<T> {
    fn default() -> Self {
        Self(Mutex::new(None))
    }
}

impl<T: Clone> Derived<T> {
    /// The cached value, or `make()`'s (run without recording) when there is none yet or
    /// a parameter changed since it was made.
    pub fn get(&self, make: impl FnOnce() -> Result<T>) -> Result<T> {
        let epoch = param_epoch();
        let mut slot =
            self.0.lock().map_err(|_| crate::Error::Invalid("derived-weight cache lock poisoned".into()))?;
        if let Some((e, t)) = slot.as_ref() {
            if *e == epoch {
                return Ok(t.clone());
            }
        }
        let t = no_grad(make)?;
        *slot = Some((epoch, t.clone()));
        Ok(t)
    }
}
