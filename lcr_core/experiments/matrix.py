"""Experiment matrices of `lcr sweep`: the matrix file with its defaults, its expansion into cells,
and each cell's composed config and hash."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from lcr_core import config as config_mod
from lcr_core.errors import ConfigError, LCRError

MATRIX_DEFAULTS = {"kind": None, "base": None, "output_dir": None, "overrides": [], "axes": {}, "cells": None,
                   "metrics": None, "executor": "local", "workers": 1, "description": "",
                   "ray": {"address": None, "num_cpus": 1, "num_gpus": 0, "local_mode": False}}
DEFAULT_METRICS = {
    "retrieval": ["auc", "f1max", "recall_at_1", "recall_at_1pct", "descriptor_ms", "query_ms"],
    "registration": ["rr", "rre", "rte", "rye", "rre_all", "rte_all", "rye_all", "pairs", "ir", "mr", "hr", "pir",
                     "pmr", "phr", "registration_ms"],
    "slam": ["ape_rmse", "rpe_rmse", "loops_accepted", "loops_false", "hz"],
}
CELL_PREFIX = "cell."
# A suite (kind: suite) runs one matrix per part, its `axes` shared by every part, and tabulates them
# together (lcr_core/experiments/suite.py): the keys a suite has on top of a matrix's.
SUITE = "suite"
SUITE_DEFAULTS = {"parts": {}, "kitti": None, "targets": []}


@dataclass
class Cell:
    labels: dict[str, str]
    overrides: list[str]
    hash: str = ""
    config_yaml: str | None = None  # resolved config; None when it does not compose
    error: str | None = None
    train_hash: str | None = None

    @property
    def name(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.labels.items()) or "base"



def _digest(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def load_matrix(matrix: str | Path, overrides=()) -> DictConfig:
    """The matrix file with defaults filled in and CLI overrides applied (`cell.KEY=VALUE` ones are
    kept aside in `overrides`, for every cell)."""
    path = config_mod.resolve_config_file(matrix, "experiment")
    own = config_mod._load_yaml(path)
    suite = own.get("kind") == SUITE
    defaults = {**MATRIX_DEFAULTS, **SUITE_DEFAULTS} if suite else MATRIX_DEFAULTS
    unknown = [k for k in own if k not in defaults]
    if unknown:
        raise ConfigError(f"{path}: unknown matrix key(s) {', '.join(map(str, unknown))}; keys: "
                          f"{', '.join(defaults)}")
    cfg = OmegaConf.merge(OmegaConf.create(defaults), own)
    for override in overrides:
        if override.startswith(CELL_PREFIX):
            cfg.overrides.append(override[len(CELL_PREFIX):])
        else:
            config_mod.apply_override(cfg, override)
    for key in ("kind", "output_dir") if suite else ("kind", "base", "output_dir"):
        if not cfg.get(key):
            raise ConfigError(f"{path}: matrix needs {key!r}")
    if cfg.kind not in DEFAULT_METRICS and not suite:
        raise ConfigError(f"{path}: kind {cfg.kind!r}; choices: {', '.join([*DEFAULT_METRICS, SUITE])}")
    for name, part in (cfg.parts or {}).items() if suite else ():
        kind = part.get("kind", name) if isinstance(part, DictConfig) else None
        if kind not in DEFAULT_METRICS or not part.get("base"):
            raise ConfigError(f"{path}: parts.{name} needs a 'base' eval config and a kind (its 'kind' key or "
                              f"its name) of {', '.join(DEFAULT_METRICS)}")
    if cfg.executor not in ("local", "ray"):
        raise ConfigError(f"{path}: executor {cfg.executor!r}; choices: local, ray")
    return cfg


def _override_list(value, where: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, ListConfig | list):
        return [str(v) for v in value]
    raise ConfigError(f"{where}: expected a list of overrides, got {value!r}")


def expand(matrix: DictConfig) -> list[Cell]:
    """The cells of a matrix: the cartesian product of its axes, or its explicit cell list."""
    common = _override_list(matrix.overrides, "overrides")
    if matrix.cells is not None:
        cells = []
        for i, entry in enumerate(matrix.cells):
            if not isinstance(entry, DictConfig):
                raise ConfigError(f"cells[{i}]: expected a mapping of axis labels and 'overrides'")
            labels = {str(k): str(v) for k, v in entry.items() if k != "overrides"}
            cells.append(Cell(labels, common + _override_list(entry.get("overrides"), f"cells[{i}].overrides")))
        return cells
    axes = [(str(name), [(str(label), _override_list(ovr, f"axes.{name}.{label}")) for label, ovr in values.items()])
            for name, values in matrix.axes.items()]
    cells = []
    for combo in itertools.product(*[values for _, values in axes]):
        labels = {axes[i][0]: label for i, (label, _) in enumerate(combo)}
        cells.append(Cell(labels, common + [o for _, ovr in combo for o in ovr]))
    return cells


def _identity(cfg: DictConfig) -> str:
    plain = OmegaConf.to_container(cfg, resolve=True)
    plain.pop("output_dir", None)
    return json.dumps(plain, sort_keys=True, default=str)


def prepare(matrix: DictConfig, cells: list[Cell]) -> None:
    """Compose each cell's config; its hash names its folder (a cell that cannot compose gets the
    hash of its overrides and its error)."""
    from lcr_core.eval import runner

    out = Path(str(matrix.output_dir))
    for cell in cells:
        try:
            cfg = runner.compose(str(matrix.kind), str(matrix.base), cell.overrides)
            cell.hash = _digest(_identity(cfg))
            cfg.output_dir = str(out / "cells" / cell.hash)
            cell.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
            if cfg.get("train") is not None:
                cell.train_hash = _digest(json.dumps([OmegaConf.to_container(cfg.train, resolve=True),
                                                      OmegaConf.to_container(cfg.get("model"), resolve=True)
                                                      if cfg.get("model") is not None else None],
                                                     sort_keys=True, default=str))
        except LCRError as exc:
            cell.hash = _digest(json.dumps([str(matrix.kind), str(matrix.base), cell.overrides]))
            cell.error = f"{type(exc).__name__}: {exc}"
