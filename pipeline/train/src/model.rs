//! ResNet-18/34/50 backbones with torchvision's parameter names and shapes, and the
//! reference regression head.
//!
//! Names follow `torchvision.models.resnet` exactly (`conv1.weight`,
//! `bn1.{weight,bias,running_mean,running_var,num_batches_tracked}`, `layer1.0.conv1.weight`,
//! `layer2.0.downsample.{0,1}.*`, …), so a torchvision state dict loads as it is. The head is
//! the reference study's `fc = Sequential(Linear(C, 1024), ReLU, Dropout(0.2), Linear(1024, 5))`:
//! `fc.0.{weight,bias}` and `fc.3.{weight,bias}`.
//!
//! Activations run in `(C, N, H, W)` layout internally (see [`crate::ops`]); [`ResNet::forward`]
//! takes and returns PyTorch's layouts.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicI64, Ordering};

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::ops::{self, Kernels};

/// Residual block type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BlockKind {
    /// Two 3×3 convolutions (ResNet-18/34).
    Basic,
    /// 1×1 → 3×3 → 1×1 with expansion 4 (ResNet-50), stride on the 3×3 (torchvision's "v1.5").
    Bottleneck,
}

impl BlockKind {
    fn expansion(self) -> usize {
        match self {
            BlockKind::Basic => 1,
            BlockKind::Bottleneck => 4,
        }
    }
}

/// A `ResNet` of any depth and width, for tests and experiments (torchvision's layout with
/// `planes` instead of 64 in the first stage).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CustomArch {
    pub block: BlockKind,
    /// Blocks per stage.
    pub layers: [usize; 4],
    /// Planes of the first stage (64 in torchvision); stage `i` has `planes · 2^i`.
    pub planes: usize,
}

/// The backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    Resnet18,
    Resnet34,
    Resnet50,
    /// `{custom: {block: basic, layers: [1, 1, 1, 1], planes: 8}}`.
    Custom(CustomArch),
}

impl Arch {
    /// Block type, blocks per stage, first-stage planes.
    pub fn spec(self) -> CustomArch {
        match self {
            Arch::Resnet18 => CustomArch {
                block: BlockKind::Basic,
                layers: [2, 2, 2, 2],
                planes: 64,
            },
            Arch::Resnet34 => CustomArch {
                block: BlockKind::Basic,
                layers: [3, 4, 6, 3],
                planes: 64,
            },
            Arch::Resnet50 => CustomArch {
                block: BlockKind::Bottleneck,
                layers: [3, 4, 6, 3],
                planes: 64,
            },
            Arch::Custom(c) => c,
        }
    }

    /// Channels of the pooled features (2048 for ResNet-50, 512 for ResNet-18/34).
    pub fn feature_channels(self) -> usize {
        let s = self.spec();
        s.planes * 8 * s.block.expansion()
    }
}

/// Input channels.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// RGB, `ImageNet`-normalised (the reference).
    #[default]
    Rgb,
    /// RGB plus depth as a 4th channel; the 4th input channel of `conv1` starts as the mean of
    /// the RGB filters when RGB weights are loaded.
    Rgbd,
}

impl InputKind {
    pub fn channels(self) -> usize {
        match self {
            InputKind::Rgb => 3,
            InputKind::Rgbd => 4,
        }
    }
}

/// How θ is regressed.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum AngleEncoding {
    /// One output, θ / (π/2) (the reference): wraps around at ±π/2.
    #[default]
    Plain,
    /// Two outputs, (sin 2θ, cos 2θ): continuous across ±π/2; θ = atan2(s, c) / 2.
    SinCos,
}

impl AngleEncoding {
    /// Network outputs: x, y, width, jaw, then one or two angle terms.
    pub fn outputs(self) -> usize {
        match self {
            AngleEncoding::Plain => 5,
            AngleEncoding::SinCos => 6,
        }
    }
}

/// What the network predicts from the backbone's features.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum HeadKind {
    /// The reference: pooled features → `fc.0` → `ReLU` → dropout → `fc.3`, one rectangle.
    #[default]
    Regression,
    /// A dense grasp map (GG-CNN / GR-ConvNet family): a feature pyramid over the four stages
    /// decoded to stride [`MAP_STRIDE`], five maps per cell: grasp-quality logit, cos 2θ,
    /// sin 2θ, width / S and jaw / S. The top-1 grasp is the quality maximum (see
    /// [`crate::grasp_map`]). Needs `image_size` divisible by 32.
    GraspMap,
}

/// Output stride of the grasp map, input pixels per cell.
pub const MAP_STRIDE: usize = 4;
/// Channels of the grasp map.
pub const MAP_CHANNELS: usize = 5;

/// Everything that defines a model's tensors and its input/output meaning; stored as
/// `model.json` beside every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub arch: Arch,
    pub input: InputKind,
    /// Square input side, pixels.
    pub image_size: u32,
    /// Hidden units of the head.
    pub head_hidden: usize,
    /// Dropout probability of the head (training only).
    pub dropout: f64,
    pub angle_encoding: AngleEncoding,
    /// Default `regression` (checkpoints written before the grasp map have none).
    #[serde(default)]
    pub head: HeadKind,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            arch: Arch::Resnet50,
            input: InputKind::Rgb,
            image_size: 224,
            head_hidden: 1024,
            dropout: 0.2,
            angle_encoding: AngleEncoding::Plain,
            head: HeadKind::Regression,
        }
    }
}

/// What a state-dict entry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A trainable weight or bias.
    Param,
    /// A batch-norm running statistic (f32, not trained).
    Buffer,
    /// `num_batches_tracked` (i64 scalar).
    Counter,
}

/// One entry of the state dict: torchvision name, shape and role.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub role: Role,
}

impl TensorSpec {
    /// Whether this belongs to the head (`fc.*`).
    pub fn is_head(&self) -> bool {
        self.name.starts_with("fc.")
    }
}

/// Which parts of the network are trained and how batch norm behaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Everything trains; batch norm uses and updates batch statistics; dropout on.
    Train,
    /// Backbone frozen: it runs as in evaluation (running statistics, nothing updated, no
    /// gradient); the head trains with dropout.
    TrainHead,
    /// Inference: running statistics, no dropout.
    Eval,
}

struct Conv {
    w: Var,
    stride: usize,
    pad: usize,
}

struct Bn {
    weight: Var,
    bias: Var,
    running_mean: Var,
    running_var: Var,
    tracked: AtomicI64,
}

const BN_EPS: f64 = 1e-5;
const BN_MOMENTUM: f32 = 0.1;

struct Linear {
    w: Var,
    b: Var,
}

struct Block {
    conv1: Conv,
    bn1: Bn,
    conv2: Conv,
    bn2: Bn,
    /// Bottleneck only.
    conv3: Option<(Conv, Bn)>,
    downsample: Option<(Conv, Bn)>,
}

/// A `ResNet` with the grasp head.
pub struct ResNet {
    cfg: ModelConfig,
    device: Device,
    kernels: Kernels,
    specs: Vec<TensorSpec>,
    vars: BTreeMap<String, Var>,
    conv1: Conv,
    bn1: Bn,
    stages: Vec<Vec<Block>>,
    fc0: Option<Linear>,
    fc3: Option<Linear>,
    map: Option<MapHead>,
    dropout_rng: Mutex<ChaCha8Rng>,
}

/// The grasp-map decoder: lateral 1×1 convolutions of the four stages summed top-down with
/// nearest ×2 upsampling (a feature pyramid), a 3×3 convolution + batch norm + `ReLU` at stride
/// 4, and a 1×1 output convolution with a bias. Named `fc.map.*`, so it is the model's head
/// (trained in head-only phases, ignored when backbone weights are loaded).
struct MapHead {
    lateral: Vec<Conv>,
    smooth: Conv,
    bn: Bn,
    out: Conv,
    out_bias: Var,
}

impl std::fmt::Debug for ResNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResNet")
            .field("cfg", &self.cfg)
            .field("tensors", &self.specs.len())
            .finish_non_exhaustive()
    }
}

struct Builder<'a> {
    device: &'a Device,
    rng: ChaCha8Rng,
    specs: Vec<TensorSpec>,
    vars: BTreeMap<String, Var>,
    bns: Vec<String>,
}

impl Builder<'_> {
    fn var(
        &mut self,
        name: String,
        shape: Vec<usize>,
        role: Role,
        data: Vec<f32>,
    ) -> candle_core::Result<Var> {
        let v = Var::from_vec(data, shape.as_slice(), self.device)?;
        self.specs.push(TensorSpec {
            name: name.clone(),
            shape,
            role,
        });
        self.vars.insert(name, v.clone());
        Ok(v)
    }

    /// torchvision: `kaiming_normal_(mode="fan_out", nonlinearity="relu")`.
    fn conv(
        &mut self,
        name: &str,
        cout: usize,
        cin: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> candle_core::Result<Conv> {
        // torchvision's Kaiming normal, fan-out.
        let std = (2.0 / (cout * k * k) as f64).sqrt();
        self.conv_with_std(name, cout, cin, k, stride, pad, std)
    }

    /// A convolution whose weights are drawn from N(0, `std`²).
    #[allow(clippy::too_many_arguments)]
    fn conv_with_std(
        &mut self,
        name: &str,
        cout: usize,
        cin: usize,
        k: usize,
        stride: usize,
        pad: usize,
        std: f64,
    ) -> candle_core::Result<Conv> {
        let normal = Normal::new(0.0, std).expect("valid std");
        let data = (0..cout * cin * k * k)
            .map(|_| normal.sample(&mut self.rng) as f32)
            .collect();
        let w = self.var(
            format!("{name}.weight"),
            vec![cout, cin, k, k],
            Role::Param,
            data,
        )?;
        Ok(Conv { w, stride, pad })
    }

    /// torchvision: weight 1, bias 0, running mean 0, running var 1.
    fn bn(&mut self, name: &str, c: usize) -> candle_core::Result<Bn> {
        let weight = self.var(format!("{name}.weight"), vec![c], Role::Param, vec![1.0; c])?;
        let bias = self.var(format!("{name}.bias"), vec![c], Role::Param, vec![0.0; c])?;
        let running_mean = self.var(
            format!("{name}.running_mean"),
            vec![c],
            Role::Buffer,
            vec![0.0; c],
        )?;
        let running_var = self.var(
            format!("{name}.running_var"),
            vec![c],
            Role::Buffer,
            vec![1.0; c],
        )?;
        self.specs.push(TensorSpec {
            name: format!("{name}.num_batches_tracked"),
            shape: vec![],
            role: Role::Counter,
        });
        self.bns.push(name.to_owned());
        Ok(Bn {
            weight,
            bias,
            running_mean,
            running_var,
            tracked: AtomicI64::new(0),
        })
    }

    /// PyTorch's `nn.Linear` default: weight and bias uniform in ±1/√`fan_in`.
    fn linear(&mut self, name: &str, out: usize, inp: usize) -> candle_core::Result<Linear> {
        let bound = 1.0 / (inp as f64).sqrt();
        let w: Vec<f32> = (0..out * inp)
            .map(|_| self.rng.random_range(-bound..bound) as f32)
            .collect();
        let b: Vec<f32> = (0..out)
            .map(|_| self.rng.random_range(-bound..bound) as f32)
            .collect();
        let w = self.var(format!("{name}.weight"), vec![out, inp], Role::Param, w)?;
        let b = self.var(format!("{name}.bias"), vec![out], Role::Param, b)?;
        Ok(Linear { w, b })
    }
}

impl ResNet {
    /// A model with torchvision's random initialisation, drawn from `seed`.
    pub fn new(cfg: &ModelConfig, device: &Device, seed: u64) -> candle_core::Result<ResNet> {
        let spec = cfg.arch.spec();
        let mut b = Builder {
            device,
            rng: ChaCha8Rng::seed_from_u64(seed),
            specs: Vec::new(),
            vars: BTreeMap::new(),
            bns: Vec::new(),
        };
        let p0 = spec.planes;
        let conv1 = b.conv("conv1", p0, cfg.input.channels(), 7, 2, 3)?;
        let bn1 = b.bn("bn1", p0)?;
        let exp = spec.block.expansion();
        let mut inplanes = p0;
        let mut stages = Vec::new();
        for (si, &n_blocks) in spec.layers.iter().enumerate() {
            let planes = p0 << si;
            let stride = if si == 0 { 1 } else { 2 };
            let mut blocks = Vec::new();
            for bi in 0..n_blocks {
                let name = format!("layer{}.{bi}", si + 1);
                let s = if bi == 0 { stride } else { 1 };
                let block = match spec.block {
                    BlockKind::Basic => {
                        let conv1 = b.conv(&format!("{name}.conv1"), planes, inplanes, 3, s, 1)?;
                        let bn1 = b.bn(&format!("{name}.bn1"), planes)?;
                        let conv2 = b.conv(&format!("{name}.conv2"), planes, planes, 3, 1, 1)?;
                        let bn2 = b.bn(&format!("{name}.bn2"), planes)?;
                        (conv1, bn1, conv2, bn2, None)
                    }
                    BlockKind::Bottleneck => {
                        let conv1 = b.conv(&format!("{name}.conv1"), planes, inplanes, 1, 1, 0)?;
                        let bn1 = b.bn(&format!("{name}.bn1"), planes)?;
                        let conv2 = b.conv(&format!("{name}.conv2"), planes, planes, 3, s, 1)?;
                        let bn2 = b.bn(&format!("{name}.bn2"), planes)?;
                        let conv3 =
                            b.conv(&format!("{name}.conv3"), planes * exp, planes, 1, 1, 0)?;
                        let bn3 = b.bn(&format!("{name}.bn3"), planes * exp)?;
                        (conv1, bn1, conv2, bn2, Some((conv3, bn3)))
                    }
                };
                let downsample = if bi == 0 && (s != 1 || inplanes != planes * exp) {
                    let c = b.conv(
                        &format!("{name}.downsample.0"),
                        planes * exp,
                        inplanes,
                        1,
                        s,
                        0,
                    )?;
                    let n = b.bn(&format!("{name}.downsample.1"), planes * exp)?;
                    Some((c, n))
                } else {
                    None
                };
                inplanes = planes * exp;
                let (conv1, bn1, conv2, bn2, conv3) = block;
                blocks.push(Block {
                    conv1,
                    bn1,
                    conv2,
                    bn2,
                    conv3,
                    downsample,
                });
            }
            stages.push(blocks);
        }
        let (fc0, fc3, map) = match cfg.head {
            HeadKind::Regression => (
                Some(b.linear("fc.0", cfg.head_hidden, inplanes)?),
                Some(b.linear("fc.3", cfg.angle_encoding.outputs(), cfg.head_hidden)?),
                None,
            ),
            HeadKind::GraspMap => {
                let d = cfg.head_hidden;
                let mut lateral = Vec::new();
                for si in 0..4 {
                    let cin = (p0 << si) * exp;
                    lateral.push(b.conv(&format!("fc.map.lateral{}", si + 1), d, cin, 1, 1, 0)?);
                }
                let smooth = b.conv("fc.map.smooth", d, d, 3, 1, 1)?;
                let bn = b.bn("fc.map.bn", d)?;
                // The output layer starts near zero (N(0, 0.01²), as detection heads such as
                // RetinaNet's do), so the map starts at the priors of its bias below. Kaiming's
                // fan-out init (σ = √(2/5) for five outputs) made the first maps of a study
                // open 470 px on average and swamped the quality term with geometry error.
                let out = b.conv_with_std("fc.map.out", MAP_CHANNELS, d, 1, 1, 0, 0.01)?;
                // A quality prior of sigmoid(−4) ≈ 2 % (most cells hold no grasp), the
                // geometry maps at their means (cos 2θ = sin 2θ = 0, width and jaw ≈ S/8).
                let out_bias = b.var(
                    "fc.map.out.bias".into(),
                    vec![MAP_CHANNELS, 1, 1, 1],
                    Role::Param,
                    vec![-4.0, 0.0, 0.0, 0.125, 0.125],
                )?;
                (
                    None,
                    None,
                    Some(MapHead {
                        lateral,
                        smooth,
                        bn,
                        out,
                        out_bias,
                    }),
                )
            }
        };
        let dropout_rng = Mutex::new(ChaCha8Rng::seed_from_u64(seed ^ 0xD50F_0A7E));
        Ok(ResNet {
            cfg: cfg.clone(),
            device: device.clone(),
            kernels: Kernels::for_device(device),
            specs: b.specs,
            vars: b.vars,
            conv1,
            bn1,
            stages,
            fc0,
            fc3,
            map,
            dropout_rng,
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Chooses the kernel implementation (the default is [`Kernels::for_device`]).
    pub fn set_kernels(&mut self, kernels: Kernels) {
        self.kernels = kernels;
    }

    /// The state dict's entries in torchvision's order.
    pub fn specs(&self) -> &[TensorSpec] {
        &self.specs
    }

    /// The f32 tensors (parameters and running statistics) by name.
    pub fn vars(&self) -> &BTreeMap<String, Var> {
        &self.vars
    }

    /// Reseeds the dropout masks.
    pub fn seed_dropout(&self, seed: u64) {
        *self.dropout_rng.lock().expect("rng lock") = ChaCha8Rng::seed_from_u64(seed);
    }

    /// The trainable variables: the head only when `head_only`, else every parameter.
    pub fn trainable(&self, head_only: bool) -> Vec<(String, Var)> {
        self.specs
            .iter()
            .filter(|s| s.role == Role::Param && (!head_only || s.is_head()))
            .map(|s| (s.name.clone(), self.vars[&s.name].clone()))
            .collect()
    }

    fn bns(&self) -> Vec<(String, &Bn)> {
        let mut out = vec![("bn1".to_owned(), &self.bn1)];
        for (si, stage) in self.stages.iter().enumerate() {
            for (bi, blk) in stage.iter().enumerate() {
                let p = format!("layer{}.{bi}", si + 1);
                out.push((format!("{p}.bn1"), &blk.bn1));
                out.push((format!("{p}.bn2"), &blk.bn2));
                if let Some((_, bn)) = &blk.conv3 {
                    out.push((format!("{p}.bn3"), bn));
                }
                if let Some((_, bn)) = &blk.downsample {
                    out.push((format!("{p}.downsample.1"), bn));
                }
            }
        }
        if let Some(m) = &self.map {
            out.push(("fc.map.bn".to_owned(), &m.bn));
        }
        out
    }

    /// `num_batches_tracked` of every batch norm, by state-dict name.
    pub fn counters(&self) -> BTreeMap<String, i64> {
        self.bns()
            .into_iter()
            .map(|(n, bn)| {
                (
                    format!("{n}.num_batches_tracked"),
                    bn.tracked.load(Ordering::Relaxed),
                )
            })
            .collect()
    }

    /// Sets a `num_batches_tracked` counter; false if there is none by that name.
    pub fn set_counter(&self, name: &str, value: i64) -> bool {
        for (n, bn) in self.bns() {
            if format!("{n}.num_batches_tracked") == name {
                bn.tracked.store(value, Ordering::Relaxed);
                return true;
            }
        }
        false
    }

    /// The whole state dict as tensors (counters as i64 scalars), torchvision names.
    pub fn state_dict(&self) -> candle_core::Result<BTreeMap<String, Tensor>> {
        let mut out = BTreeMap::new();
        for (k, v) in &self.vars {
            out.insert(k.clone(), v.as_tensor().copy()?);
        }
        for (name, n) in self.counters() {
            out.insert(name, Tensor::new(n, &self.device)?);
        }
        Ok(out)
    }

    fn conv(&self, c: &Conv, x: &Tensor) -> candle_core::Result<Tensor> {
        ops::conv2d(x, c.w.as_tensor(), c.stride, c.pad, self.kernels)
    }

    fn bn(&self, bn: &Bn, x: &Tensor, train_bn: bool, relu: bool) -> candle_core::Result<Tensor> {
        let fixed = if train_bn {
            None
        } else {
            Some((
                bn.running_mean.as_tensor().to_vec1::<f32>()?,
                bn.running_var.as_tensor().to_vec1::<f32>()?,
            ))
        };
        let (y, stats) = ops::batch_norm(
            x,
            bn.weight.as_tensor(),
            bn.bias.as_tensor(),
            fixed,
            BN_EPS,
            relu,
            self.kernels,
        )?;
        if train_bn {
            // PyTorch: running = (1 − m)·running + m·batch, with the unbiased batch variance.
            let n = stats.count as f32;
            let unbias = if n > 1.0 { n / (n - 1.0) } else { 1.0 };
            let rm = bn.running_mean.as_tensor().to_vec1::<f32>()?;
            let rv = bn.running_var.as_tensor().to_vec1::<f32>()?;
            let m = BN_MOMENTUM;
            let rm: Vec<f32> = rm
                .iter()
                .zip(&stats.mean)
                .map(|(r, b)| (1.0 - m) * r + m * b)
                .collect();
            let rv: Vec<f32> = rv
                .iter()
                .zip(&stats.var)
                .map(|(r, b)| (1.0 - m) * r + m * b * unbias)
                .collect();
            let c = rm.len();
            bn.running_mean
                .set(&Tensor::from_vec(rm, c, &self.device)?)?;
            bn.running_var
                .set(&Tensor::from_vec(rv, c, &self.device)?)?;
            bn.tracked.fetch_add(1, Ordering::Relaxed);
        }
        Ok(y)
    }

    fn block(&self, blk: &Block, x: &Tensor, train_bn: bool) -> candle_core::Result<Tensor> {
        let out = self.conv(&blk.conv1, x)?;
        let out = self.bn(&blk.bn1, &out, train_bn, true)?;
        let out = self.conv(&blk.conv2, &out)?;
        let out = match &blk.conv3 {
            None => self.bn(&blk.bn2, &out, train_bn, false)?,
            Some((c3, bn3)) => {
                let out = self.bn(&blk.bn2, &out, train_bn, true)?;
                let out = self.conv(c3, &out)?;
                self.bn(bn3, &out, train_bn, false)?
            }
        };
        let identity = match &blk.downsample {
            None => x.clone(),
            Some((c, bn)) => {
                let d = self.conv(c, x)?;
                self.bn(bn, &d, train_bn, false)?
            }
        };
        ops::add_relu(&out, &identity, self.kernels)
    }

    /// The output of each of the four stages, `(C, N, H, W)`, for a `(C, N, H, W)` input.
    pub fn stage_outputs_cnhw(
        &self,
        x: &Tensor,
        train_bn: bool,
    ) -> candle_core::Result<Vec<Tensor>> {
        ops::ensure_f32(x, "input")?;
        let x = self.conv(&self.conv1, x)?;
        let x = self.bn(&self.bn1, &x, train_bn, true)?;
        let mut x = ops::max_pool(&x, 3, 2, 1, self.kernels)?;
        let mut outs = Vec::with_capacity(self.stages.len());
        for stage in &self.stages {
            for blk in stage {
                x = self.block(blk, &x, train_bn)?;
            }
            outs.push(x.clone());
        }
        Ok(outs)
    }

    /// Pooled backbone features `(N, C)` of a `(C, N, H, W)` input.
    pub fn features_cnhw(&self, x: &Tensor, train_bn: bool) -> candle_core::Result<Tensor> {
        let outs = self.stage_outputs_cnhw(x, train_bn)?;
        ops::global_avg_pool(outs.last().expect("four stages"))
    }

    /// The grasp map `(5, N, H/4, W/4)` of the stage outputs (see [`HeadKind::GraspMap`]).
    fn map_head(
        &self,
        m: &MapHead,
        stages: &[Tensor],
        train_bn: bool,
    ) -> candle_core::Result<Tensor> {
        let mut top: Option<Tensor> = None;
        for (lat, f) in m.lateral.iter().zip(stages).rev() {
            let l = self.conv(lat, f)?;
            top = Some(match top {
                None => l,
                Some(t) => {
                    let (_, _, h, w) = l.dims4()?;
                    (l + t.upsample_nearest2d(h, w)?)?
                }
            });
        }
        let p = top.expect("four stages");
        let h = self.conv(&m.smooth, &p)?;
        let h = self.bn(&m.bn, &h, train_bn, true)?;
        self.conv(&m.out, &h)?.broadcast_add(m.out_bias.as_tensor())
    }

    /// The head on pooled features: `fc.3(dropout(relu(fc.0(f))))`.
    pub fn head(&self, f: &Tensor, dropout: bool) -> candle_core::Result<Tensor> {
        let (Some(fc0), Some(fc3)) = (&self.fc0, &self.fc3) else {
            candle_core::bail!("this model has a grasp-map head, not the regression head");
        };
        let h = f
            .matmul(&fc0.w.as_tensor().t()?)?
            .broadcast_add(fc0.b.as_tensor())?
            .relu()?;
        let p = self.cfg.dropout;
        let h = if dropout && p > 0.0 {
            let (n, c) = h.dims2()?;
            let keep = 1.0 - p;
            let mask: Vec<f32> = {
                let mut rng = self.dropout_rng.lock().expect("rng lock");
                (0..n * c)
                    .map(|_| {
                        if rng.random::<f64>() < keep {
                            (1.0 / keep) as f32
                        } else {
                            0.0
                        }
                    })
                    .collect()
            };
            (h * Tensor::from_vec(mask, (n, c), &self.device)?)?
        } else {
            h
        };
        h.matmul(&fc3.w.as_tensor().t()?)?
            .broadcast_add(fc3.b.as_tensor())
    }

    /// Raw outputs `(N, outputs)` for an `(N, C, H, W)` batch.
    pub fn forward(&self, x: &Tensor, mode: Mode) -> candle_core::Result<Tensor> {
        self.forward_cnhw(&ops::swap_nc(x)?, mode)
    }

    /// Raw outputs for a `(C, N, H, W)` batch (what the data loader builds): `(N, outputs)`
    /// for the regression head, the grasp map `(5, N, H/4, W/4)` for [`HeadKind::GraspMap`].
    pub fn forward_cnhw(&self, x: &Tensor, mode: Mode) -> candle_core::Result<Tensor> {
        if let Some(m) = &self.map {
            return match mode {
                Mode::Train => {
                    let st = self.stage_outputs_cnhw(x, true)?;
                    self.map_head(m, &st, true)
                }
                Mode::TrainHead => {
                    let st: Vec<Tensor> = self
                        .stage_outputs_cnhw(x, false)?
                        .iter()
                        .map(Tensor::detach)
                        .collect();
                    // The head's own batch norm trains with it.
                    self.map_head(m, &st, true)
                }
                Mode::Eval => {
                    let st = self.stage_outputs_cnhw(x, false)?;
                    self.map_head(m, &st, false)
                }
            };
        }
        match mode {
            Mode::Train => {
                let f = self.features_cnhw(x, true)?;
                self.head(&f, true)
            }
            Mode::TrainHead => {
                let f = self.features_cnhw(x, false)?.detach();
                self.head(&f, true)
            }
            Mode::Eval => {
                let f = self.features_cnhw(x, false)?;
                self.head(&f, false)
            }
        }
    }

    /// Copies all tensors from `other` (same config).
    pub fn copy_from(&self, other: &ResNet) -> candle_core::Result<()> {
        for (name, v) in &self.vars {
            if let Some(o) = other.vars.get(name) {
                v.set(&o.as_tensor().copy()?)?;
            }
        }
        for (name, n) in other.counters() {
            self.set_counter(&name, n);
        }
        Ok(())
    }

    /// Dtype of every f32 entry.
    pub fn dtype(&self) -> DType {
        DType::F32
    }
}
