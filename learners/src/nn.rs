//! The one module that touches candle: tanh MLPs, their forward and backward, with parameters,
//! gradients and optimizer state exchanged with the rest of the crate as plain `Vec<f32>` so
//! that gradient monitoring, optimizers and checkpoints stay simple and exact. Training runs on
//! plain numbers (below); the networks still hold their parameters as candle tensors too
//! (written only when something reads them), and the tensor versions of the forward and the
//! losses are the tests' reference.
//!
//! Threads: candle's CPU kernels read `RAYON_NUM_THREADS` on every matrix product and, without
//! it, ask the OS for the core count each time, which is slow. This library does not touch the
//! environment (setting it while other threads may read it is unsound); a program sets
//! `RAYON_NUM_THREADS=1` itself at start, before it starts any thread — the `rmc` binary does,
//! and `.cargo/config.toml` does for the tests and benches. Batches are small and the
//! environments are what runs in parallel, so one thread per product is the fast choice;
//! results do not depend on it.
//!
//! Acting (`policy_forward`), the actor-critic update (`losses`, in `plain`) and the ICM's
//! errors, losses and gradients (`icm_errors` and `losses` with an ICM, in `icm`) run without
//! tensors: on batches of a few rows candle's fixed cost per op is most of the work, so they
//! call candle's own matrix kernel directly and do candle's element-wise operations in
//! candle's order, the backward as candle's backprop does it. Their numbers are the tensor
//! version's to the bit (tested here against it). Their `tanh` is `tanh`'s port of fdlibm's
//! `tanhf`, the bits of glibc's (checked on all 2³² inputs), eight lanes at a time, so that
//! acting and updating use the same `tanh` whatever the platform's libm.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use candle_core::{DType, Device, Tensor, Var};
use rand_core::RngCore;
use serde::{Deserialize, Serialize};

use crate::LearnError;

mod icm;
mod plain;
mod tanh;

pub use plain::{RowActs, ShapeError, Shaped};
pub use tanh::{tanh, tanh_slice};

pub type Result<T> = std::result::Result<T, LearnError>;

fn device() -> Device {
    Device::Cpu
}

#[cfg(test)]
/// A batch as a `[rows, cols]` tensor.
pub(crate) fn matrix(data: &[f32], rows: usize, cols: usize) -> Result<Tensor> {
    Ok(Tensor::from_slice(data, (rows, cols), &device())?)
}

#[cfg(test)]
/// A `[rows]` tensor.
pub(crate) fn vector(data: &[f32]) -> Result<Tensor> {
    Ok(Tensor::from_slice(data, data.len(), &device())?)
}

#[cfg(test)]
/// A `[rows, 1]` tensor of indices.
pub(crate) fn indices(data: &[u32]) -> Result<Tensor> {
    Ok(Tensor::from_slice(data, (data.len(), 1), &device())?)
}

pub(crate) fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    // A contiguous f32 tensor (every parameter and gradient) is copied out directly, without
    // the three tensor ops of the general path.
    {
        let (storage, layout) = t.storage_and_layout();
        if let (candle_core::Storage::Cpu(candle_core::CpuStorage::F32(v)), Some((a, b))) =
            (&*storage, layout.contiguous_offsets())
        {
            return Ok(v[a..b].to_vec());
        }
    }
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
}

#[cfg(test)]
pub(crate) fn scalar(t: &Tensor) -> Result<f32> {
    Ok(t.to_dtype(DType::F32)?.to_scalar::<f32>()?)
}

#[cfg(test)]
/// Row-wise log-softmax.
pub(crate) fn log_softmax(t: &Tensor) -> Result<Tensor> {
    Ok(candle_nn::ops::log_softmax(t, candle_core::D::Minus1)?)
}

/// A fully connected tanh network; the last layer is linear.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<(Var, Var)>,
    /// Which values the parameters hold: a number no other network and no other values of
    /// this one have had (see [`RowActs`]).
    generation: AtomicU64,
    /// The parameters as plain numbers, for the tensor-free path: made from the tensors once
    /// per generation, or given by an update, in which case the tensors are written only
    /// when something reads them.
    numbers: Mutex<Numbers>,
}

#[derive(Debug, Default)]
struct Numbers {
    layers: Option<Arc<Vec<plain::Layer>>>,
    /// The tensors hold older values than `layers`.
    tensors_behind: bool,
}

/// A new network generation: a number never given before in this process.
fn next_generation() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// The plain numbers of an `Mlp`: per layer `(weights [out × in] row-major, bias [out], in, out)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpParams {
    pub layers: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
}

impl Mlp {
    /// Sizes `[in, hidden…, out]`; weights uniform in ±1/sqrt(in) (PyTorch's `Linear` default),
    /// the last layer scaled by `last_scale`, biases zero.
    pub fn new(sizes: &[usize], last_scale: f32, rng: &mut impl RngCore) -> Result<Mlp> {
        let mut params = MlpParams { layers: Vec::new() };
        for (i, w) in sizes.windows(2).enumerate() {
            let (n_in, n_out) = (w[0], w[1]);
            let bound = 1.0 / (n_in.max(1) as f32).sqrt();
            let scale = if i + 2 == sizes.len() { last_scale } else { 1.0 };
            let weights = (0..n_in * n_out)
                .map(|_| {
                    let u = rmc_engine::rng::unit_f64(rng) as f32;
                    (2.0 * u - 1.0) * bound * scale
                })
                .collect();
            params.layers.push((weights, vec![0.0; n_out], n_in, n_out));
        }
        Mlp::from_params(&params)
    }

    pub fn from_params(p: &MlpParams) -> Result<Mlp> {
        let mut layers = Vec::new();
        for (w, b, n_in, n_out) in &p.layers {
            if w.len() != n_in * n_out || b.len() != *n_out {
                return Err(LearnError::Checkpoint("a layer's size does not match its shape".into()));
            }
            layers.push((
                Var::from_tensor(&Tensor::from_slice(w, (*n_out, *n_in), &device())?)?,
                Var::from_tensor(&Tensor::from_slice(b, *n_out, &device())?)?,
            ));
        }
        Ok(Mlp {
            layers,
            generation: AtomicU64::new(next_generation()),
            numbers: Mutex::new(Numbers::default()),
        })
    }

    pub fn params(&self) -> Result<MlpParams> {
        let numbers = self.numbers()?;
        let layers = numbers
            .iter()
            .map(|(w, b, n_in, n_out)| Ok((plain::f32s(&w.rows)?.to_vec(), b.clone(), *n_in, *n_out)))
            .collect::<Result<_>>()?;
        Ok(MlpParams { layers })
    }

    /// The parameters as plain numbers, per layer `(weights, bias, in, out)`.
    fn numbers(&self) -> Result<Arc<Vec<plain::Layer>>> {
        let mut n = self.numbers.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(l) = &n.layers {
            return Ok(Arc::clone(l));
        }
        let layers = Arc::new(plain::layers(&self.layers)?);
        n.layers = Some(Arc::clone(&layers));
        Ok(layers)
    }

    /// The tensors, brought up to the current values first if an update left them behind.
    fn tensors(&self) -> Result<&[(Var, Var)]> {
        let mut n = self.numbers.lock().unwrap_or_else(PoisonError::into_inner);
        if n.tensors_behind {
            if let Some(layers) = &n.layers {
                for ((w, b), (wn, bn, _, _)) in self.layers.iter().zip(layers.iter()) {
                    w.set(&Tensor::from_slice(plain::f32s(&wn.rows)?, w.as_tensor().shape(), &device())?)?;
                    b.set(&Tensor::from_slice(bn, b.as_tensor().shape(), &device())?)?;
                }
            }
            n.tensors_behind = false;
        }
        Ok(&self.layers)
    }

    #[cfg(test)]
    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let n = self.layers.len();
        for (i, (w, b)) in self.tensors()?.iter().enumerate() {
            h = h.matmul(&w.as_tensor().t()?)?.broadcast_add(b.as_tensor())?;
            if i + 1 < n {
                h = h.tanh()?;
            }
        }
        Ok(h)
    }

    /// The generation of the parameters' values: it changes with every [`Group::set`].
    pub(crate) fn generation(&self) -> u64 {
        self.generation.load(Ordering::Relaxed)
    }

    pub fn input_size(&self) -> usize {
        self.layers.first().map_or(0, |(w, _)| w.as_tensor().dims()[1])
    }

    pub fn output_size(&self) -> usize {
        self.layers.last().map_or(0, |(w, _)| w.as_tensor().dims()[0])
    }

    fn vars(&self) -> Result<impl Iterator<Item = (&Var, bool)>> {
        Ok(self.tensors()?.iter().flat_map(|(w, b)| [(w, true), (b, false)]))
    }
}

/// Several networks updated by one optimizer: their tensors in a fixed order.
#[derive(Debug)]
pub struct Group<'a> {
    pub nets: Vec<&'a Mlp>,
}

/// One tensor's numbers, and whether it is a weight matrix (gradient monitoring masks those).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Slot {
    pub data: Vec<f32>,
    pub is_weight: bool,
}

impl Group<'_> {
    /// Current values of every tensor.
    pub fn values(&self) -> Result<Vec<Slot>> {
        let mut out = Vec::new();
        for net in &self.nets {
            for (w, b, _, _) in net.numbers()?.iter() {
                out.push(Slot { data: plain::f32s(&w.rows)?.to_vec(), is_weight: true });
                out.push(Slot { data: b.clone(), is_weight: false });
            }
        }
        Ok(out)
    }

    /// The gradient of every tensor (zero where the loss does not depend on it).
    #[cfg(test)]
    pub(crate) fn grads(&self, store: &candle_core::backprop::GradStore) -> Result<Vec<Slot>> {
        let mut out = Vec::new();
        for net in &self.nets {
            for (v, is_weight) in net.vars()? {
                let data = match store.get(v.as_tensor()) {
                    Some(g) => to_vec(g)?,
                    None => vec![0.0; v.as_tensor().elem_count()],
                };
                out.push(Slot { data, is_weight });
            }
        }
        Ok(out)
    }

    /// Writes new values into every tensor.
    pub fn set(&self, values: &[Slot]) -> Result<()> {
        let mut it = values.iter();
        for net in &self.nets {
            // Before the first write, so that a write that fails half-way leaves no plain
            // numbers or kept rows of the values before it.
            *net.numbers.lock().unwrap_or_else(PoisonError::into_inner) = Numbers::default();
            net.generation.store(next_generation(), Ordering::Relaxed);
            for (v, _) in net.vars()? {
                let s = it.next().ok_or_else(|| LearnError::Checkpoint("too few tensors".into()))?;
                let t = Tensor::from_slice(&s.data, v.as_tensor().shape(), &device())?;
                v.set(&t)?;
            }
        }
        Ok(())
    }

    /// [`Group::set`] taking the values: they become the networks' plain numbers as they are,
    /// and the tensors are written only when something reads them (the tensor versions the
    /// tests compare with; training reads only the plain numbers).
    pub(crate) fn set_owned(&self, values: Vec<Slot>) -> Result<()> {
        let mut it = values.into_iter();
        let mut next = || it.next().ok_or_else(|| LearnError::Checkpoint("too few tensors".into()));
        for net in &self.nets {
            let mut layers = Vec::with_capacity(net.layers.len());
            for (w, b) in &net.layers {
                let (n_out, n_in) = w.as_tensor().dims2()?;
                let (ws, bs) = (next()?, next()?);
                if ws.data.len() != n_out * n_in || bs.data.len() != b.as_tensor().elem_count() {
                    return Err(LearnError::Checkpoint("a tensor's size does not match its shape".into()));
                }
                layers.push((plain::Weights::new(ws.data, n_in, n_out), bs.data, n_in, n_out));
            }
            *net.numbers.lock().unwrap_or_else(PoisonError::into_inner) =
                Numbers { layers: Some(Arc::new(layers)), tensors_behind: true };
            net.generation.store(next_generation(), Ordering::Relaxed);
        }
        Ok(())
    }
}

/// Optimizer choice, as configured.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OptimizerSpec {
    /// `sq = alpha·sq + (1 − alpha)·g²; p −= lr·g / (sqrt(sq) + eps)` (PyTorch's RMSprop).
    RmsProp { alpha: f32, eps: f32 },
    /// Adam without weight decay.
    Adam { beta1: f32, beta2: f32, eps: f32 },
}

/// Optimizer state: plain numbers, checkpointed as they are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Optimizer {
    pub spec: OptimizerSpec,
    pub lr: f32,
    pub t: u64,
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Optimizer {
    pub fn new(spec: OptimizerSpec, lr: f32) -> Optimizer {
        Optimizer { spec, lr, t: 0, m: Vec::new(), v: Vec::new() }
    }

    /// One step: `params -= update(grads)`.
    pub fn step(&mut self, params: &mut [Slot], grads: &[Slot]) {
        if self.v.len() != params.len() {
            self.m = params.iter().map(|p| vec![0.0; p.data.len()]).collect();
            self.v = self.m.clone();
        }
        self.t += 1;
        match self.spec {
            OptimizerSpec::RmsProp { alpha, eps } => {
                for ((p, g), sq) in params.iter_mut().zip(grads).zip(&mut self.v) {
                    for ((x, &gi), s) in p.data.iter_mut().zip(&g.data).zip(sq.iter_mut()) {
                        *s = alpha * *s + (1.0 - alpha) * gi * gi;
                        *x -= self.lr * gi / (s.sqrt() + eps);
                    }
                }
            }
            OptimizerSpec::Adam { beta1, beta2, eps } => {
                let bc1 = 1.0 - beta1.powi(self.t.min(i32::MAX as u64) as i32);
                let bc2 = 1.0 - beta2.powi(self.t.min(i32::MAX as u64) as i32);
                for (((p, g), m), v) in params.iter_mut().zip(grads).zip(&mut self.m).zip(&mut self.v) {
                    for (((x, &gi), mi), vi) in
                        p.data.iter_mut().zip(&g.data).zip(m.iter_mut()).zip(v.iter_mut())
                    {
                        *mi = beta1 * *mi + (1.0 - beta1) * gi;
                        *vi = beta2 * *vi + (1.0 - beta2) * gi * gi;
                        *x -= self.lr * (*mi / bc1) / ((*vi / bc2).sqrt() + eps);
                    }
                }
            }
        }
    }
}

/// Scales `grads` so their global L2 norm is at most `max_norm`; returns the norm before.
pub fn clip_grad_norm(grads: &mut [Slot], max_norm: f32) -> f32 {
    let norm =
        grads.iter().flat_map(|g| &g.data).map(|&x| f64::from(x) * f64::from(x)).sum::<f64>().sqrt() as f32;
    if max_norm > 0.0 && norm > max_norm {
        let k = max_norm / (norm + 1e-6);
        for g in grads.iter_mut() {
            for x in &mut g.data {
                *x *= k;
            }
        }
    }
    norm
}

/// The intrinsic curiosity module's three networks.
#[derive(Debug)]
pub struct IcmNets {
    /// φ: observation → features.
    pub encoder: Mlp,
    /// g: [φ(s), φ(s')] → action logits.
    pub inverse: Mlp,
    /// f: [φ(s), one-hot(a)] → φ̂(s').
    pub forward: Mlp,
}

/// A training batch of one agent, row-major.
#[derive(Debug)]
pub struct Batch<'a> {
    pub n: usize,
    pub obs_dim: usize,
    pub n_actions: usize,
    pub obs: &'a [f32],
    pub next_obs: &'a [f32],
    pub actions: &'a [u32],
    /// 0 for valid actions, a large negative number for masked ones (`n × n_actions`).
    pub mask_add: &'a [f32],
    pub advantages: &'a [f32],
    pub returns: &'a [f32],
}

impl Batch<'_> {
    /// Whether every slice holds its `n` rows (`next_obs` only `with_next`, the advantages and
    /// returns only `with_returns`: the ICM's errors are computed before them) and every action
    /// is one of the `n_actions`: the losses index them by row without further checks.
    pub(crate) fn check(&self, with_next: bool, with_returns: bool) -> Result<()> {
        let (n, d, na) = (self.n, self.obs_dim, self.n_actions);
        let holds = |len: usize, per_row: usize| n.checked_mul(per_row).is_some_and(|need| len >= need);
        let rows_ok = holds(self.obs.len(), d)
            && (!with_next || holds(self.next_obs.len(), d))
            && holds(self.actions.len(), 1)
            && holds(self.mask_add.len(), na)
            && (!with_returns || (holds(self.advantages.len(), 1) && holds(self.returns.len(), 1)));
        if !rows_ok {
            return Err(candle_core::Error::Msg(format!(
                "a batch of {n} rows holds {} observation, {} next observation, {} action, {} mask, {} \
                 advantage and {} return numbers, not {n}·{d}, {n}·{d}, {n}, {n}·{na}, {n} and {n}",
                self.obs.len(),
                self.next_obs.len(),
                self.actions.len(),
                self.mask_add.len(),
                self.advantages.len(),
                self.returns.len()
            ))
            .into());
        }
        if let Some(a) = self.actions[..n].iter().find(|&&a| a as usize >= na) {
            return Err(candle_core::Error::Msg(format!("action {a} of a batch with {na} actions")).into());
        }
        Ok(())
    }
}

/// Loss weights.
#[derive(Clone, Copy, Debug)]
pub struct LossCoefs {
    pub ent_coef: f32,
    pub vf_coef: f32,
    /// Weight of the policy loss against the ICM loss (the paper's λ).
    pub lambda: f32,
    /// Forward against inverse loss (the paper's β).
    pub beta: f32,
}

/// Losses and gradients of one update.
#[derive(Debug)]
pub struct LossOut {
    pub policy: f32,
    pub value: f32,
    pub entropy: f32,
    pub inverse: f32,
    pub forward: f32,
    pub ac_grads: Vec<Slot>,
    pub icm_grads: Option<Vec<Slot>>,
}

/// Masked log-probabilities and values for `n` observations.
pub fn policy_forward(
    actor: &Mlp,
    critic: &Mlp,
    obs: &[f32],
    n: usize,
    mask_add: &[f32],
) -> Result<(Vec<f32>, Vec<f32>)> {
    let mut logp = plain::forward_rows(actor, obs, n)?;
    masked_log_softmax(&mut logp, mask_add, actor.output_size());
    let v = plain::forward_rows(critic, obs, n)?;
    Ok((logp, v))
}

/// [`policy_forward`]'s log-probabilities (to the bit) from an actor whose sizes are checked:
/// nothing can fail. `obs` holds `n` rows of `actor.inputs()` numbers.
pub fn policy_logp(actor: &Shaped, obs: &[f32], n: usize, mask_add: &[f32]) -> Vec<f32> {
    let mut logp = actor.forward(obs, n);
    masked_log_softmax(&mut logp, mask_add, actor.outputs());
    logp
}

/// `logits + mask_add`, then the row-wise log-softmax, in place.
fn masked_log_softmax(logits: &mut [f32], mask_add: &[f32], cols: usize) {
    for (l, &m) in logits.iter_mut().zip(mask_add) {
        *l += m;
    }
    plain::log_softmax_rows(logits, cols);
}

/// [`policy_forward`], keeping each row's layer outputs for the update's forward pass.
pub fn policy_forward_kept(
    actor: &Mlp,
    critic: &Mlp,
    obs: &[f32],
    n: usize,
    mask_add: &[f32],
) -> Result<(Vec<f32>, Vec<f32>, Vec<RowActs>)> {
    let (mut logp, a) = plain::forward_rows_kept(actor, obs, n)?;
    masked_log_softmax(&mut logp, mask_add, actor.output_size());
    let (v, c) = plain::forward_rows_kept(critic, obs, n)?;
    Ok((logp, v, RowActs::rows(plain::Acts::new(a, c), n)))
}

/// The forward model's squared prediction error `‖φ̂(s') − φ(s')‖²` per sample.
pub fn icm_errors(icm: &IcmNets, b: &Batch) -> Result<Vec<f32>> {
    icm::errors(icm, b)
}

/// [`icm_errors`] on candle tensors: the reference of the tensor-free version.
#[cfg(test)]
fn icm_errors_tensors(icm: &IcmNets, b: &Batch) -> Result<Vec<f32>> {
    let (phi, phi_next) = icm_features(icm, b)?;
    let pred = icm.forward.forward(&Tensor::cat(&[&phi, &one_hot(b)?], 1)?)?;
    to_vec(&pred.sub(&phi_next)?.sqr()?.sum(1)?)
}

#[cfg(test)]
fn icm_features(icm: &IcmNets, b: &Batch) -> Result<(Tensor, Tensor)> {
    let phi = icm.encoder.forward(&matrix(b.obs, b.n, b.obs_dim)?)?;
    let phi_next = icm.encoder.forward(&matrix(b.next_obs, b.n, b.obs_dim)?)?;
    Ok((phi, phi_next))
}

#[cfg(test)]
fn one_hot(b: &Batch) -> Result<Tensor> {
    let mut oh = vec![0.0f32; b.n * b.n_actions];
    for (i, &a) in b.actions.iter().enumerate() {
        oh[i * b.n_actions + a as usize] = 1.0;
    }
    matrix(&oh, b.n, b.n_actions)
}

/// Runs the joint loss `λ·L_AC + (1 − β)·L_I + β·L_F` forward and backward.
pub fn losses(actor: &Mlp, critic: &Mlp, icm: Option<&IcmNets>, b: &Batch, c: LossCoefs) -> Result<LossOut> {
    losses_kept(actor, critic, icm, b, c, &[])
}

/// [`losses`], with the acting forward's layer outputs for the batch's rows where it kept them
/// (`kept[i]` for row `i`; an empty slice for none): the same numbers, without computing those
/// rows again. A `kept` of another length than the batch's is an error.
pub fn losses_kept(
    actor: &Mlp,
    critic: &Mlp,
    icm: Option<&IcmNets>,
    b: &Batch,
    c: LossCoefs,
    kept: &[Option<&RowActs>],
) -> Result<LossOut> {
    if b.n == 0 {
        return Err(candle_core::Error::Msg("an update needs at least one transition".into()).into());
    }
    if !kept.is_empty() && kept.len() != b.n {
        let msg = format!("{} kept rows for a batch of {} (none or one per row)", kept.len(), b.n);
        return Err(candle_core::Error::Msg(msg).into());
    }
    b.check(icm.is_some(), true)?;
    let sizes = (actor.input_size(), actor.output_size(), critic.input_size(), critic.output_size());
    if sizes != (b.obs_dim, b.n_actions, b.obs_dim, 1) {
        let msg = format!(
            "networks of sizes {sizes:?} (actor in, out, critic in, out) for a batch of {} observation \
             numbers and {} actions",
            b.obs_dim, b.n_actions
        );
        return Err(candle_core::Error::Msg(msg).into());
    }
    let Some(icm) = icm else {
        let (policy, value, entropy, ac_grads) = plain::ac_losses(actor, critic, b, c, kept, 1.0)?;
        return Ok(LossOut { policy, value, entropy, inverse: 0.0, forward: 0.0, ac_grads, icm_grads: None });
    };
    // The actor-critic loss's gradient under `λ·L_AC + L_ICM`: the sum's 1 through `λ·`.
    let seed = 0.0 + (1.0 * c.lambda + 0.0);
    // At λ = 0 that seed makes every actor-critic gradient 0, as candle's graph gives them.
    let (policy, value, entropy, ac_grads) = plain::ac_losses(actor, critic, b, c, kept, seed)?;
    let (inverse, forward, icm_grads) = icm::losses(icm, b, c.beta)?;
    Ok(LossOut { policy, value, entropy, inverse, forward, ac_grads, icm_grads: Some(icm_grads) })
}

/// `losses` on candle tensors and candle's backprop: the reference that the tensor-free path is
/// tested against.
#[cfg(test)]
fn losses_tensors(
    actor: &Mlp,
    critic: &Mlp,
    icm: Option<&IcmNets>,
    b: &Batch,
    c: LossCoefs,
) -> Result<LossOut> {
    let n = b.n;
    let x = matrix(b.obs, n, b.obs_dim)?;
    let logits = actor.forward(&x)?.add(&matrix(b.mask_add, n, b.n_actions)?)?;
    let logp_all = log_softmax(&logits)?;
    let acts = indices(b.actions)?;
    let logp = logp_all.gather(&acts, 1)?.squeeze(1)?;
    let adv = vector(b.advantages)?;
    let policy = logp.mul(&adv)?.mean_all()?.neg()?;
    let entropy = logp_all.exp()?.mul(&logp_all)?.sum(1)?.mean_all()?.neg()?;
    let value = critic.forward(&x)?.squeeze(1)?;
    let value_loss = value.sub(&vector(b.returns)?)?.sqr()?.mean_all()?;
    let ac = policy
        .sub(&entropy.affine(f64::from(c.ent_coef), 0.0)?)?
        .add(&value_loss.affine(f64::from(c.vf_coef), 0.0)?)?;
    let (total, inv, fwd) = match icm {
        Some(icm) => {
            let (phi, phi_next) = icm_features(icm, b)?;
            let inv_logits = icm.inverse.forward(&Tensor::cat(&[&phi, &phi_next], 1)?)?;
            let inv_logits = inv_logits.add(&matrix(b.mask_add, n, b.n_actions)?)?;
            let inv = log_softmax(&inv_logits)?.gather(&acts, 1)?.mean_all()?.neg()?;
            let pred = icm.forward.forward(&Tensor::cat(&[&phi, &one_hot(b)?], 1)?)?;
            let fwd = pred.sub(&phi_next.detach())?.sqr()?.sum(1)?.mean_all()?.affine(0.5, 0.0)?;
            let icm_loss =
                inv.affine(f64::from(1.0 - c.beta), 0.0)?.add(&fwd.affine(f64::from(c.beta), 0.0)?)?;
            (ac.affine(f64::from(c.lambda), 0.0)?.add(&icm_loss)?, Some(inv), Some(fwd))
        }
        None => (ac, None, None),
    };
    let store = total.backward()?;
    let ac_grads = Group { nets: vec![actor, critic] }.grads(&store)?;
    let icm_grads = match icm {
        Some(i) => Some(Group { nets: vec![&i.encoder, &i.inverse, &i.forward] }.grads(&store)?),
        None => None,
    };
    Ok(LossOut {
        policy: scalar(&policy)?,
        value: scalar(&value_loss)?,
        entropy: scalar(&entropy)?,
        inverse: inv.map(|t| scalar(&t)).transpose()?.unwrap_or(0.0),
        forward: fwd.map(|t| scalar(&t)).transpose()?.unwrap_or(0.0),
        ac_grads,
        icm_grads,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(w: &[f32], n_in: usize, n_out: usize) -> Mlp {
        Mlp::from_params(&MlpParams { layers: vec![(w.to_vec(), vec![0.0; n_out], n_in, n_out)] }).unwrap()
    }

    #[test]
    fn icm_loss_and_reward_by_hand() {
        // One linear layer each. φ = identity, so φ(s) = [1, 0], φ(s') = [0, 1].
        // Forward model f([φ, onehot(a=0)]) with rows [1,0,0,0] and [0,0,1,0]: φ̂ = [1, 1].
        // ‖φ̂ − φ(s')‖² = 1 + 0 = 1 → L_F = 0.5, r_i = η/2 · 1.
        // Inverse model all zeros: logits [0, 0] → L_I = ln 2.
        let icm = IcmNets {
            encoder: layer(&[1.0, 0.0, 0.0, 1.0], 2, 2),
            inverse: layer(&[0.0; 8], 4, 2),
            forward: layer(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0], 4, 2),
        };
        let b = Batch {
            n: 1,
            obs_dim: 2,
            n_actions: 2,
            obs: &[1.0, 0.0],
            next_obs: &[0.0, 1.0],
            actions: &[0],
            mask_add: &[0.0, 0.0],
            advantages: &[0.0],
            returns: &[0.0],
        };
        assert_eq!(icm_errors(&icm, &b).unwrap(), vec![1.0]);
        let actor = layer(&[0.0; 4], 2, 2);
        let critic = layer(&[0.0; 2], 2, 1);
        let c = LossCoefs { ent_coef: 0.0, vf_coef: 0.5, lambda: 0.1, beta: 0.2 };
        let out = losses(&actor, &critic, Some(&icm), &b, c).unwrap();
        assert!((out.forward - 0.5).abs() < 1e-6, "{}", out.forward);
        assert!((out.inverse - std::f32::consts::LN_2).abs() < 1e-6, "{}", out.inverse);
        // Zero actor: uniform over two actions → entropy ln 2; zero critic, zero returns → 0.
        assert!((out.entropy - std::f32::consts::LN_2).abs() < 1e-6);
        assert_eq!(out.value, 0.0);
        // Gradients by hand; tensors in order: encoder W, b, inverse W, b, forward W, b.
        // β·L_F = 0.1·‖φ̂ − φ'‖², ∂/∂φ̂ = β(φ̂ − φ') = [0.2, 0]:
        //   forward W: [0.2, 0]ᵀ ⊗ [φ, onehot] = [[0.2, 0, 0.2, 0], [0, 0, 0, 0]], bias [0.2, 0];
        //   encoder W through φ(s) only: (W_f[:, :2]ᵀ·[0.2, 0]) ⊗ s = [[0.2, 0], [0, 0]]. Were the
        //   target φ(s') not detached, a term −[0.2, 0]ᵀ ⊗ s' would add −0.2 at [0][1].
        let g = out.icm_grads.unwrap();
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(close(&g[4].data, &[0.2, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]), "{:?}", g[4].data);
        assert!(close(&g[5].data, &[0.2, 0.0]), "{:?}", g[5].data);
        assert!(close(&g[0].data, &[0.2, 0.0, 0.0, 0.0]), "{:?}", g[0].data);
    }

    #[test]
    fn masked_actions_get_probability_zero() {
        let actor = layer(&[0.3, -0.2, 0.5, 0.1, -0.4, 0.2], 2, 3);
        let critic = layer(&[0.0; 2], 2, 1);
        let mask = [0.0, crate::agent::MASKED, 0.0];
        let (logp, _) = policy_forward(&actor, &critic, &[1.0, 2.0], 1, &mask).unwrap();
        let p: Vec<f32> = logp.iter().map(|l| l.exp()).collect();
        assert_eq!(p[1], 0.0);
        assert!((p[0] + p[2] - 1.0).abs() < 1e-6);
        // The entropy over the valid actions stays finite.
        let b = Batch {
            n: 1,
            obs_dim: 2,
            n_actions: 3,
            obs: &[1.0, 2.0],
            next_obs: &[1.0, 2.0],
            actions: &[2],
            mask_add: &mask,
            advantages: &[1.0],
            returns: &[0.0],
        };
        let c = LossCoefs { ent_coef: 0.01, vf_coef: 0.5, lambda: 1.0, beta: 0.2 };
        let out = losses(&actor, &critic, None, &b, c).unwrap();
        assert!(out.entropy.is_finite() && out.entropy > 0.0 && out.entropy <= std::f32::consts::LN_2 + 1e-6);
        assert!(out.ac_grads.iter().all(|g| g.data.iter().all(|x| x.is_finite())));
    }

    /// The tensor forward that `policy_forward` replaced: the reference it must equal bit for bit.
    fn policy_forward_tensors(
        actor: &Mlp,
        critic: &Mlp,
        obs: &[f32],
        n: usize,
        mask_add: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let x = matrix(obs, n, actor.input_size()).unwrap();
        let mask = matrix(mask_add, n, actor.output_size()).unwrap();
        let logits = actor.forward(&x).unwrap().add(&mask).unwrap();
        (to_vec(&log_softmax(&logits).unwrap()).unwrap(), to_vec(&critic.forward(&x).unwrap()).unwrap())
    }

    #[test]
    fn acting_forward_is_the_tensor_forward_to_the_bit() {
        let mut rng = rmc_engine::rng::stream(7, "test/obs");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        // Row counts on both sides of the kernel's switch from its small-product path
        // (rows × columns ≤ 256) to its packed one, and the shapes the shipped cells have.
        for (d, hidden, na) in
            [(37, vec![64, 64], 9), (23, vec![64, 64], 5), (11, vec![32], 3), (5, vec![], 4)]
        {
            let mut init = rmc_engine::rng::stream(d as u64, "test/init");
            let mut sizes = vec![d];
            sizes.extend(&hidden);
            let actor = Mlp::new(&[sizes.clone(), vec![na]].concat(), 0.01, &mut init).unwrap();
            let critic = Mlp::new(&[sizes, vec![1]].concat(), 1.0, &mut init).unwrap();
            let checked = Shaped::new(&actor.params().unwrap()).unwrap();
            for n in [1, 2, 3, 4, 5, 7, 8, 16, 40, 64] {
                let obs: Vec<f32> = (0..n * d).map(|_| 4.0 * unit() - 2.0).collect();
                let mask: Vec<f32> = (0..n * na)
                    .map(|i| if i % na == 0 || unit() < 0.6 { 0.0 } else { crate::agent::MASKED })
                    .collect();
                let (logp, v) = policy_forward(&actor, &critic, &obs, n, &mask).unwrap();
                let (want_logp, want_v) = policy_forward_tensors(&actor, &critic, &obs, n, &mask);
                let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&logp), bits(&want_logp), "log-probabilities, d {d}, n {n}");
                // The shape-checked actor a policy acts with gives the same numbers.
                let shaped = policy_logp(&checked, &obs, n, &mask);
                assert_eq!(bits(&shaped), bits(&want_logp), "shape-checked log-probabilities, d {d}, n {n}");
                assert_eq!(bits(&v), bits(&want_v), "values, d {d}, n {n}");
            }
        }
    }

    /// `n` rows' additive masks over `na` actions (action 0 always allowed, each other masked
    /// with probability 0.4) and an allowed action per row, drawn from `unit`.
    fn drawn_mask_and_actions(n: usize, na: usize, unit: &mut impl FnMut() -> f32) -> (Vec<f32>, Vec<u32>) {
        let mut mask_add = vec![0.0f32; n * na];
        let mut actions = Vec::new();
        for i in 0..n {
            for m in &mut mask_add[i * na + 1..(i + 1) * na] {
                if unit() < 0.4 {
                    *m = crate::agent::MASKED;
                }
            }
            let valid: Vec<u32> = (0..na as u32).filter(|&j| mask_add[i * na + j as usize] == 0.0).collect();
            actions.push(valid[(unit() * valid.len() as f32) as usize % valid.len()]);
        }
        (mask_add, actions)
    }

    /// A batch without an ICM (`next_obs` is `obs`) over the given rows, with advantages and
    /// returns drawn from `unit`.
    struct Drawn {
        n: usize,
        d: usize,
        na: usize,
        obs: Vec<f32>,
        actions: Vec<u32>,
        mask_add: Vec<f32>,
        advantages: Vec<f32>,
        returns: Vec<f32>,
    }

    impl Drawn {
        fn new(
            n: usize,
            d: usize,
            na: usize,
            obs: Vec<f32>,
            actions: Vec<u32>,
            mask_add: Vec<f32>,
            unit: &mut impl FnMut() -> f32,
        ) -> Drawn {
            let advantages = (0..n).map(|_| 2.0 * unit() - 1.0).collect();
            let returns = (0..n).map(|_| 3.0 * unit() - 1.0).collect();
            Drawn { n, d, na, obs, actions, mask_add, advantages, returns }
        }

        fn batch(&self) -> Batch<'_> {
            Batch {
                n: self.n,
                obs_dim: self.d,
                n_actions: self.na,
                obs: &self.obs,
                next_obs: &self.obs,
                actions: &self.actions,
                mask_add: &self.mask_add,
                advantages: &self.advantages,
                returns: &self.returns,
            }
        }
    }

    /// Bad sizes are errors (or, on a checked network, a panic), never a read or a write past a
    /// buffer: a row count whose products overflow `usize` included.
    #[test]
    fn sizes_that_do_not_fit_are_refused() {
        let mut init = rmc_engine::rng::stream(5, "test/init");
        let actor = Mlp::new(&[2, 4, 3], 0.01, &mut init).unwrap();
        let critic = Mlp::new(&[2, 4, 1], 1.0, &mut init).unwrap();
        for m in [1usize << 63, usize::MAX, 3] {
            assert!(policy_forward(&actor, &critic, &[0.5; 4], m, &[0.0; 6]).is_err(), "{m} rows");
        }
        let shaped = Shaped::new(&actor.params().unwrap()).unwrap();
        let huge = std::panic::catch_unwind(|| shaped.forward(&[], 1usize << 63));
        assert!(huge.is_err(), "2^63 rows of an empty input");
        let mut unit = || 0.25f32;
        let good = Drawn::new(2, 2, 3, vec![0.1, 0.2, 0.3, 0.4], vec![0, 2], vec![0.0; 6], &mut unit);
        let c = LossCoefs { ent_coef: 0.01, vf_coef: 0.5, lambda: 1.0, beta: 0.2 };
        assert!(losses(&actor, &critic, None, &good.batch(), c).is_ok());
        let mut short = Drawn::new(2, 2, 3, good.obs.clone(), vec![0, 2], vec![0.0; 6], &mut unit);
        short.advantages.pop();
        let past = Drawn::new(2, 2, 3, good.obs.clone(), vec![3, 0], vec![0.0; 6], &mut unit);
        let wide = Drawn::new(1, 4, 3, good.obs.clone(), vec![0], vec![0.0; 3], &mut unit);
        for (what, d) in [("an advantage short", &short), ("action 3 of 3", &past), ("4 inputs for 2", &wide)]
        {
            let e = losses(&actor, &critic, None, &d.batch(), c).err().map(|e| format!("{e:?}"));
            assert!(e.is_some(), "{what}: accepted");
        }
    }

    #[test]
    fn actor_critic_losses_and_gradients_are_the_tensor_ones_to_the_bit() {
        let mut rng = rmc_engine::rng::stream(11, "test/batch");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        for (d, hidden, na) in [(37, vec![64, 64], 9), (23, vec![64, 64], 5), (6, vec![8], 3)] {
            let mut init = rmc_engine::rng::stream(d as u64, "test/init");
            let mut sizes = vec![d];
            sizes.extend(&hidden);
            let actor = Mlp::new(&[sizes.clone(), vec![na]].concat(), 0.01, &mut init).unwrap();
            let critic = Mlp::new(&[sizes, vec![1]].concat(), 1.0, &mut init).unwrap();
            for n in [1, 3, 4, 5, 8, 17, 40] {
                let obs: Vec<f32> = (0..n * d).map(|_| 4.0 * unit() - 2.0).collect();
                let (mask_add, actions) = drawn_mask_and_actions(n, na, &mut unit);
                let owned = Drawn::new(n, d, na, obs, actions, mask_add, &mut unit);
                let b = owned.batch();
                for (ent_coef, vf_coef) in [(0.01, 0.5), (0.0, 0.5), (0.05, 0.0)] {
                    let c = LossCoefs { ent_coef, vf_coef, lambda: 1.0, beta: 0.2 };
                    let got = losses(&actor, &critic, None, &b, c).unwrap();
                    let want = losses_tensors(&actor, &critic, None, &b, c).unwrap();
                    let at = format!("d {d}, n {n}, ent {ent_coef}, vf {vf_coef}");
                    assert_eq!(
                        bits(&[got.policy, got.value, got.entropy]),
                        bits(&[want.policy, want.value, want.entropy]),
                        "losses, {at}"
                    );
                    assert_eq!(got.ac_grads.len(), want.ac_grads.len());
                    for (k, (g, w)) in got.ac_grads.iter().zip(&want.ac_grads).enumerate() {
                        assert_eq!(g.is_weight, w.is_weight);
                        assert_eq!(bits(&g.data), bits(&w.data), "gradient {k}, {at}");
                    }
                }
            }
        }
    }

    /// What lets the update take rows from the acting forward: candle's product gives a row
    /// the same bits in every batch whose product runs on the same kernel (`plain::kernel`),
    /// whatever the number of rows and the row's place. Checked on the layer shapes of the
    /// shipped configs and around them, for batches of 1 to 72 rows.
    #[test]
    fn rows_keep_their_bits_within_a_kernel() {
        let mut rng = rmc_engine::rng::stream(3, "test/obs");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        let m_max = 72;
        let mut checked = 0;
        for k in [3usize, 5, 11, 23, 29, 37, 41, 52, 64] {
            for n in [1usize, 2, 3, 5, 6, 7, 9, 13, 17, 25, 32, 33, 64] {
                let mut init = rmc_engine::rng::stream((k * 1000 + n) as u64, "test/init");
                let net = Mlp::new(&[k, n], 1.0, &mut init).unwrap();
                let obs: Vec<f32> = (0..m_max * k).map(|_| 4.0 * unit() - 2.0).collect();
                let outs: Vec<Vec<u32>> = (1..=m_max)
                    .map(|m| {
                        plain::forward_rows(&net, &obs, m).unwrap().iter().map(|x| x.to_bits()).collect()
                    })
                    .collect();
                for m in 1..=m_max {
                    let class = plain::kernel(m, n, k);
                    // The largest batch on the same kernel.
                    let big = (1..=m_max).filter(|&q| plain::kernel(q, n, k) == class).max().unwrap();
                    for i in 0..m {
                        let (row, want) =
                            (&outs[m - 1][i * n..(i + 1) * n], &outs[big - 1][i * n..(i + 1) * n]);
                        assert_eq!(row, want, "k {k}, n {n}: row {i} of {m} against {big} rows ({class:?})");
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, 9 * 13 * m_max * (m_max + 1) / 2);
    }

    #[test]
    fn losses_from_kept_rows_are_the_losses_to_the_bit() {
        let mut rng = rmc_engine::rng::stream(13, "test/kept");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        for (d, hidden, na) in [(37, vec![64, 64], 9), (23, vec![64, 64], 5), (15, vec![32], 30)] {
            let mut init = rmc_engine::rng::stream(d as u64, "test/init");
            let sizes = [vec![d], hidden.clone()].concat();
            let actor = Mlp::new(&[sizes.clone(), vec![na]].concat(), 0.01, &mut init).unwrap();
            let critic = Mlp::new(&[sizes, vec![1]].concat(), 1.0, &mut init).unwrap();
            for n in [40, 43, 47, 80] {
                let obs: Vec<f32> = (0..n * d).map(|_| 4.0 * unit() - 2.0).collect();
                let mask_add: Vec<f32> = (0..n * na)
                    .map(|i| if i % na == 0 || unit() < 0.6 { 0.0 } else { crate::agent::MASKED })
                    .collect();
                // Act on the rows in calls of 1 to 8 rows, as the trainer does.
                let mut kept = Vec::new();
                while kept.len() < n {
                    let (at, size) = (kept.len(), (1 + (unit() * 8.0) as usize).min(n - kept.len()));
                    let r = at * d..(at + size) * d;
                    let (.., rows) = policy_forward_kept(
                        &actor,
                        &critic,
                        &obs[r],
                        size,
                        &mask_add[at * na..(at + size) * na],
                    )
                    .unwrap();
                    kept.extend(rows);
                }
                let actions: Vec<u32> = (0..n)
                    .map(|i| {
                        (0..na as u32).rev().find(|&j| mask_add[i * na + j as usize] == 0.0).unwrap_or(0)
                    })
                    .collect();
                let owned = Drawn::new(n, d, na, obs, actions, mask_add, &mut unit);
                let b = owned.batch();
                let c = LossCoefs { ent_coef: 0.01, vf_coef: 0.5, lambda: 1.0, beta: 0.2 };
                let want = losses(&actor, &critic, None, &b, c).unwrap();
                let all: Vec<Option<&RowActs>> = kept.iter().map(Some).collect();
                let some: Vec<Option<&RowActs>> =
                    kept.iter().enumerate().map(|(i, r)| (i % 3 != 1).then_some(r)).collect();
                // Kept rows for a part of the batch are refused, not read past their end.
                let err =
                    losses_kept(&actor, &critic, None, &b, c, &all[..n - 1]).err().map(|e| format!("{e:?}"));
                assert!(err.as_deref().is_some_and(|e| e.contains("kept rows for a batch of")), "{err:?}");
                for (what, rows) in [("every row kept", &all), ("a row in three missing", &some)] {
                    let got = losses_kept(&actor, &critic, None, &b, c, rows).unwrap();
                    let at = format!("d {d}, n {n}, {what}");
                    assert_eq!(
                        bits(&[got.policy, got.value, got.entropy]),
                        bits(&[want.policy, want.value, want.entropy]),
                        "{at}"
                    );
                    for (k, (g, w)) in got.ac_grads.iter().zip(&want.ac_grads).enumerate() {
                        assert_eq!(bits(&g.data), bits(&w.data), "gradient {k}, {at}");
                    }
                }
            }
        }
    }

    /// What a network's generation is for: the plain numbers and the acting forward's kept rows
    /// are its values' only while they are unchanged. After new values are written (by
    /// `Group::set`, and by `Group::set_owned` as an update writes them), the next forward
    /// pass, the tensors' forward, and the losses from rows kept before the write are the
    /// answers of a fresh network made from the new values, to the bit, and not the old ones.
    #[test]
    fn new_values_give_a_fresh_networks_answers_not_what_was_kept() {
        let mut rng = rmc_engine::rng::stream(17, "test/generation");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        let (d, na, n) = (23, 5, 40);
        let fresh = |sizes: &[usize], scale: f32, seed: u64| {
            Mlp::new(sizes, scale, &mut rmc_engine::rng::stream(seed, "test/init")).unwrap()
        };
        let obs: Vec<f32> = (0..n * d).map(|_| 4.0 * unit() - 2.0).collect();
        let mask_add: Vec<f32> = (0..n * na)
            .map(|i| if i % na == 0 || unit() < 0.6 { 0.0 } else { crate::agent::MASKED })
            .collect();
        let actions: Vec<u32> =
            (0..n).map(|i| if mask_add[i * na + i % na] == 0.0 { (i % na) as u32 } else { 0 }).collect();
        let drawn = Drawn::new(n, d, na, obs.clone(), actions, mask_add.clone(), &mut unit);
        let c = LossCoefs { ent_coef: 0.01, vf_coef: 0.5, lambda: 1.0, beta: 0.2 };
        for owned in [false, true] {
            let (actor, critic) = (fresh(&[d, 64, 64, na], 0.01, 1), fresh(&[d, 64, 64, 1], 1.0, 2));
            // Acting keeps every row; the update's losses take them while nothing changed.
            let (logp0, _, kept) = policy_forward_kept(&actor, &critic, &obs, n, &mask_add).unwrap();
            let rows: Vec<Option<&RowActs>> = kept.iter().map(Some).collect();
            let before = losses_kept(&actor, &critic, None, &drawn.batch(), c, &rows).unwrap();
            // New values: those of other networks of the same sizes.
            let (other_a, other_c) = (fresh(&[d, 64, 64, na], 0.01, 3), fresh(&[d, 64, 64, 1], 1.0, 4));
            let values = Group { nets: vec![&other_a, &other_c] }.values().unwrap();
            let group = Group { nets: vec![&actor, &critic] };
            if owned {
                group.set_owned(values).unwrap();
            } else {
                group.set(&values).unwrap();
            }
            let at = if owned { "set_owned" } else { "set" };
            let (logp, v) = policy_forward(&actor, &critic, &obs, n, &mask_add).unwrap();
            let (want_logp, want_v) = policy_forward(&other_a, &other_c, &obs, n, &mask_add).unwrap();
            assert_eq!(bits(&logp), bits(&want_logp), "acting after {at}");
            assert_eq!(bits(&v), bits(&want_v), "values after {at}");
            assert_ne!(bits(&logp), bits(&logp0), "the new values act as the old did ({at})");
            let x = matrix(&obs, n, d).unwrap();
            let tensors = to_vec(&actor.forward(&x).unwrap()).unwrap();
            assert_eq!(
                bits(&tensors),
                bits(&to_vec(&other_a.forward(&x).unwrap()).unwrap()),
                "tensors after {at}"
            );
            // The rows kept before the write are not taken: the losses are the new values'.
            let got = losses_kept(&actor, &critic, None, &drawn.batch(), c, &rows).unwrap();
            let want = losses(&other_a, &other_c, None, &drawn.batch(), c).unwrap();
            assert_eq!(
                bits(&[got.policy, got.value, got.entropy]),
                bits(&[want.policy, want.value, want.entropy]),
                "losses after {at}"
            );
            for (k, (g, w)) in got.ac_grads.iter().zip(&want.ac_grads).enumerate() {
                assert_eq!(bits(&g.data), bits(&w.data), "gradient {k} after {at}");
            }
            assert_ne!(bits(&[got.policy, got.value]), bits(&[before.policy, before.value]), "{at}");
        }
    }

    /// The ICM's errors, losses and gradients, and the actor-critic's under the joint loss, are
    /// the tensor version's to the bit: on the shipped cells' sizes (the ICM as configured, 32
    /// features and 64 hidden) and small ones, batches of 1 to 80 rows (both of the product's
    /// kernels), β inside (0, 1) and at both ends (a branch cut out), with and without kept rows.
    #[test]
    fn icm_losses_and_gradients_are_the_tensor_ones_to_the_bit() {
        let mut rng = rmc_engine::rng::stream(17, "test/icm");
        let mut unit = move || rmc_engine::rng::unit_f64(&mut rng) as f32;
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        let mut cases = 0;
        for (d, na, features, hidden) in [(37, 9, 32, 64), (23, 5, 32, 64), (15, 30, 32, 64), (6, 3, 4, 8)] {
            let mut init = rmc_engine::rng::stream(d as u64, "test/init");
            let actor = Mlp::new(&[d, 64, 64, na], 0.01, &mut init).unwrap();
            let critic = Mlp::new(&[d, 64, 64, 1], 1.0, &mut init).unwrap();
            let icm = IcmNets {
                encoder: Mlp::new(&[d, hidden, features], 1.0, &mut init).unwrap(),
                inverse: Mlp::new(&[2 * features, hidden, na], 1.0, &mut init).unwrap(),
                forward: Mlp::new(&[features + na, hidden, features], 1.0, &mut init).unwrap(),
            };
            for n in [1, 2, 3, 5, 8, 17, 40, 47, 80] {
                let obs: Vec<f32> = (0..n * d).map(|_| 4.0 * unit() - 2.0).collect();
                // Mostly a small change of `obs`, now and then the same row or a new one.
                let next_obs: Vec<f32> = obs
                    .chunks_exact(d)
                    .flat_map(|row| {
                        let r = unit();
                        row.iter()
                            .map(|&x| {
                                if r < 0.1 {
                                    x
                                } else if r < 0.2 {
                                    4.0 * unit() - 2.0
                                } else {
                                    x + 0.3 * unit() - 0.15
                                }
                            })
                            .collect::<Vec<_>>()
                    })
                    .collect();
                let (mask_add, actions) = drawn_mask_and_actions(n, na, &mut unit);
                let advantages: Vec<f32> = (0..n).map(|_| 2.0 * unit() - 1.0).collect();
                let returns: Vec<f32> = (0..n).map(|_| 3.0 * unit() - 1.0).collect();
                let b = Batch {
                    n,
                    obs_dim: d,
                    n_actions: na,
                    obs: &obs,
                    next_obs: &next_obs,
                    actions: &actions,
                    mask_add: &mask_add,
                    advantages: &advantages,
                    returns: &returns,
                };
                let at = format!("d {d}, na {na}, features {features}, n {n}");
                assert_eq!(
                    bits(&icm_errors(&icm, &b).unwrap()),
                    bits(&icm_errors_tensors(&icm, &b).unwrap()),
                    "errors, {at}"
                );
                // The acting forward's rows for the first half of the batch, acted on in twos.
                let mut kept = Vec::new();
                for at in (0..n / 2).step_by(2) {
                    let size = 2.min(n / 2 - at);
                    let (.., rows) = policy_forward_kept(
                        &actor,
                        &critic,
                        &obs[at * d..(at + size) * d],
                        size,
                        &mask_add[at * na..(at + size) * na],
                    )
                    .unwrap();
                    kept.extend(rows);
                }
                let kept: Vec<Option<&RowActs>> = (0..n).map(|i| kept.get(i)).collect();
                for (beta, lambda, ent_coef, vf_coef) in [
                    (0.2, 0.1, 0.01, 0.5),
                    (0.0, 1.0, 0.01, 0.5),
                    (1.0, 0.1, 0.0, 0.5),
                    (0.5, 2.0, 0.05, 0.0),
                    // λ = 0: the actor-critic loss leaves the joint loss, no gradient reaches
                    // the actor or the critic (the config refuses it; the function takes it).
                    (0.2, 0.0, 0.01, 0.5),
                ] {
                    let c = LossCoefs { ent_coef, vf_coef, lambda, beta };
                    let want = losses_tensors(&actor, &critic, Some(&icm), &b, c).unwrap();
                    for (what, rows) in [("no rows kept", &[][..]), ("half the rows kept", &kept[..])] {
                        let got = losses_kept(&actor, &critic, Some(&icm), &b, c, rows).unwrap();
                        let at = format!("{at}, β {beta}, λ {lambda}, ent {ent_coef}, vf {vf_coef}, {what}");
                        assert_eq!(
                            bits(&[got.policy, got.value, got.entropy, got.inverse, got.forward]),
                            bits(&[want.policy, want.value, want.entropy, want.inverse, want.forward]),
                            "losses, {at}"
                        );
                        let (g_icm, w_icm) =
                            (got.icm_grads.unwrap(), want.icm_grads.as_ref().unwrap().clone());
                        assert_eq!((got.ac_grads.len(), g_icm.len()), (want.ac_grads.len(), w_icm.len()));
                        let pairs = got.ac_grads.iter().zip(&want.ac_grads).chain(g_icm.iter().zip(&w_icm));
                        for (k, (g, w)) in pairs.enumerate() {
                            assert_eq!(g.is_weight, w.is_weight);
                            assert_eq!(bits(&g.data), bits(&w.data), "gradient {k}, {at}");
                        }
                        if lambda == 0.0 {
                            assert!(got.ac_grads.iter().all(|g| g.data.iter().all(|&x| x == 0.0)), "{at}");
                        }
                        cases += 1;
                    }
                }
            }
        }
        assert_eq!(cases, 4 * 9 * 5 * 2);
    }

    #[test]
    fn optimizers_step_by_hand() {
        // RMSprop, α = 0.5, one step on g = 2: sq = 0.5·4 = 2, p −= 0.1·2/(√2 + 0) = 0.1414…
        let mut p = [Slot { data: vec![1.0], is_weight: true }];
        let g = [Slot { data: vec![2.0], is_weight: true }];
        let mut o = Optimizer::new(OptimizerSpec::RmsProp { alpha: 0.5, eps: 0.0 }, 0.1);
        o.step(&mut p, &g);
        assert!((p[0].data[0] - (1.0 - 0.2 / 2f32.sqrt())).abs() < 1e-6);
        // Adam's first step moves every parameter by lr (bias-corrected m/√v = ±1).
        let mut p = [Slot { data: vec![1.0, 1.0], is_weight: true }];
        let g = [Slot { data: vec![3.0, -0.5], is_weight: true }];
        let mut o = Optimizer::new(OptimizerSpec::Adam { beta1: 0.9, beta2: 0.999, eps: 0.0 }, 0.01);
        o.step(&mut p, &g);
        assert!((p[0].data[0] - 0.99).abs() < 1e-6 && (p[0].data[1] - 1.01).abs() < 1e-6);
        // Clipping scales to the norm.
        let mut g = [Slot { data: vec![3.0, 4.0], is_weight: true }];
        assert_eq!(clip_grad_norm(&mut g, 1.0), 5.0);
        assert!((g[0].data[0] - 0.6).abs() < 1e-5 && (g[0].data[1] - 0.8).abs() < 1e-5);
    }
}
