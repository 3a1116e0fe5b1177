"""The Trainer's data: training sequences mined into registration pairs or places, the
validation subsets, and each epoch's order and Dataset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from lcr_core.errors import DataError
from lcr_core.lcrnet import train_data as td
from lcr_core.lcrnet.train_items import PairItems, ProbeItems, TripletItems
from lcr_core.lcrnet.validation import retrieval_val_scans


@dataclass
class EvalSplit:
    """Sequences measured at each validation: data.val (chooses best.pt) or data.report."""

    seqs: list
    pairs: td.PairSet | None = None
    rows: np.ndarray | None = None  # the fixed registration pairs (rows of `pairs`)
    places: td.PlaceIndex | None = None
    scans: np.ndarray | None = None  # retrieval scans (global ids in `places`)
    features: list[torch.Tensor] | None = None  # linear_probe: the frozen encoder's features of `scans`


class DataMixin:
    """Trainer methods for its data; they use the Trainer's `s`, `dist`, `log` and `model_cfg`."""

    def _prepare_data(self) -> None:
        d = self.s.data
        say = self.log if self.dist.main else None
        self.train_seqs = td.prepare_all(d.train, d, say)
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
        self.val_split = self._eval_split(d.val, d.val_pairs)
        self.report_split = self._eval_split(d.report, d.report_pairs)
        self.ema: dict[str, torch.Tensor] | None = None  # linear_probe: the head's averaged weights

    def _eval_split(self, entries, pairs: int) -> EvalSplit:
        """The sequences of data.val or data.report, read only when validating, with their fixed
        registration pairs and (strategies with a global head) their retrieval scans."""
        d = self.s.data
        split = EvalSplit(td.prepare_all(entries, d, self.log if self.dist.main else None) if self.s.validate else [])
        if split.seqs:
            split.pairs = td.registration_pairs(split.seqs, d)
            split.rows = td.fixed_subset(split.pairs, pairs, self.s.seed) if len(split.pairs) else None
            if self.s.strategy != "registration":
                split.places = td.place_index(split.seqs, d)
                split.scans = retrieval_val_scans(split.places, d.val_scans)
        return split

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

    def _to_device(self, batch: dict) -> dict:
        if self.s.strategy == "linear_probe":
            return self._probe_batch(batch)
        dev = self.dist.device
        return {k: (v.to(dev) if hasattr(v, "to") else v) for k, v in batch.items()}
