"""`lcr train`: LCR-Net's training strategies, resumable, with logs and validation.

Strategies (the paper's ablation on how to train the two heads):
- registration: stage 1, the registration branch on continuous + loop pairs (global head frozen).
- linear_probe: stage 2, semi-online: backbone frozen, encoder features of positives and negatives
  extracted once and cached, anchors encoded online with augmentation, only the global head learns
  (lazy triplet over N_p positives and N_n negatives per anchor).
- fine_tune: stage 2 updating the whole network (registration losses + triplet), from `init`.
- end_to_end: both heads from scratch, registration losses + triplet, 1 positive and 1 negative.

Outputs in `output_dir`: config.yaml (resolved), last.pt (full state for `resume=true`),
model_last.pt and best.pt (model checkpoints as `checkpoint.load` reads them), steps.csv,
epochs.csv, history.json, summary.json.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io as _io
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lcr_core import se3
from lcr_core.errors import ConfigError, DataError
from lcr_core.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from lcr_core.lcrnet import augment as aug
from lcr_core.lcrnet import train_data as td
from lcr_core.lcrnet.model import LCRNet, ModelConfig, compute_losses
from lcr_core.lcrnet.preprocess import build_pyramid
from lcr_core.lcrnet.validation import (
    encoder_features,
    retrieval_val_scans,
    selection_key,
    validate_registration,
    validate_retrieval,
)

STRATEGIES = ("registration", "linear_probe", "fine_tune", "end_to_end")
STATE_VERSION = 1


# ---- settings ---------------------------------------------------------------------------------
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
    if len(settings.augment.scale) != 2:
        raise ConfigError(f"train.augment.scale must be [low, high], got {settings.augment.scale}")
    return settings, model_cfg


# ---- distributed / device ---------------------------------------------------------------------
@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str) -> Dist:
    """One process per GPU under `torchrun` (WORLD_SIZE > 1): NCCL on CUDA, gloo on CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and world > 1:
        device = f"cuda:{local}"
    dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"train.device={device}: CUDA is not available on this machine")
        torch.cuda.set_device(dev)
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    rank = torch.distributed.get_rank() if world > 1 else 0
    return Dist(rank, world, local, dev)


def _barrier(dist: Dist) -> None:
    if dist.world > 1:
        torch.distributed.barrier()


# ---- the per-step modules (one forward per step, so DistributedDataParallel can wrap them) ------
def loss_config(model_cfg: ModelConfig, weights: LossWeights) -> ModelConfig:
    return dataclasses.replace(model_cfg, sparse_weight=weights.sparse, dense_weight=weights.dense,
                               penalty_weight=weights.penalty, keypoint_weight=weights.keypoint,
                               triplet_weight=weights.triplet, triplet_margin=weights.triplet_margin)


class RegistrationStep(nn.Module):
    def __init__(self, model: LCRNet, loss_cfg: ModelConfig, weights: LossWeights | None = None):
        super().__init__()
        self.model, self.loss_cfg = model, loss_cfg

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        m = self.model
        T = batch["transform"]
        out = m.match(m.encode(batch["pyramid_a"]), m.encode(batch["pyramid_b"]), gt_transform=T)
        return compute_losses(self.loss_cfg, m.roformer.uses_penalty, out, {"transform": T})


class JointStep(nn.Module):
    """Registration losses on (anchor, positive) plus the triplet with one negative."""

    def __init__(self, model: LCRNet, loss_cfg: ModelConfig, weights: LossWeights | None = None):
        super().__init__()
        self.model, self.loss_cfg = model, loss_cfg

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        m = self.model
        T = batch["transform"]
        fa, fp = m.encode(batch["pyramid_a"]), m.encode(batch["pyramid_b"])
        negative = m.encode(batch["pyramid_n"], dense=False).descriptor
        out = m.match(fa, fp, gt_transform=T)
        return compute_losses(self.loss_cfg, m.roformer.uses_penalty, out,
                              {"transform": T, "negatives": negative[None]})


class ProbeStep(nn.Module):
    """Semi-online linear probe: anchors through the frozen encoder now, positives and negatives
    from cached encoder features; only the global head carries gradients."""

    def __init__(self, model: LCRNet, loss_cfg: ModelConfig, weights: LossWeights | None = None):
        super().__init__()
        self.model, self.loss_cfg = model, loss_cfg
        self.weights = weights or LossWeights()

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        from lcr_core.lcrnet.losses import batch_triplet_loss, hardest_distances, triplet_loss

        m = self.model
        with torch.no_grad():
            anchors = [m.encoder(p)[-1] for p in batch["anchors"]]
        head = m.global_head
        d_a = head(torch.cat(anchors), torch.tensor([len(a) for a in anchors]))
        B = len(anchors)
        d_p = head(batch["pos_feats"], batch["pos_lengths"]).view(B, -1, d_a.shape[-1])
        d_n = head(batch["neg_feats"], batch["neg_lengths"]).view(B, -1, d_a.shape[-1])
        loss = self.loss_cfg.triplet_weight * triplet_loss(d_a, d_p, d_n, margin=self.loss_cfg.triplet_margin)
        out = {"triplet": loss}
        w = self.weights
        if w.batch_triplet:
            out["batch_triplet"] = w.batch_triplet * batch_triplet_loss(d_a, d_p, d_n, margin=w.batch_triplet_margin,
                                                                        positive=w.batch_triplet_positive)
        with torch.no_grad():  # logged: a collapsed head shows as both distances near 0
            pos_d, neg_d = hardest_distances(d_a, d_p, d_n)
        return {**out, "total": sum(out.values()), "pos_dist": pos_d.mean(), "neg_dist": neg_d.mean()}


# ---- items (built in the data loader: augmentation and pyramids) ----------------------------------
class _Items(torch.utils.data.Dataset):
    def __init__(self, sequences: list[td.SequenceData], model_cfg: ModelConfig, augment: aug.AugmentSettings,
                 seed: int, epoch: int, start: int = 0):
        self.sequences, self.cfg, self.augment = sequences, model_cfg, augment
        self.seed, self.epoch, self.start = seed, epoch, start

    def pyramid(self, points: np.ndarray):
        c = self.cfg
        return build_pyramid([points], c.voxel_size, c.num_levels, c.radius_factor, c.neighbor_limits)

    def rng(self, k: int) -> np.random.Generator:
        # per (seed, epoch, position): identical after a resume, independent of worker count
        return np.random.default_rng([self.seed, 23, self.epoch + 1, k])


class PairItems(_Items):
    """Registration pairs (a -> b) of one epoch."""

    def __init__(self, sequences, pairs: td.PairSet, order: np.ndarray, model_cfg, augment, seed, epoch, start=0):
        super().__init__(sequences, model_cfg, augment, seed, epoch, start)
        self.pairs, self.order = pairs, order

    def __len__(self) -> int:
        return max(0, len(self.order) - self.start)

    def __getitem__(self, k: int) -> dict:
        k += self.start
        s, i, j = (int(x) for x in self.pairs.rows[self.order[k]])
        seq = self.sequences[s]
        a, b, T = aug.augment_pair(seq.points(i), seq.points(j), seq.relative(i, j), self.rng(k), self.augment)
        return {"pyramid_a": self.pyramid(a), "pyramid_b": self.pyramid(b),
                "transform": torch.as_tensor(T, dtype=torch.float32), "meta": (seq.name, i, j)}


class TripletItems(_Items):
    """fine_tune / end_to_end: an anchor, one positive (registered to it) and one negative."""

    def __init__(self, sequences, places: td.PlaceIndex, order: np.ndarray, model_cfg, augment, seed, epoch,
                 start=0):
        super().__init__(sequences, model_cfg, augment, seed, epoch, start)
        self.places, self.order = places, order

    def __len__(self) -> int:
        return max(0, len(self.order) - self.start)

    def __getitem__(self, k: int) -> dict:
        k += self.start
        rng = self.rng(k)
        anchor = int(self.order[k])
        positive = int(rng.choice(self.places.positives[anchor]))
        negative = int(self.places.sample_negatives(anchor, 1, rng)[0])
        (s, i), (_, j), (sn, n) = self.places.scans[anchor], self.places.scans[positive], self.places.scans[negative]
        seq = self.sequences[s]
        a, b, T = aug.augment_pair(seq.points(i), seq.points(j), seq.relative(i, j), rng, self.augment)
        neg = aug.augment_cloud(self.sequences[sn].points(n), rng, self.augment)
        return {"pyramid_a": self.pyramid(a), "pyramid_b": self.pyramid(b), "pyramid_n": self.pyramid(neg),
                "transform": torch.as_tensor(T, dtype=torch.float32), "meta": (seq.name, i, j)}


class ProbeItems(_Items):
    """linear_probe: `batch` anchors per item with ids of their cached positives and negatives."""

    def __init__(self, sequences, places: td.PlaceIndex, order: np.ndarray, cached: np.ndarray,
                 settings: RetrievalSettings, model_cfg, augment, seed, epoch, start=0):
        super().__init__(sequences, model_cfg, augment, seed, epoch, start)
        self.places, self.order, self.cached, self.rs = places, order, cached, settings
        self.in_cache = np.zeros(len(places.scans), bool)
        self.in_cache[cached] = True

    def __len__(self) -> int:
        return max(0, len(self.order) // self.rs.batch - self.start)

    def __getitem__(self, k: int) -> dict:
        k += self.start
        rng = self.rng(k)
        anchors = self.order[k * self.rs.batch:(k + 1) * self.rs.batch]
        pyramids, pos, neg = [], [], []
        for a in anchors:
            s, i = self.places.scans[a]
            pyramids.append(self.pyramid(aug.augment_cloud(self.sequences[s].points(i), rng, self.augment)))
            cands = self.places.positives[a][self.in_cache[self.places.positives[a]]]
            pos.append(rng.choice(cands, self.rs.positives, replace=self.rs.positives > len(cands)))
            neg.append(self.places.sample_negatives(int(a), self.rs.negatives, rng, self.cached))
        return {"anchors": pyramids, "positives": np.array(pos), "negatives": np.array(neg)}


def _worker_init(_):
    torch.set_num_threads(1)


# ---- logs and checkpoints -----------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = _io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _torch_save(path: Path, obj) -> None:
    buf = _io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def save_model(path: Path, model: LCRNet, extra: dict, half: bool = False) -> Path:
    """A model checkpoint in `checkpoint.read`'s format (fp16 storage with `half`: half the size;
    `checkpoint.load` casts back to the model's float32)."""
    from lcr_core.lcrnet.checkpoint import FORMAT_VERSION

    state = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu())
             for k, v in model.state_dict().items()}
    _torch_save(path, {"format_version": FORMAT_VERSION, "config": model.config.to_dict(), "state_dict": state,
                       "extra": dict(extra)})
    return path


def _rng_state() -> dict:
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


@dataclass
class TrainState:
    epoch: int = 0  # completed epochs
    step: int = 0  # optimizer steps so far
    step_in_epoch: int = 0  # items of the current epoch already consumed
    seconds: float = 0.0  # training time so far (over resumes)
    best_key: list | None = None
    best_epoch: int | None = None
    best_metrics: dict = field(default_factory=dict)
    epoch_sums: dict = field(default_factory=dict)
    epoch_count: int = 0
    skipped: int = 0
    epochs: list = field(default_factory=list)  # per-epoch rows (mean losses + validation)
    steps: list = field(default_factory=list)  # per-log-interval rows


# ---- the trainer ----------------------------------------------------------------------------------
class Trainer:
    def __init__(self, settings: TrainSettings, model_cfg: ModelConfig, resolved_config=None,
                 log=print):
        self.s, self.model_cfg, self.log = settings, model_cfg, log
        self.resolved_config = resolved_config
        torch.set_num_threads(max(1, int(settings.threads)))
        self.dist = setup_distributed(settings.device)
        self.out = Path(settings.output_dir)
        random.seed(settings.seed)
        np.random.seed(settings.seed)
        torch.manual_seed(settings.seed)
        self.model = self._build_model().to(self.dist.device)
        self.trainable = self._set_trainable()
        opt = settings.optimizer
        self.optimizer = torch.optim.Adam(self.trainable, lr=opt.lr, weight_decay=opt.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.optimizer, step_size=max(1, opt.decay_every),
                                                         gamma=opt.decay)
        cuda = self.dist.device.type == "cuda"
        self.amp_dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(settings.amp) if cuda else None
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp_dtype is torch.float16)
        self.state = TrainState()
        self.loss_cfg = loss_config(model_cfg, settings.loss)
        step_cls = {"registration": RegistrationStep, "linear_probe": ProbeStep}.get(settings.strategy, JointStep)
        self.step_module: nn.Module = step_cls(self.model, self.loss_cfg, settings.loss)
        if self.dist.world > 1:
            ids = [self.dist.device.index] if cuda else None
            # the descriptor (registration) or the decoder (probe) can be outside a step's loss
            self.step_module = nn.parallel.DistributedDataParallel(self.step_module, device_ids=ids,
                                                                   find_unused_parameters=True)
        self._prepare_data()

    # ---- setup
    def _build_model(self) -> LCRNet:
        s = self.s
        if s.init:
            from lcr_core.lcrnet import checkpoint

            self.log(f"train: starting from {s.init}")
            return checkpoint.load(s.init, config=self.model_cfg)
        if s.strategy in ("linear_probe", "fine_tune"):
            self.log(f"train: warning: strategy {s.strategy} without train.init starts from a random backbone")
        return LCRNet(self.model_cfg)

    def _set_trainable(self) -> list[nn.Parameter]:
        s, m = self.s.strategy, self.model
        for p in m.parameters():
            p.requires_grad_(s in ("fine_tune", "end_to_end"))
        if s == "registration":
            for name, p in m.named_parameters():
                p.requires_grad_(not name.startswith("global_head."))
        elif s == "linear_probe":
            for p in m.global_head.parameters():
                p.requires_grad_(True)
        params = [p for p in m.parameters() if p.requires_grad]
        if not params:
            raise ConfigError(f"train.strategy={s}: nothing to train")
        return params

    def _prepare_data(self) -> None:
        d = self.s.data
        say = self.log if self.dist.main else None
        self.train_seqs = td.prepare_all(d.train, d, say)
        self.val_seqs = td.prepare_all(d.val, d, say) if self.s.validate else []
        if self.s.strategy == "registration":
            self.pairs = td.registration_pairs(self.train_seqs, d)
            if not len(self.pairs):
                raise DataError("train: no registration pairs in data.train (check stride, continuous, loop_distance)")
            n_loop = int(self.pairs.is_loop.sum())
            self.log(f"train: {len(self.pairs)} registration pairs ({n_loop} loop, {len(self.pairs) - n_loop} "
                     f"continuous) from {len(self.train_seqs)} sequences")
        else:
            self.places = td.place_index(self.train_seqs, d)
            self.anchors = self.places.anchors()
            if not len(self.anchors):
                raise DataError(f"train: no scan of data.train has a positive (overlap > {d.positive_overlap})")
            self.log(f"train: {len(self.places.scans)} scans, {len(self.anchors)} with positives")
        self.val_rows = None
        self.val_places = None
        if self.val_seqs:
            self.val_pairs = td.registration_pairs(self.val_seqs, d)
            self.val_rows = td.fixed_subset(self.val_pairs, d.val_pairs, self.s.seed) if len(self.val_pairs) else None
            if self.s.strategy != "registration":
                self.val_places = td.place_index(self.val_seqs, d)
                self.val_scans = retrieval_val_scans(self.val_places, d.val_scans)
        self.val_features = None  # linear_probe: the frozen encoder's features of the validation scans
        self.ema: dict[str, torch.Tensor] | None = None  # linear_probe: the head's averaged weights

    # ---- resume
    def state_dict(self) -> dict:
        return {"version": STATE_VERSION, "strategy": self.s.strategy, "model_config": self.model_cfg.to_dict(),
                "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
                "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
                "scaler": self.scaler.state_dict(), "train": dataclasses.asdict(self.state), "rng": _rng_state(),
                "ema": None if self.ema is None else {k: v.detach().cpu() for k, v in self.ema.items()}}

    def load_state(self, path: Path) -> None:
        from lcr_core.lcrnet.checkpoint import config_mismatch

        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:
            raise DataError(f"{path}: cannot read the training state ({exc})") from exc
        if ckpt.get("version") != STATE_VERSION or ckpt.get("strategy") != self.s.strategy:
            raise DataError(f"{path}: a training state of strategy {ckpt.get('strategy')!r} (version "
                            f"{ckpt.get('version')}); this run is {self.s.strategy!r}")
        diff = config_mismatch(ckpt["model_config"], self.model_cfg)
        if diff:
            raise ConfigError(f"{path}: the model config differs from the saved run: "
                              + "; ".join(f"{k}: saved {a!r} vs now {b!r}" for k, (a, b) in diff.items()))
        self.model.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.scheduler.load_state_dict(ckpt["scheduler"])
        self.scaler.load_state_dict(ckpt["scaler"])
        self.state = TrainState(**ckpt["train"])
        _set_rng_state(ckpt["rng"])
        if self.s.retrieval.ema and ckpt.get("ema") is not None:
            self.ema = {k: v.to(self.dist.device) for k, v in ckpt["ema"].items()}

    def save(self, best: bool = False) -> None:
        if not self.dist.main:
            return
        extra = {"strategy": self.s.strategy, "epoch": self.state.epoch, "step": self.state.step,
                 "metrics": self.state.epochs[-1] if self.state.epochs else {}}
        with self._averaged_head():
            save_model(self.out / "model_last.pt", self.model, extra)
            if best:
                save_model(self.out / "best.pt", self.model, extra)
        _torch_save(self.out / "last.pt", self.state_dict())
        self.write_logs()

    @contextlib.contextmanager
    def _averaged_head(self):
        """The global head holds the averaged weights inside the block (retrieval.ema), its own after."""
        if self.ema is None:
            yield
            return
        params = dict(self.model.global_head.named_parameters())
        own = {k: p.detach().clone() for k, p in params.items()}
        try:
            with torch.no_grad():
                for k, p in params.items():
                    p.copy_(self.ema[k])
            yield
        finally:
            with torch.no_grad():
                for k, p in params.items():
                    p.copy_(own[k])

    def _update_ema(self) -> None:
        decay = self.s.retrieval.ema
        with torch.no_grad():
            for k, p in self.model.global_head.named_parameters():
                self.ema[k].mul_(decay).add_(p.detach(), alpha=1.0 - decay)

    def write_logs(self) -> None:
        if self.state.steps:
            _write_csv(self.out / "steps.csv", self.state.steps)
        if self.state.epochs:
            _write_csv(self.out / "epochs.csv", self.state.epochs)
        atomic_write_json(self.out / "history.json", {"epochs": self.state.epochs, "best_epoch": self.state.best_epoch,
                                                      "best_metrics": self.state.best_metrics,
                                                      "skipped_steps": self.state.skipped})

    # ---- epoch contents
    def _order(self, epoch: int) -> np.ndarray:
        s = self.s
        if s.strategy == "registration":
            order = td.epoch_order(self.pairs, epoch, s.seed, s.steps_per_epoch, s.data.loop_fraction)
        else:
            rng = np.random.default_rng([s.seed, 13, epoch])
            per = s.retrieval.batch if s.strategy == "linear_probe" else 1
            n = len(self.anchors) if s.steps_per_epoch is None else s.steps_per_epoch * per
            order = np.resize(rng.permutation(self.anchors), n)
        return order[self.dist.rank::self.dist.world]

    def _items(self, epoch: int, start: int) -> torch.utils.data.Dataset:
        s = self.s
        order = self._order(epoch)
        if s.strategy == "registration":
            return PairItems(self.train_seqs, self.pairs, order, self.model_cfg, s.augment, s.seed, epoch, start)
        if s.strategy == "linear_probe":
            return ProbeItems(self.train_seqs, self.places, order, self.cached_ids, s.retrieval, self.model_cfg,
                              s.augment, s.seed, epoch, start)
        return TripletItems(self.train_seqs, self.places, order, self.model_cfg, s.augment, s.seed, epoch, start)

    @torch.no_grad()
    def _cache_features(self) -> None:
        """Encoder features of every cached scan, once (the backbone is frozen); kept on disk so a
        resumed run does not extract them again."""
        s = self.s
        rng = np.random.default_rng([s.seed, 17])
        n = len(self.places.scans)
        ids = np.arange(n) if s.retrieval.max_cached is None or s.retrieval.max_cached >= n else \
            np.sort(rng.choice(n, s.retrieval.max_cached, replace=False))
        # anchors need a cached positive
        has = np.array([np.isin(self.places.positives[a], ids).any() for a in self.anchors], bool)
        if not has.any():
            raise DataError("linear_probe: no anchor has a positive among the cached scans (raise "
                            "retrieval.max_cached)")
        self.anchors = self.anchors[has]
        path = self.out / "features.pt"
        if path.is_file():
            saved = torch.load(path, map_location="cpu", weights_only=True)
            if np.array_equal(saved["ids"].numpy(), ids):
                self.cached_ids, self.features = ids, saved["features"]
                self.log(f"train: {len(ids)} cached scan features read from {path}")
                return
        self.model.eval()
        feats, start = [], time.perf_counter()
        for k, gid in enumerate(ids):
            feats.append(self._coarsest_features(gid).half().cpu())
            if (k % 50 == 49 or k == len(ids) - 1) and self.dist.main:
                self.log(f"train: features of {k + 1}/{len(ids)} scans ({time.perf_counter() - start:.0f} s)")
        self.cached_ids, self.features = ids, feats
        if self.dist.main:
            _torch_save(path, {"ids": torch.as_tensor(ids), "features": feats})

    def _coarsest_features(self, gid: int, yaw: float = 0.0) -> torch.Tensor:
        """The frozen encoder's coarsest features of training scan `gid`, turned by `yaw` (rad) first."""
        seq, f = self.places.scans[gid]
        points = self.train_seqs[seq].points(int(f))
        if yaw:
            points = (points @ se3.rot_z(yaw)[:3, :3].T.astype(np.float32)).astype(np.float32)
        return self.model.encoder(self.model.pyramid(points))[-1]

    def _broadcast_head(self) -> None:
        """Rank 0's global head on every rank (its start is seeded, but keep the ranks bit-identical)."""
        if self.dist.world > 1:
            for p in self.model.global_head.parameters():
                torch.distributed.broadcast(p.data, 0)

    def _reset_head(self) -> None:
        """The global head's parameters as a new model of this config draws them (seeded by train.seed)."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.s.seed)
            fresh = LCRNet(self.model_cfg).global_head.state_dict()
        self.model.global_head.load_state_dict(fresh)
        self.log("train: global head drawn afresh (retrieval.reset_head)")

    def _init_clusters(self) -> None:
        from lcr_core.lcrnet.global_head import assignment_entropy

        head = self.model.global_head
        sample = torch.cat([f.float() for f in self.features[::max(1, len(self.features) // 200)]]).to(self.dist.device)
        before = assignment_entropy(head, sample)
        info = head.init_from_features(sample, sharpness=self.s.retrieval.init_sharpness, seed=self.s.seed)
        self._broadcast_head()
        self.log(f"train: NetVLAD clusters from k-means on {len(sample)} cached features: assignment entropy "
                 f"{before:.3f} -> {info['entropy']:.3f} (1 = uniform), alpha {info['alpha']:.1f}")

    @torch.no_grad()
    def _init_whitening(self) -> None:
        head, dev = self.model.global_head, self.dist.device
        vlads = [head.vlad(f.float().to(dev)) for f in self.features]
        copies, start = self.s.retrieval.whiten_yaw_copies, time.perf_counter()
        for k, gid in enumerate(np.repeat(self.cached_ids, copies)):
            yaw = np.random.default_rng([self.s.seed, 29, k]).uniform(0.0, 2.0 * np.pi)
            vlads.append(head.vlad(self._coarsest_features(int(gid), yaw)))
            if (k % 200 == 199 or k == len(self.cached_ids) * copies - 1) and self.dist.main:
                self.log(f"train: whitening, {k + 1}/{len(self.cached_ids) * copies} scans at a random yaw "
                         f"({time.perf_counter() - start:.0f} s)")
        vlads = torch.cat(vlads)
        try:
            info = head.init_whitening(vlads)
        except ValueError as exc:
            raise ConfigError(f"train.retrieval.whiten: {exc} (cache more scans: retrieval.max_cached, "
                              "or more training frames)") from None
        self._broadcast_head()
        self.log(f"train: projection = PCA whitening of {info['scans']} VLAD vectors ({len(self.features)} cached "
                 f"scans, {copies} more of each at a random yaw; {info['explained']:.1%} of their variance kept)")

    def _probe_batch(self, batch: dict) -> dict:
        lookup = {int(g): k for k, g in enumerate(self.cached_ids)}
        dev = self.dist.device

        def gather(ids: np.ndarray):
            fs = [self.features[lookup[int(g)]] for g in ids.reshape(-1)]
            return torch.cat(fs).float().to(dev), torch.tensor([len(f) for f in fs])

        pf, pl = gather(batch["positives"])
        nf, nl = gather(batch["negatives"])
        return {"anchors": [p.to(dev) for p in batch["anchors"]], "pos_feats": pf, "pos_lengths": pl,
                "neg_feats": nf, "neg_lengths": nl}

    def _to_device(self, batch: dict) -> dict:
        if self.s.strategy == "linear_probe":
            return self._probe_batch(batch)
        dev = self.dist.device
        return {k: (v.to(dev) if hasattr(v, "to") else v) for k, v in batch.items()}

    # ---- one step
    def train_step(self, batch: dict) -> dict[str, float] | None:
        self.model.train()
        if self.s.strategy == "linear_probe":
            self.model.encoder.eval()
        batch = self._to_device(batch)
        autocast = torch.autocast("cuda", dtype=self.amp_dtype) if self.amp_dtype else contextlib.nullcontext()
        with autocast:
            losses = self.step_module(batch)
        total = losses["total"].float()
        finite = torch.isfinite(total)
        if self.dist.world > 1:  # every rank must take the same branch
            flag = finite.to(torch.float32).reshape(1)
            torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MIN)
            finite = bool(flag.item())
            if not finite:  # a zero backward keeps DDP's gradient hooks in step on every rank
                total = sum(p.sum() for p in self.trainable) * 0.0
        if not finite:
            self.state.skipped += 1
            self.optimizer.zero_grad(set_to_none=True)
            if self.dist.world > 1:
                total.backward()
            return None
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        if self.s.optimizer.grad_clip:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.trainable, self.s.optimizer.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        if self.ema is not None:
            self._update_ema()
        return {k: float(v.detach().float()) for k, v in losses.items()}

    # ---- validation
    def validate(self) -> dict:
        metrics: dict = {}
        if self.val_rows is not None and self.s.strategy != "linear_probe":
            metrics.update(validate_registration(self.model, self.val_seqs, self.val_pairs, self.val_rows,
                                                 self.dist.device))
        if self.val_places is not None:
            if self.s.strategy == "linear_probe" and self.val_features is None:
                self.val_features = encoder_features(self.model, self.val_places, self.val_scans, self.dist.device)
            metrics.update(validate_retrieval(self.model, self.val_places, self.val_scans, self.s.data.min_time_gap,
                                              self.dist.device, self.val_features))
        return metrics

    def _validate_start(self) -> None:
        """Epoch 0 of a probe: the head as initialised (k-means clusters), a checkpoint candidate like
        any epoch, so training is kept only when it beats its own start."""
        st = self.state
        with self._averaged_head():
            metrics = self.validate() if self.dist.main else {}
        _barrier(self.dist)
        st.epochs.append({"epoch": 0, "step": 0, "lr": self.optimizer.param_groups[0]["lr"],
                          **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in metrics.items()}})
        st.best_key, st.best_epoch, st.best_metrics = list(selection_key(self.s.strategy, metrics,
                                                                         self.s.retrieval.select_by)), 0, metrics
        self.save(best=True)
        self.log("train: epoch 0 (as initialised): " + ", ".join(f"{k} {v:.3f}" for k, v in metrics.items()
                                                                  if isinstance(v, float)))

    # ---- the loop
    def fit(self) -> dict:
        s, st = self.s, self.state
        if self.dist.main:
            self.out.mkdir(parents=True, exist_ok=True)
            if self.resolved_config is not None:
                from lcr_core.config import save as save_config

                save_config(self.resolved_config, self.out / "config.yaml")
        last = self.out / "last.pt"
        if s.resume and last.is_file():
            self.load_state(last)
            st = self.state
            self.log(f"train: resumed {last} at epoch {st.epoch + 1} (step {st.step}, "
                     f"{st.step_in_epoch} items into the epoch)")
        elif s.resume:
            self.log(f"train: resume=true but {last} does not exist: starting a new run")
        elif last.is_file():
            raise ConfigError(f"{self.out} holds a training run already; use resume=true to continue it or choose "
                              "another output_dir")
        if s.strategy == "linear_probe":
            self._cache_features()
            if s.retrieval.reset_head and st.step == 0 and st.epoch == 0:
                self._reset_head()
            if s.retrieval.init_clusters and st.step == 0 and st.epoch == 0:
                self._init_clusters()
            if s.retrieval.whiten and st.step == 0 and st.epoch == 0:
                self._init_whitening()
            if s.retrieval.ema and self.ema is None:
                self.ema = {k: p.detach().clone() for k, p in self.model.global_head.named_parameters()}
            if s.validate and self.val_places is not None and not st.epochs:
                self._validate_start()
        started = time.perf_counter()
        seconds0 = st.seconds
        for epoch in range(st.epoch, s.epochs):
            items = self._items(epoch, st.step_in_epoch)
            loader = torch.utils.data.DataLoader(items, batch_size=None, shuffle=False, num_workers=s.data.num_workers,
                                                 worker_init_fn=_worker_init if s.data.num_workers else None)
            total_items = len(items) + st.step_in_epoch
            epoch_started = time.perf_counter()
            with _Progress(s.progress and self.dist.main, f"epoch {epoch + 1}/{s.epochs}", total_items,
                           st.step_in_epoch, self.log) as bar:
                for batch in loader:
                    try:
                        losses = self.train_step(batch)
                    except (RuntimeError, ValueError, IndexError) as exc:
                        if self.dist.world > 1 or not _recoverable(exc):
                            raise
                        self.log(f"train: skipped an item of epoch {epoch + 1} ({batch.get('meta')}): {exc}")
                        losses, st.skipped = None, st.skipped + 1
                    st.step_in_epoch += 1
                    if losses is not None:
                        st.step += 1
                        for k, v in losses.items():
                            st.epoch_sums[k] = st.epoch_sums.get(k, 0.0) + v
                        st.epoch_count += 1
                        if st.step % max(1, s.log_every) == 0:
                            row = {"epoch": epoch + 1, "step": st.step, "lr": self.optimizer.param_groups[0]["lr"],
                                   "seconds": round(seconds0 + time.perf_counter() - started, 1),
                                   **{k: round(v, 5) for k, v in losses.items()}}
                            st.steps.append(row)
                            if not bar.live:
                                self.log("train: " + " ".join(f"{k}={v}" for k, v in row.items()))
                    bar.advance(losses)
                    if s.save_every_steps and st.step_in_epoch % s.save_every_steps == 0 \
                            and st.step_in_epoch < total_items:
                        st.seconds = seconds0 + time.perf_counter() - started
                        self.save()
            train_seconds = time.perf_counter() - epoch_started
            means = {k: v / max(1, st.epoch_count) for k, v in st.epoch_sums.items()}
            self.scheduler.step()
            st.epoch, st.step_in_epoch, st.epoch_sums, st.epoch_count = epoch + 1, 0, {}, 0
            metrics = {}
            if self.dist.main and s.validate:
                t0 = time.perf_counter()
                with self._averaged_head():
                    metrics = self.validate()
                metrics["val_seconds"] = round(time.perf_counter() - t0, 1)
            _barrier(self.dist)
            row = {"epoch": epoch + 1, "step": st.step, "lr": self.optimizer.param_groups[0]["lr"],
                   "train_seconds": round(train_seconds, 1), **{f"loss_{k}": round(v, 5) for k, v in means.items()},
                   **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in metrics.items()}}
            st.epochs.append(row)
            key = list(selection_key(s.strategy, metrics, s.retrieval.select_by)) if metrics \
                else [-float(means.get("total", 1e9))]
            best = st.best_key is None or key > st.best_key
            if best:
                st.best_key, st.best_epoch, st.best_metrics = key, epoch + 1, metrics
            st.seconds = seconds0 + time.perf_counter() - started
            self.save(best=best)
            self.log(f"train: epoch {epoch + 1}/{s.epochs}: loss {means.get('total', float('nan')):.4f}"
                     + "".join(f", {k} {v:.3f}" for k, v in metrics.items() if isinstance(v, float))
                     + (" (best)" if best else ""))
        summary = {"output_dir": str(self.out), "strategy": s.strategy, "epochs": st.epoch, "steps": st.step,
                   "seconds": round(st.seconds, 1), "best_epoch": st.best_epoch, "best_metrics": st.best_metrics,
                   "skipped_steps": st.skipped, "device": str(self.dist.device), "world_size": self.dist.world}
        if self.dist.main:
            if not (self.out / "best.pt").is_file():  # zero epochs left to run: the last model is the best known
                self.save(best=True)
            atomic_write_json(self.out / "summary.json", summary)
        return summary


def _recoverable(exc: Exception) -> bool:
    """Errors of one unlucky pair (e.g. no correspondence survives), not of the code or the memory."""
    text = str(exc).lower()
    return "out of memory" not in text and "cuda" not in text


class _Progress:
    """A rich progress bar on a terminal; on a pipe (nohup logs) the step rows are printed instead."""

    def __init__(self, enabled: bool, title: str, total: int, done: int, log):
        self.live = enabled and sys.stderr.isatty()
        self.title, self.total, self.done = title, total, done
        self._bar = None

    def __enter__(self):
        if self.live:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TimeRemainingColumn(), TextColumn("{task.fields[info]}"), transient=False)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.title, total=self.total, completed=self.done, info="")
        return self

    def advance(self, losses: dict | None) -> None:
        if self._bar is not None:
            info = f"loss {losses['total']:.3f}" if losses else "skipped"
            self._bar.update(self._task, advance=1, info=info)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


def train(cfg, log=print) -> dict:
    """Run the training a composed `train` config describes; returns the summary."""
    settings, model_cfg = settings_from_config(cfg)
    trainer = Trainer(settings, model_cfg, resolved_config=cfg, log=log)
    try:
        return trainer.fit()
    finally:
        if trainer.dist.world > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


__all__ = ["TrainSettings", "OptimizerSettings", "LossWeights", "RetrievalSettings", "Trainer", "train",
           "settings_from_config", "selection_key", "validate_registration", "validate_retrieval", "save_model",
           "STRATEGIES"]
