"""Settings of `lcr train`: the dataclasses a `train` config is checked against, the checks
between them (`settings_from_config`), and the model config with the training loss weights."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from lcr_core.errors import ConfigError
from lcr_core.lcrnet import augment as aug
from lcr_core.lcrnet import train_data as td
from lcr_core.lcrnet.model import ModelConfig

STRATEGIES = ("registration", "linear_probe", "fine_tune", "end_to_end")


@dataclass
class OptimizerSettings:
    lr: float = 1e-4
    weight_decay: float = 0.0
    decay: float = 0.95  # learning rate x decay ...
    decay_every: int = 4  # ... every this many epochs
    grad_clip: float | None = None


@dataclass
class LossWeights:
    """The official weights; they apply to training only and are not stored in the model config."""

    sparse: float = 1.0
    dense: float = 5.0
    penalty: float = 1.0
    keypoint: float = 0.25  # for each of L_s1 and L_s2
    triplet: float = 1.0
    triplet_margin: float = 0.5
    # linear_probe only, not in the paper (0: off): `losses.batch_triplet_loss`, every anchor's
    # hardest positive against every anchor's hardest negative of the step, with this weight and margin
    batch_triplet: float = 0.0
    batch_triplet_margin: float = 0.5
    batch_triplet_positive: str = "hardest"  # hardest | nearest (the positive a top-1 retrieval returns)


@dataclass
class RetrievalSettings:
    batch: int = 6  # anchors per step (linear_probe)
    positives: int = 6
    negatives: int = 6
    max_cached: int | None = None  # scans whose features are cached (None: every training scan)
    # linear_probe, new runs only: NetVLAD clusters by k-means on the cached features before the
    # first step (a randomly initialised head gives every place almost the same descriptor)
    init_clusters: bool = True
    init_sharpness: float = 100.0  # nearest / second-nearest cluster weight at init
    # linear_probe, new runs only: draw the global head afresh (seeded) before the k-means start, so a
    # probe can start from a checkpoint that already has a trained head (weights/lcrnet_sim.pt)
    reset_head: bool = False
    # linear_probe, new runs only, not in the paper: after the k-means start, the projection is the
    # PCA whitening of the VLAD vectors of every cached scan (`NetVLAD.init_whitening`), in closed
    # form; with epochs: 0 that is the whole stage 2
    whiten: bool = False
    # copies of each cached scan at a random yaw whose VLAD vectors join the whitening's fit (each
    # copy is encoded once more: ~0.1 s a scan): directions that turn with the sensor then count as
    # variation, not as what sets places apart (revisits in the other direction)
    whiten_yaw_copies: int = 0
    # linear_probe: decay per step of an exponential moving average of the head's weights (0: off);
    # validation, best.pt and model_last.pt then hold the average, which moves less from step to step
    ema: float = 0.0
    select_by: str = "auc"  # checkpoint choice: mean over the validation sequences of auc | f1max | recall_at_1


@dataclass
class TrainSettings:
    strategy: str = "registration"
    output_dir: str = "outputs/train"
    seed: int = 0
    threads: int = 1
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    amp: str = "bf16"  # bf16 | fp16 | none; only on CUDA
    resume: bool = False
    # with resume=true and no last.pt in output_dir: the training state to continue from (a checkpoint
    # committed by a run on another machine); copied into output_dir first
    resume_from: str | None = None
    init: str | None = None  # model checkpoint to start from (stage 2 starts from stage 1)
    epochs: int = 40
    steps_per_epoch: int | None = None  # None: every mined pair (or anchor) once
    save_every_steps: int = 0  # also write last.pt / model_last.pt mid-epoch
    log_every: int = 10
    progress: bool = True
    validate: bool = True
    optimizer: OptimizerSettings = field(default_factory=OptimizerSettings)
    loss: LossWeights = field(default_factory=LossWeights)
    augment: aug.AugmentSettings = field(default_factory=aug.AugmentSettings)
    data: td.DataSettings = field(default_factory=td.DataSettings)
    retrieval: RetrievalSettings = field(default_factory=RetrievalSettings)


def settings_from_config(cfg) -> tuple[TrainSettings, ModelConfig]:
    """Split a composed `train` config into the training settings and the model config."""
    from omegaconf import OmegaConf

    from lcr_core.config import check_section

    if "model" not in cfg or cfg.model is None:
        raise ConfigError("train config: no 'model' (add '- model: small' to its defaults or model=small)")
    model_cfg = ModelConfig.from_dict(cfg.model)
    rest = OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "model"])
    settings = check_section(rest, TrainSettings, "train")
    for key in ("train", "val", "report"):  # preset ranges (rand-train-0..63) become one entry each
        setattr(settings.data, key, td.expand_sources(getattr(settings.data, key), f"train.data.{key}"))
    if settings.strategy not in STRATEGIES:
        raise ConfigError(f"train.strategy={settings.strategy!r}; choices: {', '.join(STRATEGIES)}")
    if settings.amp not in ("bf16", "fp16", "none"):
        raise ConfigError(f"train.amp={settings.amp!r}; choices: bf16, fp16, none")
    if settings.strategy == "end_to_end" and settings.init:
        raise ConfigError("train.init: the end_to_end strategy trains from scratch; use fine_tune to start from "
                          f"{settings.init}")
    if not settings.data.train:
        raise ConfigError("train.data.train: no training sources")
    from lcr_core.lcrnet.validation import RETRIEVAL_METRICS

    if settings.retrieval.select_by not in RETRIEVAL_METRICS:
        raise ConfigError(f"train.retrieval.select_by={settings.retrieval.select_by!r}; choices: "
                          + ", ".join(RETRIEVAL_METRICS))
    if settings.loss.batch_triplet and settings.strategy != "linear_probe":
        raise ConfigError(f"train.loss.batch_triplet={settings.loss.batch_triplet}: only the linear_probe strategy "
                          f"has batches of anchors (strategy {settings.strategy!r})")
    if settings.loss.batch_triplet_positive not in ("hardest", "nearest"):
        raise ConfigError(f"train.loss.batch_triplet_positive={settings.loss.batch_triplet_positive!r}; choices: "
                          "hardest, nearest")
    if settings.retrieval.ema and (settings.strategy != "linear_probe" or not 0.0 < settings.retrieval.ema < 1.0):
        raise ConfigError(f"train.retrieval.ema={settings.retrieval.ema}: a decay in (0, 1), for the linear_probe "
                          f"strategy only (strategy {settings.strategy!r})")
    if settings.retrieval.whiten_yaw_copies < 0 or (settings.retrieval.whiten_yaw_copies and not settings.retrieval.whiten):
        raise ConfigError(f"train.retrieval.whiten_yaw_copies={settings.retrieval.whiten_yaw_copies}: a count >= 0, "
                          "used with retrieval.whiten=true")
    for flag in ("reset_head", "whiten"):
        if getattr(settings.retrieval, flag) and settings.strategy != "linear_probe":
            raise ConfigError(f"train.retrieval.{flag}: only for the linear_probe strategy (strategy "
                              f"{settings.strategy!r})")
    _check_augment(settings.augment)
    _check_not_held_out(settings.data)
    return settings, model_cfg


def _check_augment(a: aug.AugmentSettings) -> None:
    if len(a.scale) != 2:
        raise ConfigError(f"train.augment.scale must be [low, high], got {a.scale}")
    for key in ("decimate_prob", "sector_prob", "crop_prob", "dropout_prob"):
        if not 0.0 <= getattr(a, key) <= 1.0:
            raise ConfigError(f"train.augment.{key}={getattr(a, key)}: a probability in [0, 1]")
    for key, lo, hi in (("sector_deg", 0.0, 360.0), ("crop_range", 0.0, float("inf")), ("dropout", 0.0, 1.0)):
        v = getattr(a, key)
        if len(v) != 2 or not lo <= v[0] <= v[1] <= hi:
            raise ConfigError(f"train.augment.{key} must be [low, high] within [{lo:g}, {hi:g}], got {v}")
    if not a.decimate_factors or any(int(k) < 1 for k in a.decimate_factors):
        raise ConfigError(f"train.augment.decimate_factors must be ring strides >= 1, got {a.decimate_factors}")


def _check_not_held_out(data: td.DataSettings) -> None:
    """Held-out randomized sequences are for evaluation only: neither training nor the validation
    that picks best.pt may read them."""
    from lcr_core.data.sim.randomized import check_not_held_out

    for key in ("train", "val"):
        for k, entry in enumerate(getattr(data, key) or []):
            preset = entry.get("preset") if hasattr(entry, "get") else None
            if preset is not None:
                check_not_held_out(str(preset), f"train.data.{key}[{k}] {dict(entry)}")


def loss_config(model_cfg: ModelConfig, weights: LossWeights) -> ModelConfig:
    return dataclasses.replace(model_cfg, sparse_weight=weights.sparse, dense_weight=weights.dense,
                               penalty_weight=weights.penalty, keypoint_weight=weights.keypoint,
                               triplet_weight=weights.triplet, triplet_margin=weights.triplet_margin)
