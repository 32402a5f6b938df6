//! The intrinsic curiosity module on plain numbers: its forward pass (the encoder on both
//! observations, the inverse model on `[φ(s), φ(s')]`, the forward model on `[φ(s), one-hot(a)]`),
//! the forward model's error per row, its two losses and the gradients of its three networks,
//! each number the one the tensor version gives (`losses_tensors` in `nn`, the reference the
//! tests compare with bit for bit).
//!
//! As in `plain`, the products are candle's own `gemm` call and everything else is candle's
//! arithmetic in candle's order. The backward follows candle's backprop: a node's gradient
//! starts from zero and adds its uses' shares in the order the backprop visits them, which
//! here means the forward model's share before the inverse model's (`φ(s)`, used by both), and
//! the encoder's pass on `s'` before its pass on `s` (each of the encoder's parameters, used by
//! both); `φ(s')` is the forward model's target detached, so only the inverse model sends a
//! gradient through it. A coefficient of 0 (`β` = 0 or 1) cuts its branch out of candle's graph:
//! that branch's networks get zero gradients and send nothing to the encoder.

use super::plain::{backward, forward_rows, forward_trace, mean, sum, zero_grads, LogSoftmax};
use super::{Batch, IcmNets, LearnError, Result, Slot};

/// A batch the networks cannot read: the error the tensor version gives such a batch.
fn bad(what: String) -> LearnError {
    candle_core::Error::Msg(what).into()
}

/// Rows `[a_i, b_i]` of `a` (`[m × ca]`) and `b` (`[m × cb]`) side by side: `Tensor::cat` on
/// the second dimension.
fn cat(a: &[f32], ca: usize, b: &[f32], cb: usize, m: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(m * (ca + cb));
    for i in 0..m {
        out.extend_from_slice(&a[i * ca..(i + 1) * ca]);
        out.extend_from_slice(&b[i * cb..(i + 1) * cb]);
    }
    out
}

/// The batch's actions one-hot, `[n × n_actions]`.
fn one_hot(b: &Batch) -> Result<Vec<f32>> {
    let mut oh = vec![0.0f32; b.n * b.n_actions];
    for (i, &a) in b.actions[..b.n].iter().enumerate() {
        if a as usize >= b.n_actions {
            return Err(bad(format!("action {a} of row {i} is not one of the {} actions", b.n_actions)));
        }
        oh[i * b.n_actions + a as usize] = 1.0;
    }
    Ok(oh)
}

/// That the batch holds `n` rows of everything the ICM reads.
fn check(b: &Batch) -> Result<()> {
    b.check(true, false)
}

/// Per row `Σ_j (p − t)²` (the sum from the left, from zero), with the differences `p − t`.
fn sq_errors(pred: &[f32], target: &[f32], f: usize) -> (Vec<f32>, Vec<f32>) {
    let dd: Vec<f32> = pred.iter().zip(target).map(|(p, t)| p - t).collect();
    let sq: Vec<f32> = dd.iter().map(|x| x * x).collect();
    let rows = sq.chunks_exact(f.max(1)).map(sum).collect();
    (dd, rows)
}

/// The forward model's squared prediction error `‖φ̂(s') − φ(s')‖²` per row.
pub(super) fn errors(icm: &IcmNets, b: &Batch) -> Result<Vec<f32>> {
    check(b)?;
    let (m, f) = (b.n, icm.encoder.output_size());
    let phi = forward_rows(&icm.encoder, b.obs, m)?;
    let phi_next = forward_rows(&icm.encoder, b.next_obs, m)?;
    let pred = forward_rows(&icm.forward, &cat(&phi, f, &one_hot(b)?, b.n_actions, m), m)?;
    Ok(sq_errors(&pred, &phi_next, f).1)
}

/// The ICM's terms of the joint loss `λ·L_AC + (1 − β)·L_I + β·L_F`: the inverse loss
/// `L_I = −mean(log p̂(a | φ(s), φ(s')))` (the inverse model's logits masked as the actor's),
/// the forward loss `L_F = ½·mean(‖φ̂(s') − φ(s')‖²)`, and the gradients of the encoder, the
/// inverse and the forward model (weights and bias per layer, in that order).
pub(super) fn losses(icm: &IcmNets, b: &Batch, beta: f32) -> Result<(f32, f32, Vec<Slot>)> {
    check(b)?;
    let (m, d, na) = (b.n, b.obs_dim, b.n_actions);
    let f = icm.encoder.output_size();
    let inv_m = (1.0 / m as f64) as f32;
    let (el, il, fl) = (icm.encoder.numbers()?, icm.inverse.numbers()?, icm.forward.numbers()?);

    // Forward: the features of both observations, then both models.
    let (e_acts, phi) = forward_trace(&el, &b.obs[..m * d], m, &[])?;
    let (n_acts, phi_next) = forward_trace(&el, &b.next_obs[..m * d], m, &[])?;
    let (i_acts, out) = forward_trace(&il, &cat(&phi, f, &phi_next, f, m), m, &[])?;
    let logits: Vec<f32> = out.iter().zip(b.mask_add).map(|(o, k)| o + k).collect();
    let ls = LogSoftmax::new(&logits, na);
    let acts_of = |i: usize| i * na + b.actions[i] as usize;
    let picked: Vec<f32> = (0..m).map(|i| ls.lp[acts_of(i)]).collect();
    let inverse = -mean(&picked);
    let (f_acts, pred) = forward_trace(&fl, &cat(&phi, f, &one_hot(b)?, na, m), m, &[])?;
    let (dd, rows) = sq_errors(&pred, &phi_next, f);
    let forward = mean(&rows) * 0.5 + 0.0;

    // Backward. The joint loss's gradient 1 reaches each of the two terms as it is (`0 + 1`).
    let g_term = 1.0f32;
    let mut fwd_grads = None;
    let mut g_phi: Option<Vec<f32>> = None;
    if beta != 0.0 {
        // Through β·, the ½·, the mean, the row sums (broadcast back) and the square.
        let g_fwd = 0.0 + (g_term * beta + 0.0);
        let g_mean = 0.0 + (g_fwd * 0.5 + 0.0);
        let g_row = 0.0 + (g_mean * inv_m + 0.0);
        let g_pred: Vec<f32> = dd.iter().map(|&x| 0.0 + (0.0 + ((x * g_row) * 2.0 + 0.0))).collect();
        let (grads, g_in) = backward(&fl, &f_acts, g_pred, m, true)?;
        fwd_grads = Some(grads);
        let g_in = g_in.unwrap_or_default();
        let w = f + na;
        g_phi = Some((0..m * f).map(|k| 0.0 + g_in[(k / f.max(1)) * w + k % f.max(1)]).collect());
    }
    let mut inv_grads = None;
    let mut g_phi_next = None;
    if 1.0 - beta != 0.0 {
        // Through (1 − β)·, the neg, the mean and the gather, then the log-softmax and the mask.
        let g_inv = 0.0 + (g_term * (1.0 - beta) + 0.0);
        let g_picked = 0.0 + ((0.0 - g_inv) * inv_m + 0.0);
        let mut g_lp = vec![0.0f32; m * na];
        for i in 0..m {
            g_lp[acts_of(i)] += 0.0 + g_picked;
        }
        let g_out: Vec<f32> = ls.backward(&logits, &g_lp).into_iter().map(|x| 0.0 + x).collect();
        let (grads, g_in) = backward(&il, &i_acts, g_out, m, true)?;
        inv_grads = Some(grads);
        let g_in = g_in.unwrap_or_default();
        let w = 2 * f;
        let at = |k: usize, off: usize| g_in[(k / f.max(1)) * w + off + k % f.max(1)];
        g_phi = Some(match g_phi {
            Some(g) => g.iter().enumerate().map(|(k, &x)| x + at(k, 0)).collect(),
            None => (0..m * f).map(|k| 0.0 + at(k, 0)).collect(),
        });
        g_phi_next = Some((0..m * f).map(|k| 0.0 + at(k, f)).collect::<Vec<f32>>());
    }

    // The encoder: its pass on s' first (if the inverse model sends it anything), then on s.
    let g_phi = g_phi.unwrap_or_else(|| vec![0.0; m * f]);
    let (on_obs, _) = backward(&el, &e_acts, g_phi, m, false)?;
    let mut grads = match g_phi_next {
        Some(g) => {
            let (on_next, _) = backward(&el, &n_acts, g, m, false)?;
            on_next
                .into_iter()
                .zip(on_obs)
                .map(|(a, b)| Slot {
                    data: a.data.iter().zip(&b.data).map(|(&x, &y)| (0.0 + x) + y).collect(),
                    is_weight: a.is_weight,
                })
                .collect()
        }
        None => on_obs
            .into_iter()
            .map(|s| Slot { data: s.data.iter().map(|&x| 0.0 + x).collect(), is_weight: s.is_weight })
            .collect::<Vec<_>>(),
    };
    grads.extend(inv_grads.unwrap_or_else(|| zero_grads(&il)));
    grads.extend(fwd_grads.unwrap_or_else(|| zero_grads(&fl)));
    Ok((inverse, forward, grads))
}
