"""The Trainer's data: training sequences mined into registration pairs or places, the
validation subsets, and each epoch's order and Dataset."""

from __future__ import annotations

import numpy as np
import torch

from lcr_core.errors import DataError
from lcr_core.lcrnet import train_data as td
from lcr_core.lcrnet.train_items import PairItems, ProbeItems, TripletItems
from lcr_core.lcrnet.validation import retrieval_val_scans


class DataMixin:
    """Trainer methods for its data; they use the Trainer's `s`, `dist`, `log` and `model_cfg`."""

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
        self.report_seqs = td.prepare_all(d.report, d, say) if self.s.validate else []
        self.report_rows, self.report_places = None, None
        if self.report_seqs:
            self.report_pairs = td.registration_pairs(self.report_seqs, d)
            self.report_rows = td.fixed_subset(self.report_pairs, d.report_pairs, self.s.seed) \
                if len(self.report_pairs) else None
            if self.s.strategy != "registration":
                self.report_places = td.place_index(self.report_seqs, d)
                self.report_scans = retrieval_val_scans(self.report_places, d.val_scans)
        self.report_features = None
        self.val_features = None  # linear_probe: the frozen encoder's features of the validation scans
        self.ema: dict[str, torch.Tensor] | None = None  # linear_probe: the head's averaged weights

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
