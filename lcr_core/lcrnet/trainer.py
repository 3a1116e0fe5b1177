"""The Trainer of `lcr train`: model and optimizer setup, one training step, validation and the
epoch loop; its data, linear_probe and checkpoint methods come from mixins."""

from __future__ import annotations

import contextlib
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lcr_core.errors import ConfigError
from lcr_core.io import atomic_write_json
from lcr_core.lcrnet.model import LCRNet, ModelConfig
from lcr_core.lcrnet.train_checkpoint import CheckpointMixin, TrainState
from lcr_core.lcrnet.train_distributed import _barrier, setup_distributed
from lcr_core.lcrnet.train_items import _worker_init
from lcr_core.lcrnet.train_settings import TrainSettings, loss_config
from lcr_core.lcrnet.train_steps import JointStep, ProbeStep, RegistrationStep
from lcr_core.lcrnet.trainer_data import DataMixin, EvalSplit
from lcr_core.lcrnet.trainer_probe import ProbeMixin
from lcr_core.lcrnet.validation import (
    encoder_features,
    selection_key,
    validate_registration,
    validate_retrieval,
)


class Trainer(DataMixin, ProbeMixin, CheckpointMixin):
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
        """Metrics of data.val (they choose best.pt), then of data.report as `report_*` (never chosen on)."""
        metrics = self._evaluate(self.val_split)
        if self.report_split.seqs:
            metrics.update({f"report_{k}": v for k, v in self._evaluate(self.report_split).items()})
        return metrics

    def _evaluate(self, split: EvalSplit) -> dict:
        metrics: dict = {}
        dev = self.dist.device
        if split.rows is not None and self.s.strategy != "linear_probe":
            metrics.update(validate_registration(self.model, split.seqs, split.pairs, split.rows, dev))
        if split.places is not None:
            if self.s.strategy == "linear_probe" and split.features is None:
                split.features = encoder_features(self.model, split.places, split.scans, dev)
            metrics.update(validate_retrieval(self.model, split.places, split.scans, self.s.data.min_time_gap, dev,
                                              split.features))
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

    def _adopt(self, source: Path, last: Path) -> None:
        """Copy a training state from elsewhere (train.resume_from) to output_dir/last.pt."""
        if not source.is_file():
            raise ConfigError(f"train.resume_from={str(source)!r}: no such file")
        if self.dist.main:
            from lcr_core.io import atomic_write_bytes

            atomic_write_bytes(last, source.read_bytes())
            self.log(f"train: {last} copied from {source}")
        _barrier(self.dist)

    # ---- the loop
    def fit(self) -> dict:
        s, st = self.s, self.state
        if self.dist.main:
            self.out.mkdir(parents=True, exist_ok=True)
            if self.resolved_config is not None:
                from lcr_core.config import save as save_config

                save_config(self.resolved_config, self.out / "config.yaml")
        last = self.out / "last.pt"
        if s.resume and s.resume_from and not last.is_file():
            self._adopt(Path(s.resume_from), last)
        if s.resume and last.is_file():
            self.load_state(last)
            st = self.state
            self.log(f"train: resumed {last} at epoch {st.epoch + 1} (step {st.step}, "
                     f"{st.step_in_epoch} items into the epoch)")
            if st.best_key is not None and not (self.out / "best.pt").is_file():
                # the best model stayed with the run that chose it: the next validation chooses afresh
                st.best_key, st.best_epoch, st.best_metrics = None, None, {}
                self.log("train: best.pt is not in output_dir; the next validated epoch writes it")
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
            if s.validate and self.val_split.places is not None and not st.epochs:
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
