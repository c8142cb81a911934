//! Optimisers with PyTorch's update rules, the plateau scheduler and early stopping.
//!
//! `AdamW` is candle-nn's (`candle_nn::AdamW`, the same rule as `torch.optim.AdamW`). candle-nn's
//! `SGD` has no momentum and it has no Adam (L2 weight decay) or `RMSprop`, so those are written
//! here, each following the `torch.optim` documentation's pseudo-code (no dampening,
//! `centered = False`, `amsgrad = False`, `maximize = False`).

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::Optimizer as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which update rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    Sgd,
    Adam,
    Adamw,
    Rmsprop,
}

/// Optimiser settings. Unused keys for the chosen kind are ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerConfig {
    /// `sgd`, `adam`, `adamw` or `rmsprop`. Default `adam`.
    pub kind: OptimizerKind,
    /// Learning rate. Default `1e-4` (the reference's Adam rate).
    pub lr: f64,
    /// SGD / `RMSprop` momentum. Default `0.9` (SGD); `RMSprop` uses it too when set.
    pub momentum: f64,
    /// Nesterov momentum (SGD). Default `false`.
    pub nesterov: bool,
    /// Weight decay: L2 added to the gradient (SGD, Adam, `RMSprop`) or decoupled (`AdamW`).
    /// Default `0`.
    pub weight_decay: f64,
    /// Adam/`AdamW` betas. Default `[0.9, 0.999]`.
    pub betas: [f64; 2],
    /// Adam/`AdamW`/`RMSprop` epsilon. Default `1e-8`.
    pub eps: f64,
    /// `RMSprop` smoothing constant. Default `0.99`.
    pub alpha: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerConfig {
            kind: OptimizerKind::Adam,
            lr: 1e-4,
            momentum: 0.9,
            nesterov: false,
            weight_decay: 0.0,
            betas: [0.9, 0.999],
            eps: 1e-8,
            alpha: 0.99,
        }
    }
}

impl OptimizerConfig {
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(format!("optimizer.lr: expected > 0, got {}", self.lr));
        }
        if !(0.0..1.0).contains(&self.momentum) {
            return Err(format!(
                "optimizer.momentum: expected [0, 1), got {}",
                self.momentum
            ));
        }
        if self.nesterov && (self.kind != OptimizerKind::Sgd || self.momentum == 0.0) {
            return Err("optimizer.nesterov: needs kind sgd and momentum > 0".into());
        }
        if self.weight_decay.is_nan() || self.weight_decay < 0.0 {
            return Err("optimizer.weight_decay: expected ≥ 0".into());
        }
        if !self.betas.iter().all(|b| (0.0..1.0).contains(b)) || !(0.0..1.0).contains(&self.alpha) {
            return Err("optimizer.betas / alpha: expected values in [0, 1)".into());
        }
        Ok(())
    }
}

struct Slot {
    var: Var,
    /// Momentum buffer / first moment.
    a: Option<Vec<f32>>,
    /// Second moment / square average.
    b: Option<Vec<f32>>,
}

enum Rule {
    Sgd,
    Adam,
    Rmsprop,
    AdamW(candle_nn::AdamW),
}

/// An optimiser over a fixed set of variables.
pub struct Optim {
    cfg: OptimizerConfig,
    rule: Rule,
    slots: Vec<Slot>,
    step_t: i32,
}

impl std::fmt::Debug for Optim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Optim")
            .field("cfg", &self.cfg)
            .field("vars", &self.slots.len())
            .finish_non_exhaustive()
    }
}

impl Optim {
    pub fn new(vars: Vec<Var>, cfg: &OptimizerConfig) -> Result<Optim> {
        let rule = match cfg.kind {
            OptimizerKind::Sgd => Rule::Sgd,
            OptimizerKind::Adam => Rule::Adam,
            OptimizerKind::Rmsprop => Rule::Rmsprop,
            OptimizerKind::Adamw => Rule::AdamW(candle_nn::AdamW::new(
                vars.clone(),
                candle_nn::ParamsAdamW {
                    lr: cfg.lr,
                    beta1: cfg.betas[0],
                    beta2: cfg.betas[1],
                    eps: cfg.eps,
                    weight_decay: cfg.weight_decay,
                },
            )?),
        };
        let slots = vars
            .into_iter()
            .map(|var| Slot {
                var,
                a: None,
                b: None,
            })
            .collect();
        Ok(Optim {
            cfg: cfg.clone(),
            rule,
            slots,
            step_t: 0,
        })
    }

    pub fn learning_rate(&self) -> f64 {
        self.cfg.lr
    }

    pub fn set_learning_rate(&mut self, lr: f64) {
        self.cfg.lr = lr;
        if let Rule::AdamW(o) = &mut self.rule {
            o.set_learning_rate(lr);
        }
    }

    /// One update from `grads`; variables without a gradient are left alone.
    ///
    /// SGD, Adam and `RMSprop` run as one fused pass per tensor over plain slices (parallel
    /// chunks), not as a chain of full-size tensor ops.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        const CHUNK: usize = 1 << 15;
        self.step_t += 1;
        if let Rule::AdamW(o) = &mut self.rule {
            return o.step(grads);
        }
        let rule = match self.rule {
            Rule::Sgd => 0,
            Rule::Adam => 1,
            _ => 2,
        };
        for s in &mut self.slots {
            let Some(g) = grads.get(&s.var) else {
                continue;
            };
            let shape = s.var.shape().clone();
            let mut p: Vec<f32> = s.var.as_tensor().flatten_all()?.to_vec1()?;
            let g: Vec<f32> = g.flatten_all()?.to_vec1()?;
            let n = p.len();
            let first = s.a.is_none();
            let a = s.a.get_or_insert_with(|| vec![0.0; n]);
            let b = s.b.get_or_insert_with(|| vec![0.0; n]);
            let update = Update {
                rule,
                c: &self.cfg,
                t: self.step_t,
                first,
            };
            p.par_chunks_mut(CHUNK)
                .zip(g.par_chunks(CHUNK))
                .zip(a.par_chunks_mut(CHUNK).zip(b.par_chunks_mut(CHUNK)))
                .for_each(|((p, g), (a, b))| update.apply(p, g, a, b));
            s.var.set(&Tensor::from_vec(p, shape, s.var.device())?)?;
        }
        Ok(())
    }
}

/// One fused update rule over slices (PyTorch's formulas).
struct Update<'a> {
    /// 0 SGD, 1 Adam, 2 `RMSprop`.
    rule: u8,
    c: &'a OptimizerConfig,
    t: i32,
    /// No state yet (PyTorch starts the SGD momentum buffer at the first gradient).
    first: bool,
}

impl Update<'_> {
    fn apply(&self, p: &mut [f32], g: &[f32], a: &mut [f32], b: &mut [f32]) {
        let c = self.c;
        let (lr, wd, mom) = (c.lr as f32, c.weight_decay as f32, c.momentum as f32);
        let eps = c.eps as f32;
        let it = p.iter_mut().zip(g).zip(a.iter_mut().zip(b.iter_mut()));
        match self.rule {
            0 => {
                for ((p, &g), (a, _)) in it {
                    let gi = g + wd * *p;
                    let d = if mom == 0.0 {
                        gi
                    } else {
                        *a = if self.first { gi } else { mom * *a + gi };
                        if c.nesterov { gi + mom * *a } else { *a }
                    };
                    *p -= lr * d;
                }
            }
            1 => {
                let (b1, b2) = (c.betas[0] as f32, c.betas[1] as f32);
                let bc1 = 1.0 - c.betas[0].powi(self.t);
                let bc2_sqrt = (1.0 - c.betas[1].powi(self.t)).sqrt() as f32;
                let step = (c.lr / bc1) as f32;
                for ((p, &g), (a, b)) in it {
                    let gi = g + wd * *p;
                    *a = b1 * *a + (1.0 - b1) * gi;
                    *b = b2 * *b + (1.0 - b2) * gi * gi;
                    *p -= step * *a / (b.sqrt() / bc2_sqrt + eps);
                }
            }
            _ => {
                let alpha = c.alpha as f32;
                for ((p, &g), (a, b)) in it {
                    let gi = g + wd * *p;
                    *b = alpha * *b + (1.0 - alpha) * gi * gi;
                    let q = gi / (b.sqrt() + eps);
                    let d = if mom == 0.0 {
                        q
                    } else {
                        *a = mom * *a + q;
                        *a
                    };
                    *p -= lr * d;
                }
            }
        }
    }
}

/// `ReduceLROnPlateau` settings (mode `min`, relative threshold `1e-4`, no cooldown, as in
/// `torch.optim.lr_scheduler.ReduceLROnPlateau`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlateauConfig {
    /// Multiply the rate by this on a plateau. Default `0.1`.
    pub factor: f64,
    /// Epochs without improvement before reducing. Default `3`.
    pub patience: usize,
    /// Lower bound of the rate. Default `1e-7`.
    pub min_lr: f64,
}

impl Default for PlateauConfig {
    fn default() -> Self {
        PlateauConfig {
            factor: 0.1,
            patience: 3,
            min_lr: 1e-7,
        }
    }
}

/// `ReduceLROnPlateau` on a metric to minimise.
#[derive(Debug, Clone)]
pub struct Plateau {
    cfg: PlateauConfig,
    best: f64,
    bad: usize,
}

impl Plateau {
    pub fn new(cfg: PlateauConfig) -> Plateau {
        Plateau {
            cfg,
            best: f64::INFINITY,
            bad: 0,
        }
    }

    /// Records an epoch's value; returns the new rate if it changed.
    pub fn step(&mut self, value: f64, lr: f64) -> Option<f64> {
        if value < self.best * (1.0 - 1e-4) {
            self.best = value;
            self.bad = 0;
        } else {
            self.bad += 1;
        }
        if self.bad > self.cfg.patience {
            self.bad = 0;
            let new = (lr * self.cfg.factor).max(self.cfg.min_lr);
            if lr - new > 1e-8 {
                return Some(new);
            }
        }
        None
    }
}

/// Early stopping on a metric to maximise (validation accuracy).
#[derive(Debug, Clone)]
pub struct EarlyStopping {
    patience: usize,
    best: f64,
    since: usize,
}

impl EarlyStopping {
    pub fn new(patience: usize) -> EarlyStopping {
        EarlyStopping {
            patience,
            best: f64::NEG_INFINITY,
            since: 0,
        }
    }

    /// Records an epoch's value; returns (improved, stop).
    pub fn step(&mut self, value: f64) -> (bool, bool) {
        if value > self.best {
            self.best = value;
            self.since = 0;
            (true, false)
        } else {
            self.since += 1;
            (false, self.since >= self.patience)
        }
    }
}

#[cfg(test)]
#[allow(clippy::excessive_precision, clippy::unreadable_literal)]
mod tests {
    use super::*;
    use candle_core::Device;

    // Reference numbers from PyTorch 2 (CPU, float32):
    //
    //   import torch
    //   def run(make, steps=3):
    //       p = torch.nn.Parameter(torch.tensor([1.0, -2.0, 0.5]))
    //       opt = make([p])
    //       for t in range(steps):
    //           opt.zero_grad()
    //           loss = ((p - torch.tensor([0.3, 0.1, -0.4])) ** 2 * torch.tensor([1.0, 2.0, 3.0])).sum()
    //           loss.backward()
    //           opt.step()
    //       return p.detach().tolist()
    //   run(lambda ps: torch.optim.SGD(ps, lr=0.05, momentum=0.9, weight_decay=0.01))
    //   run(lambda ps: torch.optim.SGD(ps, lr=0.05, momentum=0.9, nesterov=True))
    //   run(lambda ps: torch.optim.Adam(ps, lr=0.1, weight_decay=0.01))
    //   run(lambda ps: torch.optim.AdamW(ps, lr=0.1, weight_decay=0.1))
    //   run(lambda ps: torch.optim.RMSprop(ps, lr=0.01))
    //   run(lambda ps: torch.optim.RMSprop(ps, lr=0.01, momentum=0.5, weight_decay=0.1))
    fn run(cfg: &OptimizerConfig) -> Vec<f32> {
        let p = Var::new(&[1.0f32, -2.0, 0.5], &Device::Cpu).unwrap();
        let target = Tensor::new(&[0.3f32, 0.1, -0.4], &Device::Cpu).unwrap();
        let w = Tensor::new(&[1.0f32, 2.0, 3.0], &Device::Cpu).unwrap();
        let mut opt = Optim::new(vec![p.clone()], cfg).unwrap();
        for _ in 0..3 {
            let loss = (p.as_tensor() - &target).unwrap().sqr().unwrap();
            let loss = (loss * &w).unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        p.as_tensor().to_vec1().unwrap()
    }

    fn close(a: &[f32], b: &[f32]) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }

    fn cfg(kind: OptimizerKind, lr: f64) -> OptimizerConfig {
        OptimizerConfig {
            kind,
            lr,
            momentum: 0.0,
            ..OptimizerConfig::default()
        }
    }

    #[test]
    fn steps_match_pytorch() {
        let sgd = OptimizerConfig {
            momentum: 0.9,
            weight_decay: 0.01,
            ..cfg(OptimizerKind::Sgd, 0.05)
        };
        close(&run(&sgd), &PT_SGD);
        let nesterov = OptimizerConfig {
            momentum: 0.9,
            nesterov: true,
            ..cfg(OptimizerKind::Sgd, 0.05)
        };
        close(&run(&nesterov), &PT_NESTEROV);
        let adam = OptimizerConfig {
            weight_decay: 0.01,
            ..cfg(OptimizerKind::Adam, 0.1)
        };
        close(&run(&adam), &PT_ADAM);
        let adamw = OptimizerConfig {
            weight_decay: 0.1,
            ..cfg(OptimizerKind::Adamw, 0.1)
        };
        close(&run(&adamw), &PT_ADAMW);
        close(&run(&cfg(OptimizerKind::Rmsprop, 0.01)), &PT_RMSPROP);
        let rms_m = OptimizerConfig {
            momentum: 0.5,
            weight_decay: 0.1,
            ..cfg(OptimizerKind::Rmsprop, 0.01)
        };
        close(&run(&rms_m), &PT_RMSPROP_MOMENTUM);
    }

    include!("../tests/fixtures/optim_reference.rs");

    #[test]
    fn plateau_reduces_after_patience_and_respects_min_lr() {
        let mut p = Plateau::new(PlateauConfig {
            factor: 0.5,
            patience: 2,
            min_lr: 0.3,
        });
        assert_eq!(p.step(1.0, 1.0), None);
        assert_eq!(p.step(1.0, 1.0), None);
        assert_eq!(p.step(1.0, 1.0), None);
        assert_eq!(p.step(1.0, 1.0), Some(0.5));
        assert_eq!(p.step(0.5, 0.5), None);
        for _ in 0..2 {
            assert_eq!(p.step(0.6, 0.5), None);
        }
        assert_eq!(p.step(0.6, 0.5), Some(0.3));
        for _ in 0..3 {
            assert_eq!(p.step(0.6, 0.3), None);
        }
        assert_eq!(p.step(0.6, 0.3), None, "already at min_lr");
    }

    #[test]
    fn early_stopping_counts_epochs_without_improvement() {
        let mut e = EarlyStopping::new(2);
        assert_eq!(e.step(0.5), (true, false));
        assert_eq!(e.step(0.4), (false, false));
        assert_eq!(e.step(0.6), (true, false));
        assert_eq!(e.step(0.6), (false, false));
        assert_eq!(e.step(0.1), (false, true));
    }
}
