//! The layers' numeric kernels, in channel-major `(C, N, H, W)` layout.
//!
//! Candle's CPU convolution backward pass goes through a direct (non-GEMM) transposed
//! convolution and a convolution whose kernel is the whole output plane, and its max-pool has
//! no backward pass for overlapping windows; batch norm and elementwise ops built from Candle's
//! ops run single-threaded, one full-size temporary per op. For `ResNet` training that is one to
//! two orders of magnitude slower than PyTorch. So on the CPU every layer here is a Candle
//! custom op with its own backward pass, written in safe Rust and parallel with rayon:
//!
//! * convolution = one custom op: `im2col` then one GEMM (Candle's CPU matmul, multi-threaded)
//!   `W[Cout, Cin·kh·kw] @ cols[Cin·kh·kw, N·OH·OW]`; its backward is two more GEMMs and
//!   `col2im`, the input's skipped when the input needs no gradient. In `(C, N, H, W)` layout
//!   the product *is* the next activation, no transpose needed, and a 1×1 stride-1
//!   convolution needs no `im2col` at all (most of ResNet-50);
//! * batch norm (+ optional `ReLU`) fused, per channel over a contiguous `N·H·W` run;
//! * residual add + `ReLU` fused; 3×3/2 max-pool with argmax backward.
//!
//! [`Kernels::Reference`] computes the same functions from Candle's own ops: it runs on any
//! device (the `cuda` feature uses it) and is what the tests check the custom kernels against,
//! values and gradients.

use std::sync::{Arc, Mutex};

use candle_core::backend::BackendStorage;
use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Storage, Tensor,
    bail,
};
use rayon::prelude::*;

/// Which implementation of the layer kernels a model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// The custom CPU ops of this module (fast; CPU only).
    #[default]
    Fused,
    /// Compositions of Candle's built-in ops (any device; slow backward on the CPU).
    Reference,
}

impl Kernels {
    /// The fast kernels on the CPU, the reference ones elsewhere.
    pub fn for_device(device: &candle_core::Device) -> Kernels {
        if device.is_cpu() {
            Kernels::Fused
        } else {
            Kernels::Reference
        }
    }
}

/// The f32 data of a contiguous CPU storage.
fn cpu_slice<'a>(s: &'a CpuStorage, l: &Layout, op: &'static str) -> Result<&'a [f32]> {
    if !l.is_contiguous() {
        bail!("{op}: input must be contiguous");
    }
    let data = s.as_slice::<f32>()?;
    let start = l.start_offset();
    Ok(&data[start..start + l.shape().elem_count()])
}

/// Runs `f` on the f32 data of a tensor (made contiguous first).
fn with_data<R>(t: &Tensor, op: &'static str, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(s) => Ok(f(cpu_slice(s, layout, op)?)),
        _ => bail!("{op}: the fused kernels run on the CPU only"),
    }
}

fn tensor(data: Vec<f32>, shape: impl Into<Shape>, like: &Tensor) -> Result<Tensor> {
    Tensor::from_vec(data, shape, like.device())
}

// ---------------------------------------------------------------------------------------------
// Convolution.

/// Geometry of a 2-D convolution (or pooling window) over a `(C, N, H, W)` input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    pub c: usize,
    pub n: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub oh: usize,
    pub ow: usize,
}

impl ConvGeom {
    /// A square `k × k` window.
    pub fn new(
        c: usize,
        n: usize,
        h: usize,
        w: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Self {
        let oh = (h + 2 * pad - k) / stride + 1;
        let ow = (w + 2 * pad - k) / stride + 1;
        ConvGeom {
            c,
            n,
            h,
            w,
            k,
            stride,
            pad,
            oh,
            ow,
        }
    }

    /// Output positions per row of the column matrix, `N·OH·OW`.
    fn cols(&self) -> usize {
        self.n * self.oh * self.ow
    }

    /// For kernel offset `kx`, the output columns `ox` whose input column is inside the image.
    fn valid_ox(&self, kx: usize) -> (usize, usize) {
        // ix = ox·s + kx − pad ∈ [0, w)
        let lo = if kx >= self.pad {
            0
        } else {
            (self.pad - kx).div_ceil(self.stride)
        };
        let hi = if self.w + self.pad > kx {
            ((self.w + self.pad - kx - 1) / self.stride + 1).min(self.ow)
        } else {
            0
        };
        (lo, hi.max(lo))
    }
}

/// The column matrix `[C·k·k, N·OH·OW]` of `x` (`(C, N, H, W)`), row `c·k² + ky·k + kx`.
fn im2col(g: &ConvGeom, x: &[f32]) -> Vec<f32> {
    let g = *g;
    let cols = g.cols();
    let kk = g.k * g.k;
    let mut out = vec![0f32; g.c * kk * cols];
    out.par_chunks_mut(cols).enumerate().for_each(|(r, row)| {
        let (c, ky, kx) = (r / kk, (r / g.k) % g.k, r % g.k);
        let (lo, hi) = g.valid_ox(kx);
        for b in 0..g.n {
            let plane = &x[(c * g.n + b) * g.h * g.w..][..g.h * g.w];
            for oy in 0..g.oh {
                let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                if iy < 0 || iy >= g.h as isize {
                    continue;
                }
                let src = &plane[iy as usize * g.w..][..g.w];
                let dst = &mut row[(b * g.oh + oy) * g.ow..][..g.ow];
                if g.stride == 1 {
                    let ix0 = lo + kx - g.pad;
                    dst[lo..hi].copy_from_slice(&src[ix0..ix0 + (hi - lo)]);
                } else {
                    for (ox, d) in dst.iter_mut().enumerate().take(hi).skip(lo) {
                        *d = src[ox * g.stride + kx - g.pad];
                    }
                }
            }
        }
    });
    out
}

/// The adjoint of [`im2col`]: sums column entries back into a `(C, N, H, W)` image.
struct Col2Im(ConvGeom);

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "grasp-col2im"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols_data = cpu_slice(s, l, self.name())?;
        let cols = g.cols();
        let kk = g.k * g.k;
        let plane_len = g.n * g.h * g.w;
        let mut out = vec![0f32; g.c * plane_len];
        out.par_chunks_mut(plane_len)
            .enumerate()
            .for_each(|(c, img)| {
                for ky in 0..g.k {
                    for kx in 0..g.k {
                        let row = &cols_data[(c * kk + ky * g.k + kx) * cols..][..cols];
                        let (lo, hi) = g.valid_ox(kx);
                        for b in 0..g.n {
                            for oy in 0..g.oh {
                                let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                                if iy < 0 || iy >= g.h as isize {
                                    continue;
                                }
                                let dst = &mut img[(b * g.h + iy as usize) * g.w..][..g.w];
                                let src = &row[(b * g.oh + oy) * g.ow..][..g.ow];
                                for ox in lo..hi {
                                    dst[ox * g.stride + kx - g.pad] += src[ox];
                                }
                            }
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((g.c, g.n, g.h, g.w))))
    }
}

/// Convolution as one op: `im2col` and the GEMM forward; in the backward pass the two GEMMs
/// and `col2im`. So the column matrix (9× the input for a 3×3 kernel, 49× for the 7×7 stem)
/// is never a graph node: Candle's backward pass gives every node's gradient a zero tensor to
/// add into, and computes both products of a matmul even when one side needs no gradient
/// (the stem's input image). For `ResNet-50` that was about 1.8 GB of column-matrix gradients
/// zeroed, added and freed every step, and a 7.5 GFLOP product nobody used.
struct Conv2dOp {
    g: ConvGeom,
    cout: usize,
    /// The forward pass's column matrix, kept for the weight gradient when a backward pass
    /// may follow (`None` for a 1×1 stride-1 convolution, whose column matrix is `x`).
    cols: Mutex<Option<Vec<f32>>>,
    keep_cols: bool,
}

impl Conv2dOp {
    fn pointwise(&self) -> bool {
        self.g.k == 1 && self.g.stride == 1 && self.g.pad == 0
    }

    fn kdim(&self) -> usize {
        self.g.c * self.g.k * self.g.k
    }
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "grasp-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        if !l1.is_contiguous() || !l2.is_contiguous() {
            bail!("{}: inputs must be contiguous", self.name());
        }
        let (kdim, ncols) = (self.kdim(), g.cols());
        let w_layout = Layout::contiguous_with_offset((self.cout, kdim), l2.start_offset());
        let bmnk = (1, self.cout, ncols, kdim);
        let out = if self.pointwise() {
            let x_layout = Layout::contiguous_with_offset((kdim, ncols), l1.start_offset());
            s2.matmul(s1, bmnk, &w_layout, &x_layout)?
        } else {
            let cols = CpuStorage::F32(im2col(&g, cpu_slice(s1, l1, self.name())?));
            let out = s2.matmul(&cols, bmnk, &w_layout, &Layout::contiguous((kdim, ncols)))?;
            if self.keep_cols
                && let CpuStorage::F32(v) = cols
            {
                *self.cols.lock().expect("conv stash") = Some(v);
            }
            out
        };
        Ok((out, Shape::from((self.cout, g.n, g.oh, g.ow))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = self.g;
        let (kdim, ncols) = (self.kdim(), g.cols());
        let grad = grad.detach().contiguous()?.reshape((self.cout, ncols))?;
        // The stem's input (the image batch) needs no gradient.
        let needs_grad_x = x.track_op();
        let x = x.detach();
        let cols = if self.pointwise() {
            x.reshape((kdim, ncols))?
        } else {
            let kept = self.cols.lock().expect("conv stash").take();
            let v = match kept {
                Some(v) => v,
                // A second backward pass over the same graph: recompute.
                None => with_data(&x, self.name(), |d| im2col(&g, d))?,
            };
            Tensor::from_vec(v, (kdim, ncols), x.device())?
        };
        let grad_w = grad.matmul(&cols.t()?)?.reshape(w.shape())?;
        drop(cols);
        let grad_x = if needs_grad_x {
            let grad_cols = w.detach().reshape((self.cout, kdim))?.t()?.matmul(&grad)?;
            Some(if self.pointwise() {
                grad_cols.reshape((g.c, g.n, g.h, g.w))?
            } else {
                grad_cols.apply_op1_no_bwd(&Col2Im(g))?
            })
        } else {
            None
        };
        Ok((grad_x, Some(grad_w)))
    }
}

/// 2-D convolution without bias: `x` is `(Cin, N, H, W)`, `w` is `(Cout, Cin, k, k)`
/// (PyTorch's layout); the result is `(Cout, N, OH, OW)`.
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    pad: usize,
    kernels: Kernels,
) -> Result<Tensor> {
    let (c, n, h, wd) = x.dims4()?;
    let (cout, cin, k, k2) = w.dims4()?;
    if cin != c || k != k2 {
        bail!("conv2d: input has {c} channels, kernel is {cout}×{cin}×{k}×{k2}");
    }
    match kernels {
        Kernels::Reference => x
            .transpose(0, 1)?
            .contiguous()?
            .conv2d(w, pad, stride, 1, 1)?
            .transpose(0, 1)?
            .contiguous(),
        Kernels::Fused => {
            let op = Conv2dOp {
                g: ConvGeom::new(c, n, h, wd, k, stride, pad),
                cout,
                cols: Mutex::new(None),
                keep_cols: x.track_op() || w.track_op(),
            };
            x.contiguous()?.apply_op2(&w.contiguous()?, op)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Batch norm.

/// Per-channel statistics of one batch-norm call.
#[derive(Debug, Clone, Default)]
pub struct BnStats {
    /// Mean used for normalising (batch mean in training, running mean otherwise).
    pub mean: Vec<f32>,
    /// Biased variance used for normalising.
    pub var: Vec<f32>,
    /// Elements per channel, `N·H·W`.
    pub count: usize,
}

type Stash = Arc<Mutex<Option<BnStats>>>;

struct BatchNormOp {
    /// Normalise with the batch's statistics (training) or with `fixed` (evaluation).
    fixed: Option<(Vec<f32>, Vec<f32>)>,
    relu: bool,
    eps: f32,
    stash: Stash,
}

impl BatchNormOp {
    fn channels_of(l: &Layout) -> Result<(usize, usize)> {
        let dims = l.dims();
        if dims.is_empty() {
            bail!("batch norm: scalar input");
        }
        let c = dims[0];
        Ok((c, l.shape().elem_count() / c.max(1)))
    }
}

impl CustomOp3 for BatchNormOp {
    fn name(&self) -> &'static str {
        "grasp-batch-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_slice(s1, l1, self.name())?;
        let gamma = cpu_slice(s2, l2, self.name())?;
        let beta = cpu_slice(s3, l3, self.name())?;
        let (c, m) = Self::channels_of(l1)?;
        if gamma.len() != c || beta.len() != c {
            bail!(
                "batch norm: {c} channels but {} weights, {} biases",
                gamma.len(),
                beta.len()
            );
        }
        let mut out = vec![0f32; x.len()];
        let mut mean = vec![0f32; c];
        let mut var = vec![0f32; c];
        out.par_chunks_mut(m.max(1))
            .zip(mean.par_iter_mut().zip(var.par_iter_mut()))
            .enumerate()
            .for_each(|(ch, (y, (mu, v)))| {
                let xs = &x[ch * m..][..m];
                let (mu_c, var_c) = if let Some((rm, rv)) = &self.fixed {
                    (rm[ch], rv[ch])
                } else {
                    let mean = xs.iter().map(|&a| f64::from(a)).sum::<f64>() / m as f64;
                    let var = xs
                        .iter()
                        .map(|&a| (f64::from(a) - mean).powi(2))
                        .sum::<f64>()
                        / m as f64;
                    (mean as f32, var as f32)
                };
                *mu = mu_c;
                *v = var_c;
                let scale = gamma[ch] / (var_c + self.eps).sqrt();
                let shift = beta[ch] - mu_c * scale;
                if self.relu {
                    for (o, &a) in y.iter_mut().zip(xs) {
                        *o = (a * scale + shift).max(0.0);
                    }
                } else {
                    for (o, &a) in y.iter_mut().zip(xs) {
                        *o = a * scale + shift;
                    }
                }
            });
        *self.stash.lock().expect("stash lock") = Some(BnStats {
            mean,
            var,
            count: m,
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let stats = self
            .stash
            .lock()
            .expect("stash lock")
            .clone()
            .ok_or_else(|| candle_core::Error::Msg("batch norm: backward before forward".into()))?;
        let c = x.dim(0)?;
        let m = stats.count;
        let train = self.fixed.is_none();
        let gamma_v = gamma.to_vec1::<f32>()?;
        let eps = self.eps;
        let relu = self.relu;
        let (dx, dgamma, dbeta) = with_data(x, self.name(), |xs| {
            with_data(grad, self.name(), |gs| {
                with_data(res, self.name(), |ys| {
                    let mut dx = vec![0f32; xs.len()];
                    let mut dgamma = vec![0f32; c];
                    let mut dbeta = vec![0f32; c];
                    dx.par_chunks_mut(m.max(1))
                        .zip(dgamma.par_iter_mut().zip(dbeta.par_iter_mut()))
                        .enumerate()
                        .for_each(|(ch, (dxc, (dg, db)))| {
                            let xs = &xs[ch * m..][..m];
                            let gs = &gs[ch * m..][..m];
                            let ys = &ys[ch * m..][..m];
                            let mu = stats.mean[ch];
                            let invstd = 1.0 / (stats.var[ch] + eps).sqrt();
                            let (mut sum_g, mut sum_gx) = (0f64, 0f64);
                            for ((&g, &y), &x) in gs.iter().zip(ys).zip(xs) {
                                let g = if relu && y <= 0.0 { 0.0 } else { g };
                                sum_g += f64::from(g);
                                sum_gx += f64::from(g * (x - mu) * invstd);
                            }
                            *db = sum_g as f32;
                            *dg = sum_gx as f32;
                            let k = gamma_v[ch] * invstd;
                            let mean_g = (sum_g / m as f64) as f32;
                            let mean_gx = (sum_gx / m as f64) as f32;
                            for (((d, &g), &y), &x) in dxc.iter_mut().zip(gs).zip(ys).zip(xs) {
                                let g = if relu && y <= 0.0 { 0.0 } else { g };
                                *d = if train {
                                    k * (g - mean_g - (x - mu) * invstd * mean_gx)
                                } else {
                                    k * g
                                };
                            }
                        });
                    (dx, dgamma, dbeta)
                })
            })
        })???;
        Ok((
            Some(tensor(dx, x.shape().clone(), x)?),
            Some(tensor(dgamma, c, x)?),
            Some(tensor(dbeta, c, x)?),
        ))
    }
}

/// Batch norm over dim 0 of `x` (`(C, …)` layout), optionally followed by `ReLU`.
/// `fixed = None` normalises with the batch's statistics (training), `Some((mean, var))`
/// with the given ones. Returns the output and the statistics used.
pub fn batch_norm(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    fixed: Option<(Vec<f32>, Vec<f32>)>,
    eps: f64,
    relu: bool,
    kernels: Kernels,
) -> Result<(Tensor, BnStats)> {
    let c = x.dim(0)?;
    let m = x.elem_count() / c.max(1);
    match kernels {
        Kernels::Fused => {
            let stash: Stash = Arc::default();
            let op = BatchNormOp {
                fixed,
                relu,
                eps: eps as f32,
                stash: stash.clone(),
            };
            let y = x.contiguous()?.apply_op3(gamma, beta, op)?;
            let stats = stash
                .lock()
                .expect("stash lock")
                .clone()
                .unwrap_or_default();
            Ok((y, stats))
        }
        Kernels::Reference => {
            let shape = x.shape().clone();
            let flat = x.reshape((c, m))?;
            let (mean, var) = if let Some((rm, rv)) = fixed {
                (
                    Tensor::from_vec(rm, (c, 1), x.device())?,
                    Tensor::from_vec(rv, (c, 1), x.device())?,
                )
            } else {
                let mean = flat.mean_keepdim(1)?;
                let var = flat.broadcast_sub(&mean)?.sqr()?.mean_keepdim(1)?;
                (mean, var)
            };
            let stats = BnStats {
                mean: mean.flatten_all()?.to_vec1()?,
                var: var.flatten_all()?.to_vec1()?,
                count: m,
            };
            let xhat = flat
                .broadcast_sub(&mean)?
                .broadcast_div(&(var + eps)?.sqrt()?)?;
            let y = xhat
                .broadcast_mul(&gamma.reshape((c, 1))?)?
                .broadcast_add(&beta.reshape((c, 1))?)?;
            let y = if relu { y.relu()? } else { y };
            Ok((y.reshape(shape)?, stats))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Residual add + ReLU.

struct AddRelu;

impl CustomOp2 for AddRelu {
    fn name(&self) -> &'static str {
        "grasp-add-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let a = cpu_slice(s1, l1, self.name())?;
        let b = cpu_slice(s2, l2, self.name())?;
        if l1.shape() != l2.shape() {
            bail!(
                "add-relu: shapes {:?} and {:?} differ",
                l1.shape(),
                l2.shape()
            );
        }
        let mut out = vec![0f32; a.len()];
        out.par_chunks_mut(1 << 14)
            .zip(a.par_chunks(1 << 14).zip(b.par_chunks(1 << 14)))
            .for_each(|(o, (a, b))| {
                for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                    *o = (a + b).max(0.0);
                }
            });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        a: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = with_data(grad, self.name(), |gs| {
            with_data(res, self.name(), |ys| {
                let mut out = vec![0f32; gs.len()];
                out.par_chunks_mut(1 << 14)
                    .zip(gs.par_chunks(1 << 14).zip(ys.par_chunks(1 << 14)))
                    .for_each(|(o, (g, y))| {
                        for ((o, &g), &y) in o.iter_mut().zip(g).zip(y) {
                            *o = if y > 0.0 { g } else { 0.0 };
                        }
                    });
                out
            })
        })??;
        let g = tensor(g, a.shape().clone(), a)?;
        Ok((Some(g.clone()), Some(g)))
    }
}

/// `relu(a + b)`.
pub fn add_relu(a: &Tensor, b: &Tensor, kernels: Kernels) -> Result<Tensor> {
    match kernels {
        Kernels::Fused => a.contiguous()?.apply_op2(&b.contiguous()?, AddRelu),
        Kernels::Reference => (a + b)?.relu(),
    }
}

// ---------------------------------------------------------------------------------------------
// Max-pool.

struct MaxPool {
    g: ConvGeom,
    argmax: Arc<Mutex<Vec<u32>>>,
}

impl CustomOp1 for MaxPool {
    fn name(&self) -> &'static str {
        "grasp-max-pool"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        let x = cpu_slice(s, l, self.name())?;
        let planes = g.c * g.n;
        let (plane_in, plane_out) = (g.h * g.w, g.oh * g.ow);
        let mut out = vec![0f32; planes * plane_out];
        let mut arg = vec![0u32; planes * plane_out];
        out.par_chunks_mut(plane_out)
            .zip(arg.par_chunks_mut(plane_out))
            .enumerate()
            .for_each(|(p, (o, a))| {
                let xs = &x[p * plane_in..][..plane_in];
                for oy in 0..g.oh {
                    for ox in 0..g.ow {
                        let (mut best, mut at) = (f32::NEG_INFINITY, 0usize);
                        for ky in 0..g.k {
                            let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                            if iy < 0 || iy >= g.h as isize {
                                continue;
                            }
                            for kx in 0..g.k {
                                let ix = (ox * g.stride + kx) as isize - g.pad as isize;
                                if ix < 0 || ix >= g.w as isize {
                                    continue;
                                }
                                let i = iy as usize * g.w + ix as usize;
                                if xs[i] > best || (xs[i].is_nan() && !best.is_nan()) {
                                    best = xs[i];
                                    at = i;
                                }
                            }
                        }
                        o[oy * g.ow + ox] = best;
                        a[oy * g.ow + ox] = at as u32;
                    }
                }
            });
        *self.argmax.lock().expect("argmax lock") = arg;
        Ok((CpuStorage::F32(out), Shape::from((g.c, g.n, g.oh, g.ow))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let g = self.g;
        let argmax = self.argmax.lock().expect("argmax lock");
        let (plane_in, plane_out) = (g.h * g.w, g.oh * g.ow);
        let dx = with_data(grad, self.name(), |gs| {
            let mut dx = vec![0f32; g.c * g.n * plane_in];
            dx.par_chunks_mut(plane_in).enumerate().for_each(|(p, d)| {
                let gs = &gs[p * plane_out..][..plane_out];
                let at = &argmax[p * plane_out..][..plane_out];
                for (&gv, &i) in gs.iter().zip(at) {
                    d[i as usize] += gv;
                }
            });
            dx
        })?;
        Ok(Some(tensor(dx, arg.shape().clone(), arg)?))
    }
}

/// Max-pool with a `k × k` window, over the last two dims of a 4-D tensor; padding counts as
/// −∞ (the reference kernels pad with zeros, the same for the non-negative inputs `ResNet`
/// feeds it after a `ReLU`).
pub fn max_pool(
    x: &Tensor,
    k: usize,
    stride: usize,
    pad: usize,
    kernels: Kernels,
) -> Result<Tensor> {
    let (c, n, h, w) = x.dims4()?;
    let g = ConvGeom::new(c, n, h, w, k, stride, pad);
    match kernels {
        Kernels::Fused => x.contiguous()?.apply_op1(MaxPool {
            g,
            argmax: Arc::default(),
        }),
        Kernels::Reference => {
            // Window maxima from strided views: rows ky, ky+s, … via narrow + reshape.
            let extra_h = (g.oh * stride + k).saturating_sub(h + 2 * pad);
            let extra_w = (g.ow * stride + k).saturating_sub(w + 2 * pad);
            let xp =
                x.pad_with_zeros(2, pad, pad + extra_h)?
                    .pad_with_zeros(3, pad, pad + extra_w)?;
            let mut best: Option<Tensor> = None;
            for ky in 0..k {
                for kx in 0..k {
                    let v = xp
                        .narrow(2, ky, g.oh * stride)?
                        .narrow(3, kx, g.ow * stride)?
                        .contiguous()?
                        .reshape((c, n, g.oh, stride, g.ow, stride))?
                        .narrow(3, 0, 1)?
                        .narrow(5, 0, 1)?
                        .reshape((c, n, g.oh, g.ow))?;
                    best = Some(match best {
                        None => v,
                        Some(b) => b.maximum(&v)?,
                    });
                }
            }
            best.ok_or_else(|| candle_core::Error::Msg("max-pool: empty window".into()))
        }
    }
}

/// `(N, C, H, W)` ↔ `(C, N, H, W)` (the same permutation both ways), contiguous.
pub fn swap_nc(x: &Tensor) -> Result<Tensor> {
    x.transpose(0, 1)?.contiguous()
}

/// Global average pool of a `(C, N, H, W)` tensor to `(N, C)`.
pub fn global_avg_pool(x: &Tensor) -> Result<Tensor> {
    let (c, n, h, w) = x.dims4()?;
    x.reshape((c, n, h * w))?.mean(2)?.t()?.contiguous()
}

/// Checks that a tensor is f32 (the only dtype the kernels take).
pub fn ensure_f32(t: &Tensor, what: &str) -> Result<()> {
    if t.dtype() == DType::F32 {
        Ok(())
    } else {
        bail!("{what}: expected f32, got {:?}", t.dtype())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn rand(shape: &[usize], seed: u64) -> Tensor {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    /// Value and gradients of `f` under both kernel sets, for a weighted-sum loss.
    fn check(inputs: &[Tensor], f: impl Fn(&[Tensor], Kernels) -> Tensor, tol: f32) {
        let run = |k: Kernels| {
            let vars: Vec<Var> = inputs
                .iter()
                .map(|t| Var::from_tensor(&t.copy().unwrap()).unwrap())
                .collect();
            let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
            let y = f(&ts, k);
            let w = rand(y.dims(), 99);
            let loss = (&y * &w).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let gs: Vec<Tensor> = vars.iter().map(|v| grads.get(v).unwrap().clone()).collect();
            (y, gs)
        };
        let (y1, g1) = run(Kernels::Fused);
        let (y2, g2) = run(Kernels::Reference);
        assert!(max_diff(&y1, &y2) < tol, "value {}", max_diff(&y1, &y2));
        for (i, (a, b)) in g1.iter().zip(&g2).enumerate() {
            assert!(max_diff(a, b) < tol, "grad {i}: {}", max_diff(a, b));
        }
    }

    #[test]
    fn conv_matches_candle_values_and_gradients() {
        for (k, s, p, h) in [
            (3, 1, 1, 7),
            (3, 2, 1, 8),
            (7, 2, 3, 9),
            (1, 2, 0, 6),
            (1, 1, 0, 5),
        ] {
            // Width = height + 2: Candle's own conv2d backward (the reference) takes the output
            // padding of both axes from the height, wrong when their parities differ.
            let x = rand(&[3, 2, h, h + 2], 1);
            let w = rand(&[4, 3, k, k], 2);
            check(
                &[x, w],
                |t, kern| conv2d(&t[0], &t[1], s, p, kern).unwrap(),
                1e-4,
            );
        }
    }

    #[test]
    fn conv_of_a_constant_input_gives_the_weight_gradient_only() {
        // The stem: the image batch is no variable, so no input gradient is computed.
        let x = rand(&[3, 2, 9, 11], 1);
        let run = |k: Kernels| {
            let w = Var::from_tensor(&rand(&[4, 3, 7, 7], 2)).unwrap();
            let y = conv2d(&x, w.as_tensor(), 2, 3, k).unwrap();
            let loss = (&y * &rand(y.dims(), 99)).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            assert!(grads.get(&x).is_none());
            grads.get(&w).unwrap().clone()
        };
        let (a, b) = (run(Kernels::Fused), run(Kernels::Reference));
        assert!(max_diff(&a, &b) < 1e-4, "{}", max_diff(&a, &b));
        // A second backward pass over the same graph recomputes the column matrix.
        let w = Var::from_tensor(&rand(&[4, 3, 3, 3], 3)).unwrap();
        let y = conv2d(&x, w.as_tensor(), 1, 1, Kernels::Fused).unwrap();
        let loss = y.sum_all().unwrap();
        let g1 = loss.backward().unwrap().get(&w).unwrap().clone();
        let g2 = loss.backward().unwrap().get(&w).unwrap().clone();
        assert!(max_diff(&g1, &g2) < 1e-6);
    }

    #[test]
    fn batch_norm_matches_candle_train_and_eval() {
        let x = rand(&[3, 4, 5, 5], 3);
        let g = rand(&[3], 4);
        let b = rand(&[3], 5);
        for relu in [false, true] {
            check(
                &[x.clone(), g.clone(), b.clone()],
                |t, k| {
                    batch_norm(&t[0], &t[1], &t[2], None, 1e-5, relu, k)
                        .unwrap()
                        .0
                },
                1e-4,
            );
            let fixed = Some((vec![0.1, -0.2, 0.3], vec![0.5, 1.5, 2.0]));
            check(
                &[x.clone(), g.clone(), b.clone()],
                |t, k| {
                    batch_norm(&t[0], &t[1], &t[2], fixed.clone(), 1e-5, relu, k)
                        .unwrap()
                        .0
                },
                1e-4,
            );
        }
    }

    #[test]
    fn add_relu_and_max_pool_match_candle() {
        let a = rand(&[2, 3, 4, 4], 6);
        let b = rand(&[2, 3, 4, 4], 7);
        check(&[a, b], |t, k| add_relu(&t[0], &t[1], k).unwrap(), 1e-6);
        for h in [7, 8, 9] {
            // Non-negative input, as after a ReLU (the reference pads with zeros).
            let x = (rand(&[2, 3, h, h + 2], 8).abs().unwrap() + 0.01).unwrap();
            check(&[x], |t, k| max_pool(&t[0], 3, 2, 1, k).unwrap(), 1e-6);
        }
    }
}
