"""Validation during `lcr train`: registration of fixed held-out pairs, and candidate retrieval on
each held-out sequence by the protocol `lcr eval retrieval` uses, so the checkpoint is chosen by the
metrics the model is judged on (AUC, F1max, Recall@1), not by a proxy."""

from __future__ import annotations

import math

import numpy as np
import torch

from lcr_core.eval.retrieval import evaluate
from lcr_core.lcrnet import train_data as td
from lcr_core.lcrnet.model import LCRNet

RETRIEVAL_METRICS = ("auc", "f1max", "recall_at_1")


@torch.no_grad()
def validate_registration(model: LCRNet, sequences, pairs: td.PairSet, rows: np.ndarray, device) -> dict:
    from lcr_core.eval.registration import summarize

    model.eval()
    estimates, truths = [], []
    for r in rows:
        s, i, j = (int(x) for x in pairs.rows[r])
        seq = sequences[s]
        pa, pb = model.pyramid(seq.points(i)), model.pyramid(seq.points(j))
        out = model.match(model.encode(pa.to(device)), model.encode(pb.to(device)), solve=True)
        estimates.append(out["transform"].double().cpu().numpy())
        truths.append(seq.relative(i, j))
    return summarize(np.array(estimates), np.array(truths)) if estimates else {}


def retrieval_val_scans(places: td.PlaceIndex, per_sequence: int | None) -> np.ndarray:
    """Global ids of the validation scans: every scan, or at most `per_sequence` evenly spaced ones
    of each sequence (time order is kept: the protocol queries older scans only)."""
    picked = []
    for s in range(len(places.sequences)):
        ids = np.flatnonzero(places.scans[:, 0] == s)
        if per_sequence is not None and len(ids) > per_sequence:
            ids = ids[np.unique(np.linspace(0, len(ids) - 1, max(1, per_sequence)).round().astype(int))]
        picked.append(ids)
    return np.concatenate(picked) if picked else np.zeros(0, np.int64)


@torch.no_grad()
def encoder_features(model: LCRNet, places: td.PlaceIndex, scans: np.ndarray, device) -> list[torch.Tensor]:
    """Last-level encoder features of each scan, in fp16 as the probe caches its training scans' (a
    frozen backbone needs them only once)."""
    model.eval()
    out = []
    for g in scans:
        s, f = places.scans[g]
        out.append(model.encoder(model.pyramid(places.sequences[s].points(int(f))).to(device))[-1].half().cpu())
    return out


@torch.no_grad()
def validate_retrieval(model: LCRNet, places: td.PlaceIndex, scans: np.ndarray, min_time_gap: float, device,
                       features: list[torch.Tensor] | None = None) -> dict:
    """Each validation scan queries the scans of its sequence at least `min_time_gap` seconds older;
    the top-1 is right when the pair's ground-truth overlap is a positive of `places`. Per sequence
    AUC, F1max and Recall@1 (as `lcr eval retrieval` computes them), and their means over the
    sequences with queries. `features` (aligned with `scans`) skip the encoder."""
    model.eval()
    if features is None:
        features = encoder_features(model, places, scans, device)
    desc = [model.global_head(f.float().to(device))[0].float().cpu() for f in features]
    metrics: dict = {}
    means: dict[str, list[float]] = {k: [] for k in RETRIEVAL_METRICS}
    total = 0
    for s, seq in enumerate(places.sequences):
        rows = np.flatnonzero(places.scans[scans, 0] == s)
        pairs = places.overlap_pairs[s] if s < len(places.overlap_pairs) else np.zeros((0, 2), np.int64)
        res = _sequence_retrieval(torch.stack([desc[r] for r in rows]).numpy() if len(rows) else None,
                                  places.scans[scans[rows], 1], seq.times, pairs, min_time_gap)
        if res is None:
            continue
        total += res.queries
        for k in RETRIEVAL_METRICS:
            value = float(getattr(res, k))
            metrics[f"{k}_{seq.name}"] = value
            if not math.isnan(value):
                means[k].append(value)
    for k, values in means.items():
        metrics[k] = float(np.mean(values)) if values else float("nan")
    metrics["queries"] = total
    return metrics


def _sequence_retrieval(desc: np.ndarray | None, frames: np.ndarray, times: np.ndarray, pairs: np.ndarray,
                        min_time_gap: float):
    """OverlapNet's protocol on one sequence's validation scans (time order): top-1 among the scans at
    least `min_time_gap` older; None when no scan has such a database."""
    if desc is None:
        return None
    positive = {(int(a), int(b)) for a, b in pairs} | {(int(b), int(a)) for a, b in pairs}
    D = ((desc[:, None] - desc[None]) ** 2).sum(-1)  # squared L2, as the FAISS plugin ranks
    t = times[frames]
    keys, dists, sizes, has_pos, right = [], [], [], [], []
    for q in range(len(frames)):
        db = np.flatnonzero(t <= t[q] - min_time_gap)
        if not len(db):
            continue
        best = db[np.argmin(D[q, db])]
        keys.append([int(frames[best])])
        dists.append([float(D[q, best])])
        sizes.append(len(db))
        has_pos.append(any((int(frames[q]), int(frames[j])) in positive for j in db))
        right.append(float((int(frames[q]), int(frames[best])) in positive))
    if not keys:
        return None
    return evaluate(np.array(keys, np.int64), np.array(dists), lambda qi, _key: right[qi], np.array(sizes),
                    np.array(has_pos, bool), threshold=0.5)


def selection_key(strategy: str, metrics: dict, select_by: str = "auc") -> tuple:
    """Higher is better: registration recall then lower RTE; for the global head the mean of
    `select_by` over the validation sequences, then the other retrieval metrics."""
    def val(k, default=0.0):
        v = metrics.get(k, default)
        return default if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    retrieval = (val(select_by),) + tuple(val(k) for k in RETRIEVAL_METRICS if k != select_by)
    if strategy == "registration":
        return (val("rr"), -val("rte", 1e9))
    if strategy == "linear_probe":
        return retrieval
    return (val("rr") / 100.0 + val(select_by), -val("rte", 1e9))


__all__ = ["validate_registration", "validate_retrieval", "retrieval_val_scans", "encoder_features",
           "selection_key", "RETRIEVAL_METRICS"]
