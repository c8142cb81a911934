//! Throughput benchmarks for `grasp bench train`, shaped like the PyTorch anchor
//! (`shared/anchors/bench_torch_train.py`): random `(N, 3, S, S)` inputs and random 5-vector
//! targets, MSE loss, SGD (lr 0.01, momentum 0.9, weight decay 1e-4); a step is forward +
//! loss + backward + update. Each figure is the median of `iters` timed runs after `warmup`.

use std::time::Instant;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::TrainError;
use crate::model::{Arch, Mode, ModelConfig, ResNet};
use crate::ops;
use crate::optim::{Optim, OptimizerConfig, OptimizerKind};

/// One benchmark's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFigure {
    pub arch: Arch,
    pub batch: usize,
    pub size: usize,
    /// Rayon threads (Candle's GEMM and our kernels use the global pool).
    pub threads: usize,
    pub median_s: f64,
    pub all_s: Vec<f64>,
    pub images_per_s: f64,
    /// Peak resident memory of the process so far (Linux `VmHWM`), MiB.
    pub peak_rss_mib: Option<f64>,
    /// Training only: median seconds of forward (+ loss), backward and optimiser update.
    pub phases_s: Option<[f64; 3]>,
}

impl std::fmt::Display for BenchFigure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} batch {} {}×{} threads {}: median {:.3} s, {:.2} images/s, peak RSS {}",
            self.arch,
            self.batch,
            self.size,
            self.size,
            self.threads,
            self.median_s,
            self.images_per_s,
            self.peak_rss_mib
                .map_or("?".into(), |m| format!("{m:.0} MiB"))
        )
    }
}

/// Peak resident set size of this process, MiB (Linux only).
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn random(shape: &[usize], seed: u64, device: &Device) -> candle_core::Result<Tensor> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, shape, device)
}

fn model_for(arch: Arch, size: usize) -> Result<ResNet, TrainError> {
    let cfg = ModelConfig {
        arch,
        image_size: size as u32,
        ..ModelConfig::default()
    };
    Ok(ResNet::new(&cfg, &crate::default_device(), 0)?)
}

fn figure(arch: Arch, batch: usize, size: usize, all_s: Vec<f64>) -> BenchFigure {
    let mut sorted = all_s.clone();
    sorted.sort_by(f64::total_cmp);
    let median_s = sorted[sorted.len() / 2];
    BenchFigure {
        arch,
        batch,
        size,
        threads: rayon::current_num_threads(),
        median_s,
        all_s,
        images_per_s: batch as f64 / median_s,
        peak_rss_mib: peak_rss_mib(),
        phases_s: None,
    }
}

/// Training throughput: `warmup` untimed steps, then `iters` timed steps.
pub fn bench_train(
    arch: Arch,
    batch: usize,
    size: usize,
    warmup: usize,
    iters: usize,
) -> Result<BenchFigure, TrainError> {
    let model = model_for(arch, size)?;
    let device = model.device().clone();
    // Built directly in (C, N, H, W): the layout the data loader produces.
    let x = random(&[3, batch, size, size], 1, &device)?;
    let y = random(&[batch, 5], 2, &device)?;
    let vars = model.trainable(false).into_iter().map(|(_, v)| v).collect();
    let mut opt = Optim::new(
        vars,
        &OptimizerConfig {
            kind: OptimizerKind::Sgd,
            lr: 0.01,
            momentum: 0.9,
            weight_decay: 1e-4,
            ..OptimizerConfig::default()
        },
    )?;
    let mut phases: Vec<[f64; 3]> = Vec::new();
    let mut step = |phases: &mut Vec<[f64; 3]>| -> Result<f64, TrainError> {
        let t = Instant::now();
        let out = model.forward_cnhw(&x, Mode::Train)?;
        let loss = (&out - &y)?.sqr()?.mean_all()?;
        let t_fwd = t.elapsed().as_secs_f64();
        let grads = loss.backward()?;
        let t_bwd = t.elapsed().as_secs_f64();
        opt.step(&grads)?;
        drop(grads);
        let total = t.elapsed().as_secs_f64();
        phases.push([t_fwd, t_bwd - t_fwd, total - t_bwd]);
        Ok(total)
    };
    for _ in 0..warmup {
        step(&mut Vec::new())?;
    }
    let all = (0..iters.max(1))
        .map(|_| step(&mut phases))
        .collect::<Result<Vec<_>, _>>()?;
    let median = |k: usize| {
        let mut v: Vec<f64> = phases.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut f = figure(arch, batch, size, all);
    f.phases_s = Some([median(0), median(1), median(2)]);
    Ok(f)
}

/// Inference throughput / latency (evaluation mode, no gradient use).
pub fn bench_infer(
    arch: Arch,
    batch: usize,
    size: usize,
    warmup: usize,
    iters: usize,
) -> Result<BenchFigure, TrainError> {
    let model = model_for(arch, size)?;
    let x = ops::swap_nc(&random(&[batch, 3, size, size], 1, model.device())?)?;
    let run = || -> Result<f64, TrainError> {
        let t = Instant::now();
        let out = model.forward_cnhw(&x, Mode::Eval)?;
        let _ = out.to_vec2::<f32>()?;
        Ok(t.elapsed().as_secs_f64())
    };
    for _ in 0..warmup {
        run()?;
    }
    let all = (0..iters.max(1))
        .map(|_| run())
        .collect::<Result<Vec<_>, _>>()?;
    Ok(figure(arch, batch, size, all))
}
