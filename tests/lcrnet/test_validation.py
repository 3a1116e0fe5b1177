"""Retrieval validation during training follows `lcr eval retrieval`'s protocol per sequence."""

from __future__ import annotations

import numpy as np
import pytest

from lcr_core import config
from lcr_core.errors import ConfigError
from lcr_core.lcrnet import train
from lcr_core.lcrnet.validation import _sequence_retrieval, retrieval_val_scans, selection_key

# scans 0, 1 on the first pass; 2 and 3 a minute later; scan 2 revisits scan 0 (the only positive)
TIMES = np.array([0.0, 1.0, 60.0, 61.0])
PAIRS = np.array([[0, 2]])


def _desc(query2_near: int) -> np.ndarray:
    d = np.zeros((4, 3))
    d[0], d[1] = [1, 0, 0], [0, 1, 0]
    d[2] = d[query2_near] + [0, 0, 0.1]  # scan 2 looks like `query2_near`
    d[3] = d[1] + [0, 0, 0.5]  # scan 3 has no revisit; its top-1 (scan 1) is a false loop, farther away
    return d


def test_a_right_top1_scores_full_marks_and_a_wrong_one_none():
    right = _sequence_retrieval(_desc(0), np.arange(4), TIMES, PAIRS, min_time_gap=50.0)
    assert right.queries == 2  # scans 0 and 1 have no database 50 s older
    assert right.recall_at_1 == 1.0 and right.auc == pytest.approx(1.0) and right.f1max == pytest.approx(1.0)
    wrong = _sequence_retrieval(_desc(1), np.arange(4), TIMES, PAIRS, min_time_gap=50.0)
    assert wrong.recall_at_1 == 0.0 and wrong.auc == 0.0 and wrong.f1max == 0.0


def test_no_database_old_enough_gives_no_result():
    assert _sequence_retrieval(_desc(0), np.arange(4), TIMES, PAIRS, min_time_gap=100.0) is None


def test_val_scans_are_capped_per_sequence_in_time_order():
    class Places:
        scans = np.c_[np.r_[np.zeros(10), np.ones(4)], np.r_[np.arange(10), np.arange(4)]].astype(np.int64)
        sequences = [None, None]

    ids = retrieval_val_scans(Places, per_sequence=5)
    assert list(ids) == [0, 2, 4, 7, 9, 10, 11, 12, 13]
    assert len(retrieval_val_scans(Places, None)) == 14


def test_selection_follows_the_chosen_retrieval_metric():
    a = {"auc": 0.9, "f1max": 0.8, "recall_at_1": 0.5}
    b = {"auc": 0.8, "f1max": 0.8, "recall_at_1": 0.7}
    assert selection_key("linear_probe", a) > selection_key("linear_probe", b)
    assert selection_key("linear_probe", a, "recall_at_1") < selection_key("linear_probe", b, "recall_at_1")
    assert selection_key("linear_probe", {"auc": float("nan")}) < selection_key("linear_probe", b)


def test_an_unknown_selection_metric_is_a_config_error():
    cfg = config.compose("linear_probe", ["model=tiny", "retrieval.select_by=r5", "data.train=[{preset: sim-demo}]"],
                         group="train")
    with pytest.raises(ConfigError, match="select_by"):
        train.settings_from_config(cfg)
