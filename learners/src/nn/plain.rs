//! The tensor-free half of `nn`: the acting forward and the actor-critic loss with its
//! gradients, computed with candle's own matrix kernel and candle's element-wise operations in
//! candle's order, so that every number is the one the tensor version gives.
//!
//! Why: on batches of a few rows candle's fixed cost per op (allocation, dispatch, the
//! backprop graph) is most of a training step. Here a matrix product is the `gemm` call of
//! candle's CPU product itself (the arguments its `MatMul` passes for the strides
//! `Tensor::matmul` gives: same kernel, same order of summation), written into reused buffers
//! rather than a zeroed new one per product, and the rest is loops over plain numbers. The
//! backward pass follows `candle_core::backprop` op by op: each gradient is the
//! same expression evaluated in the same order, including where a node's gradient is summed
//! from several uses. The tests in `nn` compare both versions bit for bit.

use std::sync::{Arc, OnceLock};

use candle_core::{CpuStorage, Storage, Tensor};
use gemm::Parallelism;

use super::{to_vec, Batch, LossCoefs, Mlp, MlpParams, Result, Slot};

/// One layer's numbers: weights, bias, `in`, `out`.
pub(super) type Layer = (Weights, Vec<f32>, usize, usize);

/// A layer's weights as candle's storages: `[out × in]` row-major, as candle stores them, and
/// their transpose `[in × out]` row-major, which candle's packed kernel reads as it is where it
/// would copy `W` into its packed order first (the same products and sums: only where it reads
/// them from differs; the tests in `nn` compare every number with the tensor version's).
#[derive(Debug)]
pub(super) struct Weights {
    pub(super) rows: CpuStorage,
    cols: CpuStorage,
}

impl Weights {
    pub(super) fn new(w: Vec<f32>, n_in: usize, n_out: usize) -> Weights {
        let t = transpose(&w, n_in, n_out);
        Weights { rows: CpuStorage::F32(w), cols: CpuStorage::F32(t) }
    }
}

/// The transpose `[in × out]` of `[out × in]` row-major weights.
fn transpose(w: &[f32], n_in: usize, n_out: usize) -> Vec<f32> {
    // Column by column of `t`, eight rows of `w` at a time: each row read in order.
    let mut t = vec![0.0f32; w.len()];
    for (j0, rows) in w.chunks(8 * n_in.max(1)).enumerate() {
        for (dj, row) in rows.chunks_exact(n_in.max(1)).enumerate() {
            for (x, out) in row.iter().zip(t.chunks_exact_mut(n_out.max(1))) {
                out[8 * j0 + dj] = *x;
            }
        }
    }
    t
}

/// A row-major `[rows × cols]` matrix's strides: (row, column).
fn rows(_rows: usize, cols: usize) -> (usize, usize) {
    (cols, 1)
}

/// The strides of the transpose of a row-major `[cols × rows]` matrix, as candle's `t()` views
/// it.
fn transposed(rows: usize, _cols: usize) -> (usize, usize) {
    (1, rows)
}

/// The `Parallelism` candle's CPU product passes to `gemm`: from `RAYON_NUM_THREADS` (or the
/// core count without it), as `candle_core::utils::get_num_threads` gives it, read once per
/// process rather than once per product; one thread is `Parallelism::None`.
fn parallelism() -> Parallelism {
    static THREADS: OnceLock<usize> = OnceLock::new();
    match *THREADS.get_or_init(candle_core::utils::get_num_threads) {
        n if n > 1 => Parallelism::Rayon(n),
        _ => Parallelism::None,
    }
}

/// `dst = lhs [m × k] · rhs [k × n]` (row-major `dst`, resized to `m·n`; what it held is
/// overwritten, never read) by the `gemm` call of candle's CPU `MatMul` for `f32`, with its
/// arguments: `dst` strides `(n, 1)`, `read_dst` false, `alpha` 0, `beta` 1, no conjugation,
/// the operands' (row, column) strides as given. The same kernel with the same arguments: the
/// same numbers as `Tensor::matmul` (`gemm_is_candles_product_to_the_bit` checks it). Operands
/// too short for their strides are an error.
fn matmul(
    dst: &mut Vec<f32>,
    lhs: &[f32],
    lhs_s: (usize, usize),
    rhs: &[f32],
    rhs_s: (usize, usize),
    (m, n, k): (usize, usize, usize),
) -> Result<()> {
    if !fits(lhs.len(), lhs_s, rhs.len(), rhs_s, (m, n, k)) {
        return Err(candle_core::Error::Msg(format!(
            "a matrix product [{m} × {k}] · [{k} × {n}] reads past its operands ({} and {} numbers)",
            lhs.len(),
            rhs.len()
        ))
        .into());
    }
    product(dst, lhs, lhs_s, rhs, rhs_s, (m, n, k));
    Ok(())
}

/// Whether operands of `lhs_len` and `rhs_len` numbers hold every number their strides reach
/// in a product `[m × k] · [k × n]`.
fn fits(
    lhs_len: usize,
    (lhs_rs, lhs_cs): (usize, usize),
    rhs_len: usize,
    (rhs_rs, rhs_cs): (usize, usize),
    (m, n, k): (usize, usize, usize),
) -> bool {
    // The last number each operand's strides reach; `None` past `usize` (it fits nothing).
    let reach = |r: usize, rs: usize, c: usize, cs: usize| {
        (r.max(1) - 1).checked_mul(rs)?.checked_add((c.max(1) - 1).checked_mul(cs)?)?.checked_add(1)
    };
    // The product's own size must be a number too: `dst` holds `m·n` of them.
    if m.checked_mul(n).is_none() {
        return false;
    }
    m == 0
        || n == 0
        || k == 0
        || (reach(m, lhs_rs, k, lhs_cs).is_some_and(|r| r <= lhs_len)
            && reach(k, rhs_rs, n, rhs_cs).is_some_and(|r| r <= rhs_len))
}

/// [`matmul`] on operands that fit (a [`Shaped`] network's, or checked by `matmul`).
///
/// Panics if they do not: that check guards the crate's one `unsafe` block, since `gemm`
/// takes raw pointers and strides, as candle calls it.
#[allow(unsafe_code)]
fn product(
    dst: &mut Vec<f32>,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    (m, n, k): (usize, usize, usize),
) {
    assert!(
        fits(lhs.len(), (lhs_rs, lhs_cs), rhs.len(), (rhs_rs, rhs_cs), (m, n, k)),
        "a matrix product [{m} × {k}] · [{k} × {n}] reads past its operands ({} and {} numbers)",
        lhs.len(),
        rhs.len()
    );
    dst.resize(m * n, 0.0);
    // SAFETY: `dst` holds `m·n` numbers, written at row stride `n` and column stride 1; the
    // operands hold every number their strides reach (asserted above); nothing else aliases
    // `dst` while this runs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism(),
        );
    }
}

/// Which of candle's CPU kernels (the `gemm` crate's) computes a layer's product
/// `[m × k] · [k × n]` with the layouts here: its small-product kernels (one dot product per
/// number, `m·n ≤ 256`) or its packed one (a running sum over `k` per number). Within one
/// kind a row's numbers do not depend on the other rows nor on their count, so a row computed
/// while acting can stand for the same row of an update's batch when both products are of the
/// same kind (`rows_keep_their_bits_within_a_kernel` in `nn` checks it on the shipped sizes).
/// `Other` are the shapes that take other paths (a depth of 2 or less, a single row or
/// column, depths that are split in blocks): never reused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kernel {
    Small,
    Packed,
    Other,
}

pub(super) fn kernel(m: usize, n: usize, k: usize) -> Kernel {
    if m * n <= 256 {
        if k <= 1024 {
            Kernel::Small
        } else {
            Kernel::Other
        }
    } else if k <= 2 || m <= 1 || n <= 1 || k > 512 {
        Kernel::Other
    } else {
        Kernel::Packed
    }
}

/// One network's layer outputs in an acting call: per layer the kernel that computed it and
/// its `[m × out]` numbers (after the tanh on hidden layers), and the network's generation
/// then.
#[derive(Debug)]
pub(super) struct NetActs {
    generation: u64,
    layers: Vec<(Kernel, Vec<f32>)>,
}

/// The layer outputs of one acting call of an actor and its critic.
#[derive(Debug)]
pub struct Acts {
    nets: [NetActs; 2],
}

/// One row of an acting call's layer outputs: what the update's forward pass takes instead of
/// computing that row again, while the networks are unchanged.
#[derive(Clone, Debug)]
pub struct RowActs {
    acts: Arc<Acts>,
    row: usize,
}

impl RowActs {
    /// The rows `0..m` of an acting call.
    pub(super) fn rows(acts: Acts, m: usize) -> Vec<RowActs> {
        let acts = Arc::new(acts);
        (0..m).map(|row| RowActs { acts: Arc::clone(&acts), row }).collect()
    }

    /// Network `net`'s (0 the actor, 1 the critic) outputs for this row, if that network is
    /// still the one that computed them.
    fn of(&self, net: usize, generation: u64) -> Option<(&NetActs, usize)> {
        let a = &self.acts.nets[net];
        (a.generation == generation).then_some((a, self.row))
    }
}

impl Acts {
    pub(super) fn new(actor: NetActs, critic: NetActs) -> Acts {
        Acts { nets: [actor, critic] }
    }
}

/// Runs `f` on the numbers of a contiguous `f32` tensor without copying them.
fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match (&*storage, layout.contiguous_offsets()) {
        (Storage::Cpu(CpuStorage::F32(v)), Some((a, b))) => Ok(f(&v[a..b])),
        _ => {
            drop(storage);
            Ok(f(&to_vec(t)?))
        }
    }
}

/// `x[i][j] += b[j]`: candle's `broadcast_add` of a bias.
fn add_bias(x: &mut [f32], b: &[f32]) {
    for row in x.chunks_exact_mut(b.len().max(1)) {
        for (o, &bj) in row.iter_mut().zip(b) {
            *o += bj;
        }
    }
}

/// A layer's weights with their `in` and `out` sizes.
type LayerRef<'a> = (&'a Weights, usize, usize);

/// One layer forward: `tanh(x · wᵀ + b)`, without the tanh on the last layer.
fn layer_forward(x: &[f32], m: usize, w: LayerRef, b: &[f32], last: bool) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    layer_forward_into(&mut out, x, m, w, b, last)?;
    Ok(out)
}

/// [`layer_forward`] into `out` (resized to `[m × out]`; what it held is overwritten).
fn layer_forward_into(
    out: &mut Vec<f32>,
    x: &[f32],
    m: usize,
    (w, n_in, n_out): LayerRef,
    b: &[f32],
    last: bool,
) -> Result<()> {
    let (wk, strides) = operand(m, n_in, n_out, f32s(&w.rows)?, f32s(&w.cols)?);
    matmul(out, x, rows(m, n_in), wk, strides, (m, n_out, n_in))?;
    finish_layer(out, b, last);
    Ok(())
}

/// The weights a layer's product on `m` rows reads, with their strides: `W`'s transpose
/// (`cols`) on the packed kernel, `W` itself (`rows`) read transposed on the others.
fn operand<'a>(
    m: usize,
    n_in: usize,
    n_out: usize,
    w_rows: &'a [f32],
    w_cols: &'a [f32],
) -> (&'a [f32], (usize, usize)) {
    if kernel(m, n_out, n_in) == Kernel::Packed {
        (w_cols, rows(n_in, n_out))
    } else {
        (w_rows, transposed(n_in, n_out))
    }
}

/// After a layer's product: the bias added, then the tanh unless it is the last layer.
fn finish_layer(out: &mut [f32], b: &[f32], last: bool) {
    add_bias(out, b);
    if !last {
        super::tanh_slice(out);
    }
}

/// The first `m` rows of `x` as `net`'s input: an error if `x` holds fewer.
fn input_rows<'x>(net: &Mlp, x: &'x [f32], m: usize) -> Result<&'x [f32]> {
    match m.checked_mul(net.input_size()).and_then(|len| x.get(..len)) {
        Some(rows) => Ok(rows),
        None => Err(candle_core::Error::Msg(format!(
            "{m} rows of {} inputs from {} numbers",
            net.input_size(),
            x.len()
        ))
        .into()),
    }
}

/// The forward pass of `net` on `m` rows of `x`.
pub(super) fn forward_rows(net: &Mlp, x: &[f32], m: usize) -> Result<Vec<f32>> {
    let ls = net.numbers()?;
    let mut h = input_rows(net, x, m)?.to_vec();
    // Two buffers in turn: a layer's input and its output.
    let mut next = Vec::new();
    for (i, (w, b, n_in, n_out)) in ls.iter().enumerate() {
        layer_forward_into(&mut next, &h, m, (w, *n_in, *n_out), b, i + 1 == ls.len())?;
        std::mem::swap(&mut h, &mut next);
    }
    Ok(h)
}

/// [`forward_rows`], keeping every layer's output and the kernel that computed it.
pub(super) fn forward_rows_kept(net: &Mlp, x: &[f32], m: usize) -> Result<(Vec<f32>, NetActs)> {
    let generation = net.generation();
    let ls = net.numbers()?;
    let x = input_rows(net, x, m)?;
    let mut layers: Vec<(Kernel, Vec<f32>)> = Vec::with_capacity(ls.len());
    for (i, (w, b, n_in, n_out)) in ls.iter().enumerate() {
        let input = layers.last().map_or(x, |(_, h)| h);
        let h = layer_forward(input, m, (w, *n_in, *n_out), b, i + 1 == ls.len())?;
        layers.push((kernel(m, *n_out, *n_in), h));
    }
    let out = layers.last().map_or_else(|| x.to_vec(), |(_, h)| h.clone());
    Ok((out, NetActs { generation, layers }))
}

/// Row-wise log-softmax in place, as `candle_nn::ops::log_softmax` computes it (see
/// [`log_softmax_row`]).
pub(super) fn log_softmax_rows(x: &mut [f32], cols: usize) {
    if cols == 0 {
        return;
    }
    for row in x.chunks_exact_mut(cols) {
        log_softmax_row(row, |_, _| {});
    }
}

/// One row's log-softmax in place, as `candle_nn::ops::log_softmax` computes it: the row's
/// (first) maximum, `d = x − max`, the sum of `exp(d)` from left to right, `d − ln(sum)`. Each
/// `exp(d)` is handed to `keep` with its column; returns the maximum and the sum.
#[inline]
fn log_softmax_row(row: &mut [f32], mut keep: impl FnMut(usize, f32)) -> (f32, f32) {
    // candle keeps the first maximum: it replaces only on `max < v`.
    let mut max = row[0];
    for &v in &row[1..] {
        if max < v {
            max = v;
        }
    }
    let mut sum = 0.0f32;
    for (j, v) in row.iter_mut().enumerate() {
        *v -= max;
        let e = v.exp();
        keep(j, e);
        sum += e;
    }
    let ln = sum.ln();
    for v in row.iter_mut() {
        *v -= ln;
    }
    (max, sum)
}

/// A row-wise log-softmax kept for its backward: `candle_nn::ops::log_softmax` as
/// [`log_softmax_rows`] computes it, `lp = d − ln(Σ exp(d))` with `d = x − max`.
pub(super) struct LogSoftmax {
    cols: usize,
    maxes: Vec<f32>,
    /// `exp(d)`.
    e: Vec<f32>,
    /// Per row `Σ exp(d)`.
    s: Vec<f32>,
    /// The log-probabilities.
    pub(super) lp: Vec<f32>,
}

impl LogSoftmax {
    pub(super) fn new(x: &[f32], cols: usize) -> LogSoftmax {
        let m = x.len() / cols.max(1);
        let (mut maxes, mut s) = (Vec::with_capacity(m), Vec::with_capacity(m));
        let mut e = vec![0.0f32; m * cols];
        let mut lp = x[..m * cols].to_vec();
        for (i, row) in lp.chunks_exact_mut(cols.max(1)).enumerate() {
            let (max, sum) = log_softmax_row(row, |j, ev| e[i * cols + j] = ev);
            maxes.push(max);
            s.push(sum);
        }
        LogSoftmax { cols, maxes, e, s, lp }
    }

    /// The gradient at the input `x` from the gradient at `lp`, as candle's backprop gives it:
    /// through `d − ln(s)` (`d`'s share first, then the log's, through the sum and the exp),
    /// then through `x − max` (the first maximum's share added where `x` equals the maximum).
    pub(super) fn backward(&self, x: &[f32], g_lp: &[f32]) -> Vec<f32> {
        let na = self.cols;
        let mut g_x = vec![0.0f32; x.len()];
        for (i, (&s_i, &max)) in self.s.iter().zip(&self.maxes).enumerate() {
            let r = i * na..(i + 1) * na;
            let g_ls = 0.0 + sum(&g_lp[r.clone()].iter().map(|g| 0.0 - g).collect::<Vec<_>>());
            let g_s = 0.0 + g_ls / s_i;
            let g_diff: Vec<f32> = r.clone().map(|k| (0.0 + g_lp[k]) + (0.0 + g_s) * self.e[k]).collect();
            let g_max = 0.0 + sum(&g_diff.iter().map(|g| 0.0 - g).collect::<Vec<_>>());
            for (j, k) in r.enumerate() {
                let hit = if max == x[k] { 1.0f32 } else { 0.0 };
                g_x[k] = (0.0 + g_diff[j]) + hit * g_max;
            }
        }
        g_x
    }
}

/// A network's layers copied out of their tensors.
pub(super) fn layers(net: &[(candle_core::Var, candle_core::Var)]) -> Result<Vec<Layer>> {
    net.iter()
        .map(|(w, b)| {
            let (n_out, n_in) = w.as_tensor().dims2()?;
            let w = Weights::new(with_f32(w.as_tensor(), <[f32]>::to_vec)?, n_in, n_out);
            Ok((w, with_f32(b.as_tensor(), <[f32]>::to_vec)?, n_in, n_out))
        })
        .collect()
}

/// The forward pass keeping every layer's input: `acts[0] = x`, `acts[l]` the output of layer
/// `l − 1` (after its tanh); returns the output of the last layer too.
///
/// `kept` holds, per row, the acting call's outputs for that row, if it has them: a row takes
/// a layer's output from there while every layer up to it ran on the kernel this batch runs
/// it on (the same input, the same kernel: the same numbers). The other rows are computed on
/// that kernel, with rows of zeros added or in groups where their count alone would choose
/// another.
pub(super) fn forward_trace(
    ls: &[Layer],
    x: &[f32],
    m: usize,
    kept: &[Option<(&NetActs, usize)>],
) -> Result<(Vec<Vec<f32>>, Vec<f32>)> {
    let mut acts = vec![x.to_vec()];
    let mut reuse: Vec<bool> = (0..m).map(|i| matches!(kept.get(i), Some(Some(_)))).collect();
    for (l, (w, b, n_in, n_out)) in ls.iter().enumerate() {
        let last = l + 1 == ls.len();
        let class = kernel(m, *n_out, *n_in);
        for (i, r) in reuse.iter_mut().enumerate() {
            *r = *r
                && class != Kernel::Other
                && kept[i].is_some_and(|(a, _)| a.layers.get(l).is_some_and(|(k, _)| *k == class));
        }
        let layer = (w, *n_in, *n_out);
        let h = if !reuse.contains(&true) {
            layer_forward(&acts[l], m, layer, b, last)?
        } else {
            let todo: Vec<usize> = (0..m).filter(|&i| !reuse[i]).collect();
            let computed =
                if todo.is_empty() { Vec::new() } else { rows_on(class, &acts[l], &todo, layer, b, last)? };
            // The rows in order: the kept ones, and the computed ones in turn between them.
            let mut computed = computed.chunks_exact(*n_out);
            let mut out = Vec::with_capacity(m * n_out);
            for (i, &r) in reuse.iter().enumerate() {
                match (r, kept[i]) {
                    (true, Some((a, row))) => {
                        out.extend_from_slice(&a.layers[l].1[row * n_out..(row + 1) * n_out])
                    }
                    _ => out.extend_from_slice(computed.next().unwrap_or_default()),
                }
            }
            out
        };
        if last {
            return Ok((acts, h));
        }
        acts.push(h);
    }
    // No layers: the output is the input.
    Ok((acts, x.to_vec()))
}

/// The numbers of an `f32` storage.
pub(super) fn f32s(s: &CpuStorage) -> Result<&[f32]> {
    match s {
        CpuStorage::F32(v) => Ok(v),
        _ => Err(candle_core::Error::Msg("a layer's input is not f32".into()).into()),
    }
}

/// Layer `layer` on the rows `todo` of `x`, on kernel `class` (`Small` or `Packed`): with rows
/// of zeros added when too few rows would run on the small kernels, in groups when too many
/// would run on the packed one.
fn rows_on(
    class: Kernel,
    x: &[f32],
    todo: &[usize],
    (w, n_in, n_out): LayerRef,
    b: &[f32],
    last: bool,
) -> Result<Vec<f32>> {
    let gather = |ids: &[usize], pad: usize| {
        let mut g = Vec::with_capacity((ids.len() + pad) * n_in);
        for &i in ids {
            g.extend_from_slice(&x[i * n_in..(i + 1) * n_in]);
        }
        g.resize((ids.len() + pad) * n_in, 0.0);
        g
    };
    let mismatch =
        || candle_core::Error::Msg("a layer's rows cannot run on the kernel of their batch".into());
    let mut out = Vec::with_capacity(todo.len() * n_out);
    if class == Kernel::Packed {
        let m = todo.len().max(256 / n_out.max(1) + 1);
        if kernel(m, n_out, n_in) != class {
            return Err(mismatch().into());
        }
        let y = layer_forward(&gather(todo, m - todo.len()), m, (w, n_in, n_out), b, last)?;
        out.extend_from_slice(&y[..todo.len() * n_out]);
    } else {
        for group in todo.chunks((256 / n_out.max(1)).max(1)) {
            if kernel(group.len(), n_out, n_in) != class {
                return Err(mismatch().into());
            }
            out.extend(layer_forward(&gather(group, 0), group.len(), (w, n_in, n_out), b, last)?);
        }
    }
    Ok(out)
}

/// The backward pass through the layers, from `g` (the loss's gradient at the last layer's
/// output, `[m × out]`), as candle's backprop does it; returns `[W, b]` per layer, in order,
/// and with `input` the gradient at the first layer's input (`0 + g·W`, `[m × in]`).
///
/// Per layer (`u = a·Wᵀ + b`, `a' = tanh(u)`): the bias gradient is `Σ_rows g` (rows in order);
/// the product's gradients are `aᵀ·g` (then transposed into `W`'s shape) and `g·W`; through the
/// tanh `0 − g·(a'² − 1)`.
pub(super) fn backward(
    ls: &[Layer],
    acts: &[Vec<f32>],
    mut g: Vec<f32>,
    m: usize,
    input: bool,
) -> Result<(Vec<Slot>, Option<Vec<f32>>)> {
    let mut out = vec![Vec::new(); 2 * ls.len()];
    // Reused from layer to layer: `(Wᵀ)`'s gradient and the gradient at the layer's input.
    let (mut gwt, mut ga) = (Vec::new(), Vec::new());
    for (l, (w, _, n_in, n_out)) in ls.iter().enumerate().rev() {
        let (k, n) = (*n_in, *n_out);
        let mut gb = vec![0.0f32; n];
        for row in g.chunks_exact(n) {
            for (s, &x) in gb.iter_mut().zip(row) {
                *s += x;
            }
        }
        // (Wᵀ)'s gradient `aᵀ · g`, `[k × n]`, with `aᵀ` the strided view of `a`; candle adds
        // it to a zero gradient (so a −0 becomes +0) and transposes it into `W`'s shape.
        matmul(&mut gwt, &acts[l], transposed(k, m), &g, rows(m, n), (k, n, m))?;
        let mut gw = Vec::with_capacity(n * k);
        for j in 0..n {
            gw.extend(gwt.chunks_exact(n).take(k).map(|row| 0.0 + row[j]));
        }
        out[2 * l] = gw;
        out[2 * l + 1] = gb;
        if l > 0 {
            matmul(&mut ga, &g, rows(m, n), f32s(&w.rows)?, rows(n, k), (m, k, n))?;
            for (x, &a) in ga.iter_mut().zip(&acts[l]) {
                // candle: `0 − g·(a² − 1)`, the `− 1` an affine `a²·1 + (−1)` (the same number).
                *x = 0.0 - *x * (a * a - 1.0);
            }
            std::mem::swap(&mut g, &mut ga);
        } else if input {
            matmul(&mut ga, &g, rows(m, n), f32s(&w.rows)?, rows(n, k), (m, k, n))?;
            // Added to the input's zero gradient: a −0 becomes +0.
            for x in &mut ga {
                *x += 0.0;
            }
        }
    }
    let slots = out.into_iter().enumerate().map(|(i, data)| Slot { data, is_weight: i % 2 == 0 });
    Ok((slots.collect(), input.then_some(ga)))
}

/// The gradients of a network the loss does not depend on: zeros, as `Group::grads` gives them.
pub(super) fn zero_grads(ls: &[Layer]) -> Vec<Slot> {
    ls.iter()
        .flat_map(|(_, bias, n_in, n_out)| {
            [
                Slot { data: vec![0.0; n_in * n_out], is_weight: true },
                Slot { data: vec![0.0; bias.len()], is_weight: false },
            ]
        })
        .collect()
}

/// `Σ xs` from left to right, from zero: candle's sum over a contiguous last dimension.
pub(super) fn sum(xs: &[f32]) -> f32 {
    let mut s = 0.0f32;
    for &x in xs {
        s += x;
    }
    s
}

/// candle's `mean_all`: the sum times `1/n` (an affine op, in `f32`).
pub(super) fn mean(xs: &[f32]) -> f32 {
    sum(xs) * (1.0 / xs.len() as f64) as f32 + 0.0
}

/// The actor-critic loss `−(A · log π(a|s)).mean() − ent_coef · H + vf_coef · (R − V)²` and its
/// gradients, the loss's own gradient being `seed` (1 alone, `λ` under the ICM's joint loss),
/// as `losses` gives them, number for number. `kept` holds, per row (or none), the acting
/// forward's outputs for that row's observation.
pub(super) fn ac_losses(
    actor: &Mlp,
    critic: &Mlp,
    b: &Batch,
    c: LossCoefs,
    kept: &[Option<&RowActs>],
    seed: f32,
) -> Result<(f32, f32, f32, Vec<Slot>)> {
    let (m, na) = (b.n, b.n_actions);
    let inv_m = (1.0 / m as f64) as f32;
    let (a_generation, c_generation) = (actor.generation(), critic.generation());
    let al = actor.numbers()?;
    let cl = critic.numbers()?;
    let x = &b.obs[..m * b.obs_dim];

    // Actor forward: logits, log-softmax, with the intermediates the backward needs.
    let of = |net: usize, generation: u64| -> Vec<Option<(&NetActs, usize)>> {
        kept.iter().map(|r| r.and_then(|r| r.of(net, generation))).collect()
    };
    let (a_acts, out) = forward_trace(&al, x, m, &of(0, a_generation))?;
    let logits: Vec<f32> = out.iter().zip(b.mask_add).map(|(o, k)| o + k).collect();
    let ls = LogSoftmax::new(&logits, na);
    let lp = &ls.lp;
    let acts_of = |i: usize| i * na + b.actions[i] as usize;
    let pa: Vec<f32> = (0..m).map(|i| lp[acts_of(i)] * b.advantages[i]).collect();
    let policy = -mean(&pa);
    let e2: Vec<f32> = lp.iter().map(|v| v.exp()).collect();
    let p: Vec<f32> = e2.iter().zip(lp).map(|(a, l)| a * l).collect();
    let rowsum: Vec<f32> = p.chunks_exact(na).map(sum).collect();
    let entropy = -mean(&rowsum);

    // Critic forward and the value loss.
    let (c_acts, value) = forward_trace(&cl, x, m, &of(1, c_generation))?;
    let dv: Vec<f32> = value.iter().zip(b.returns).map(|(v, r)| v - r).collect();
    let sq: Vec<f32> = dv.iter().map(|d| d * d).collect();
    let value_loss = mean(&sq);

    // Backward. A coefficient of 0 cuts its branch out of candle's graph: no gradient at all.
    let mut grads = Vec::new();
    // `seed` arrives at `ac = (policy − ent_coef·H) + vf_coef·V` and at each of its two terms
    // (`0 + seed`), then at `policy` (`0 + ·`) and at `ent_coef·H` (`0 − ·`).
    let g_terms = 0.0 + seed;
    // Through policy's neg and its mean (· 1/m).
    let g_policy_mean = 0.0 + ((0.0 - (0.0 + g_terms)) * inv_m + 0.0);
    let mut g_lp = vec![0.0f32; m * na];
    if c.ent_coef != 0.0 {
        // ∂/∂entropy = −seed·ent_coef; through its neg and mean: seed·ent_coef/m per row.
        let g_entropy = 0.0 + ((0.0 - g_terms) * c.ent_coef + 0.0);
        let g_rowsum = (0.0 - g_entropy) * inv_m + 0.0;
        // P = exp(lp)·lp: its rhs first, then the exp.
        for ((g, &a), &l) in g_lp.iter_mut().zip(&e2).zip(lp) {
            let g_e2 = 0.0 + g_rowsum * l;
            *g = (0.0 + g_rowsum * a) + g_e2 * a;
        }
    }
    for (i, &adv) in b.advantages[..m].iter().enumerate() {
        g_lp[acts_of(i)] += g_policy_mean * adv;
    }
    let g_logits = ls.backward(&logits, &g_lp);
    grads.extend(backward(&al, &a_acts, g_logits, m, false)?.0);
    if c.vf_coef != 0.0 {
        let g_sq = 0.0 + ((0.0 + (g_terms * c.vf_coef + 0.0)) * inv_m + 0.0);
        let g_value: Vec<f32> = dv.iter().map(|d| 0.0 + (d * g_sq * 2.0 + 0.0)).collect();
        grads.extend(backward(&cl, &c_acts, g_value, m, false)?.0);
    } else {
        grads.extend(zero_grads(&cl));
    }
    Ok((policy, value_loss, entropy, grads))
}

/// A network whose sizes are checked to fit, once: every layer's weights hold `in × out`
/// numbers and its bias `out`, and every layer reads what the one before gives. So its forward
/// pass cannot fail: a policy acts on it without an error to handle. Its numbers are
/// `forward_rows`' to the bit: the same products on the same kernels, the same operations.
#[derive(Clone, Debug)]
pub struct Shaped {
    layers: Vec<ShapedLayer>,
}

/// One layer of a [`Shaped`] network: `[out × in]` row-major weights, their transpose, the bias.
#[derive(Clone, Debug)]
struct ShapedLayer {
    rows: Vec<f32>,
    cols: Vec<f32>,
    bias: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// What does not fit in a network's sizes ([`Shaped::new`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ShapeError {
    /// The network has no layers.
    NoLayers,
    /// Layer `layer`'s numbers are not `n_in × n_out` weights and `n_out` biases.
    Sizes { layer: usize, n_in: usize, n_out: usize, weights: usize, biases: usize },
    /// Layer `layer` reads `reads` inputs where the layer before gives `gives`.
    Chain { layer: usize, reads: usize, gives: usize },
}

impl std::fmt::Display for ShapeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            ShapeError::NoLayers => write!(f, "has no layers"),
            ShapeError::Sizes { layer, n_in, n_out, weights, biases } => write!(
                f,
                "layer {layer} holds {weights} weights and {biases} biases; {n_in} inputs and {n_out} outputs need {} and {n_out}",
                n_in * n_out
            ),
            ShapeError::Chain { layer, reads, gives } => {
                write!(f, "layer {layer} reads {reads} inputs; layer {} gives {gives}", layer - 1)
            }
        }
    }
}

impl Shaped {
    /// The network of `p`, or the first thing in its sizes that does not fit.
    pub fn new(p: &MlpParams) -> std::result::Result<Shaped, ShapeError> {
        if p.layers.is_empty() {
            return Err(ShapeError::NoLayers);
        }
        let mut layers: Vec<ShapedLayer> = Vec::with_capacity(p.layers.len());
        for (layer, (w, b, n_in, n_out)) in p.layers.iter().enumerate() {
            let (n_in, n_out) = (*n_in, *n_out);
            if n_in.checked_mul(n_out) != Some(w.len()) || b.len() != n_out {
                return Err(ShapeError::Sizes { layer, n_in, n_out, weights: w.len(), biases: b.len() });
            }
            if let Some(before) = layers.last().filter(|l| l.n_out != n_in) {
                return Err(ShapeError::Chain { layer, reads: n_in, gives: before.n_out });
            }
            let cols = transpose(w, n_in, n_out);
            layers.push(ShapedLayer { rows: w.clone(), cols, bias: b.clone(), n_in, n_out });
        }
        Ok(Shaped { layers })
    }

    /// The number of inputs of a row.
    pub fn inputs(&self) -> usize {
        self.layers[0].n_in
    }

    /// The number of outputs of a row.
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].n_out
    }

    /// The outputs (`[m × outputs]`) for `m` rows of `x`, which must hold `m · inputs()`
    /// numbers (more or fewer is the caller's bug, and panics as indexing out of a slice does).
    pub fn forward(&self, x: &[f32], m: usize) -> Vec<f32> {
        assert_eq!(Some(x.len()), m.checked_mul(self.inputs()), "{m} rows of {} inputs", self.inputs());
        let mut h = x.to_vec();
        // Two buffers in turn: a layer's input and its output.
        let mut next = Vec::new();
        for (i, l) in self.layers.iter().enumerate() {
            let (w, strides) = operand(m, l.n_in, l.n_out, &l.rows, &l.cols);
            // Fits: `h` holds `m · n_in` numbers (the input, or the layer before's `m · n_out`
            // with `n_out` this layer's `n_in`), `w` holds `n_in · n_out`.
            product(&mut next, &h, rows(m, l.n_in), w, strides, (m, l.n_out, l.n_in));
            finish_layer(&mut next, &l.bias, i + 1 == self.layers.len());
            std::mem::swap(&mut h, &mut next);
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `matmul` gives candle's CPU product (`BackendStorage::matmul`, which `Tensor::matmul`
    /// runs) to the bit, on the four stride patterns used here, the layer sizes of the shipped
    /// configs and around them, and batches of 1 to 72 rows: the small-product kernels, the
    /// packed one and the shapes that take other paths (a depth of 2 or less, one row or column).
    #[test]
    fn gemm_is_candles_product_to_the_bit() {
        use candle_core::backend::BackendStorage;
        use candle_core::{Layout, Shape};
        let mut rng = rmc_engine::rng::stream(5, "test/gemm");
        let mut unit = move || 4.0 * rmc_engine::rng::unit_f64(&mut rng) as f32 - 2.0;
        let layout =
            |r: usize, c: usize, (rs, cs): (usize, usize)| Layout::new(Shape::from((r, c)), vec![rs, cs], 0);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut kinds = std::collections::BTreeSet::new();
        let mut dst = Vec::new();
        let mut checked = 0;
        for a in [3usize, 5, 11, 23, 29, 37, 41, 52, 64] {
            for b in [1usize, 2, 3, 5, 6, 7, 9, 13, 17, 25, 32, 33, 64] {
                for m in 1..=72usize {
                    // (m, n, k) and the operands' strides: the forward on the packed kernel
                    // (`W`'s transpose stored), on the others (`W` read transposed), and the
                    // backward's `aᵀ · g` and `g · W`.
                    let cases = [
                        ((m, b, a), rows(m, a), rows(a, b)),
                        ((m, b, a), rows(m, a), transposed(a, b)),
                        ((a, b, m), transposed(a, m), rows(m, b)),
                        ((m, a, b), rows(m, b), rows(b, a)),
                    ];
                    for ((mm, n, k), lhs_s, rhs_s) in cases {
                        let lhs: Vec<f32> = (0..mm * k).map(|_| unit()).collect();
                        let rhs: Vec<f32> = (0..k * n).map(|_| unit()).collect();
                        let want = CpuStorage::F32(lhs.clone())
                            .matmul(
                                &CpuStorage::F32(rhs.clone()),
                                (1, mm, n, k),
                                &layout(mm, k, lhs_s),
                                &layout(k, n, rhs_s),
                            )
                            .unwrap();
                        // A reused buffer holding other numbers (and NaNs) first.
                        dst.clear();
                        dst.resize(2 * mm * n + 1, f32::NAN);
                        matmul(&mut dst, &lhs, lhs_s, &rhs, rhs_s, (mm, n, k)).unwrap();
                        assert_eq!(
                            bits(&dst),
                            bits(f32s(&want).unwrap()),
                            "[{mm} × {k}] · [{k} × {n}], {lhs_s:?} {rhs_s:?}"
                        );
                        kinds.insert(format!("{:?}", kernel(mm, n, k)));
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, 4 * 9 * 13 * 72);
        assert_eq!(kinds.len(), 3, "{kinds:?}");
    }

    /// An operand too short for its strides is an error, not a read past its end.
    #[test]
    fn a_product_past_its_operands_is_an_error() {
        let mut dst = Vec::new();
        let err = matmul(&mut dst, &[1.0; 5], rows(2, 3), &[1.0; 6], rows(3, 2), (2, 2, 3)).unwrap_err();
        let source = std::error::Error::source(&err).map(ToString::to_string).unwrap_or_default();
        assert!(source.contains("[2 × 3] · [3 × 2] reads past its operands (5 and 6 numbers)"), "{source}");
        matmul(&mut dst, &[1.0; 6], rows(2, 3), &[1.0; 6], rows(3, 2), (2, 2, 3)).unwrap();
        assert_eq!(dst, [3.0; 4]);
    }

    /// A network's sizes are checked once, and the first thing that does not fit is named.
    #[test]
    fn shapes_that_do_not_fit_are_named() {
        let layer = |n_in: usize, n_out: usize| (vec![0.5; n_in * n_out], vec![0.0; n_out], n_in, n_out);
        let net = |layers| MlpParams { layers };
        let ok = Shaped::new(&net(vec![layer(3, 4), layer(4, 2)])).unwrap();
        assert_eq!((ok.inputs(), ok.outputs()), (3, 2));
        assert_eq!(ok.forward(&[1.0; 6], 2).len(), 4);
        assert_eq!(Shaped::new(&net(vec![])).unwrap_err(), ShapeError::NoLayers);
        let mut short = layer(3, 4);
        short.0.pop();
        let e = Shaped::new(&net(vec![layer(2, 3), short])).unwrap_err();
        assert_eq!(e, ShapeError::Sizes { layer: 1, n_in: 3, n_out: 4, weights: 11, biases: 4 });
        assert_eq!(
            e.to_string(),
            "layer 1 holds 11 weights and 4 biases; 3 inputs and 4 outputs need 12 and 4"
        );
        let mut no_bias = layer(3, 4);
        no_bias.1.pop();
        let e = Shaped::new(&net(vec![no_bias])).unwrap_err();
        assert_eq!(e, ShapeError::Sizes { layer: 0, n_in: 3, n_out: 4, weights: 12, biases: 3 });
        let e = Shaped::new(&net(vec![layer(3, 4), layer(4, 5), layer(6, 1)])).unwrap_err();
        assert_eq!(e, ShapeError::Chain { layer: 2, reads: 6, gives: 5 });
        assert_eq!(e.to_string(), "layer 2 reads 6 inputs; layer 1 gives 5");
    }

    /// The update takes a row's layer output from the acting call exactly where the kernels
    /// agree: marked (NaN) kept outputs show which ones it took.
    #[test]
    fn kept_rows_are_taken_where_the_kernels_agree() {
        let mut init = rmc_engine::rng::stream(1, "test/init");
        let net = Mlp::new(&[11, 64, 64, 9], 0.5, &mut init).unwrap();
        let x: Vec<f32> = (0..8 * 11).map(|i| (i % 7) as f32 * 0.3 - 0.9).collect();
        let (_, acted) = forward_rows_kept(&net, &x, 8).unwrap();
        // Acting on 8 rows: the hidden layers on the packed kernel, the last (8 × 9) on the small.
        let kinds: Vec<Kernel> = acted.layers.iter().map(|(k, _)| *k).collect();
        assert_eq!(kinds, [Kernel::Packed, Kernel::Packed, Kernel::Small]);
        let marked = NetActs {
            generation: acted.generation,
            layers: acted.layers.iter().map(|(k, v)| (*k, vec![f32::NAN; v.len()])).collect(),
        };
        // A batch of 40: the 8 rows five times; rows 0..8 kept, the others not.
        let batch: Vec<f32> = x.iter().copied().cycle().take(40 * 11).collect();
        let kept: Vec<Option<(&NetActs, usize)>> = (0..40).map(|i| (i < 8).then_some((&marked, i))).collect();
        let ls = net.numbers().unwrap();
        let (acts, out) = forward_trace(&ls, &batch, 40, &kept).unwrap();
        let nan_rows =
            |v: &[f32], n: usize| (0..v.len() / n).filter(|&i| v[i * n].is_nan()).collect::<Vec<_>>();
        let acts: Vec<&[f32]> = acts.iter().map(Vec::as_slice).collect();
        // Both hidden layers' outputs come from the kept rows (packed in the batch too); the last
        // layer runs on the packed kernel in a batch of 40 and is computed, from those NaNs.
        assert_eq!(nan_rows(acts[1], 64), (0..8).collect::<Vec<_>>());
        assert_eq!(nan_rows(acts[2], 64), (0..8).collect::<Vec<_>>());
        assert_eq!(nan_rows(&out, 9), (0..8).collect::<Vec<_>>());
        // The rows computed are the fresh forward's, to the bit.
        let (fresh_acts, fresh) = forward_trace(&ls, &batch, 40, &[]).unwrap();
        let fresh_acts: Vec<&[f32]> = fresh_acts.iter().map(Vec::as_slice).collect();
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&out[8 * 9..]), bits(&fresh[8 * 9..]));
        assert_eq!(bits(&acts[2][8 * 64..]), bits(&fresh_acts[2][8 * 64..]));
        // Kept rows of an older generation are not taken.
        let old = NetActs { generation: acted.generation + 1, layers: marked.layers.clone() };
        let row = RowActs::rows(Acts::new(old, NetActs { generation: 0, layers: Vec::new() }), 1);
        assert!(row[0].of(0, net.generation()).is_none());
    }
}
