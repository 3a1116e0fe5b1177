"""`lcr sweep MATRIX`: expand an experiment matrix into cells, train what must be trained, evaluate
every cell, and write one results table.

A matrix file (configs/experiment/<name>.yaml):

    kind: registration            # retrieval | registration | slam
    base: registration_small      # an eval config (configs/eval/) or a YAML path
    output_dir: outputs/experiments/NAME
    overrides: []                 # applied to every cell
    axes:                         # cartesian product; per axis: label -> list of overrides
      method: {icp: [registration=icp], sc_icp: [registration=sc_icp]}
    cells: null                   # or an explicit list: [{method: icp, overrides: [...]}, ...]
    metrics: null                 # table columns; null: the kind's usual ones
    executor: local               # local | ray
    workers: 1
    ray: {address: null, num_cpus: 1, num_gpus: 0, local_mode: false}

Each cell runs in output_dir/cells/<hash>/, the hash of its resolved config: a cell whose
metrics.json exists is not rerun (interrupted sweeps resume), and a failed cell is reported with its
error while the others go on. A cell whose config has a `train` section is first trained with
`lcr_core.lcrnet.train.train(cfg)`, once per distinct train + model section (output_dir/train/<hash>/).

`kind: suite` instead runs one such matrix per entry of `parts` (each with its own kind, base, axes
and overrides, plus the suite's axes and overrides) into output_dir/<part>/, and writes one table
over all of them (lcr_core/experiments/suite.py).
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lcr_core import config as config_mod
from lcr_core.errors import ConfigError

# run_cell, the matrix constants and COLUMN_AXES are importable from this module too
from lcr_core.experiments.executors import _local, _ray, run_cell  # noqa: F401
from lcr_core.experiments.matrix import (  # noqa: F401
    CELL_PREFIX,
    DEFAULT_METRICS,
    MATRIX_DEFAULTS,
    SUITE,
    Cell,
    expand,
    load_matrix,
    prepare,
)
from lcr_core.experiments.results import COLUMN_AXES, _plots, _row, _scalar_metrics, tabulate  # noqa: F401
from lcr_core.io import atomic_write_json, atomic_write_text


@dataclass
class SweepResult:
    output_dir: Path
    rows: list[dict]
    markdown: str
    csv: str
    cells: list[Cell] = field(default_factory=list)


# ---- training -----------------------------------------------------------------------------------
def _train_module():
    try:
        return importlib.import_module("lcr_core.lcrnet.train")
    except ModuleNotFoundError as exc:
        if exc.name not in ("lcr_core.lcrnet.train", "lcr_core.lcrnet"):
            raise
        return None


WEIGHT_KEYS = ("checkpoint", "weights")  # component keys that receive a trained checkpoint


def train_config(cfg: DictConfig, train_dir: Path) -> DictConfig:
    """The config `train(cfg)` gets: the cell's `train` section (a composed configs/train/ option)
    with the cell's top-level `model` section, which the ablation overrides change, as its model."""
    train = OmegaConf.create(OmegaConf.to_container(cfg.train, resolve=True))
    if cfg.get("model") is not None:
        train.model = OmegaConf.create(OmegaConf.to_container(cfg.model, resolve=True))
    train.output_dir = str(train_dir)
    return train


def _trained_weights(train_dir: Path, result) -> str | None:
    """The checkpoint a training left: best.pt (the selected epoch), else model_last.pt, else a
    path the train function returned."""
    for name in ("best.pt", "model_last.pt"):
        if (train_dir / name).is_file():
            return str(train_dir / name)
    return str(result) if isinstance(result, str | Path) else None


def train_cells(matrix: DictConfig, cells: list[Cell]) -> None:
    """Train once per distinct train + model section; cells then get the trained checkpoint, set
    on every component node with a `checkpoint` (or `weights`) key."""
    out = Path(str(matrix.output_dir)) / "train"
    done: dict[str, str | None] = {}
    failed: dict[str, str] = {}
    for cell in cells:
        if cell.error or cell.train_hash is None:
            continue
        if cell.train_hash not in done and cell.train_hash not in failed:
            marker = out / cell.train_hash / "trained.json"
            if marker.is_file():
                done[cell.train_hash] = json.loads(marker.read_text()).get("result")
            else:
                module = _train_module()
                if module is None or not hasattr(module, "train"):
                    failed[cell.train_hash] = ("TrainingUnavailable: this cell has a `train` section, but "
                                               "lcr_core.lcrnet.train.train does not exist yet")
                else:
                    train_dir = out / cell.train_hash
                    try:
                        result = module.train(train_config(OmegaConf.create(cell.config_yaml), train_dir))
                    except Exception as exc:  # a failed training fails its cells, not the sweep
                        failed[cell.train_hash] = f"training failed: {type(exc).__name__}: {exc}"
                    else:
                        weights = _trained_weights(train_dir, result)
                        atomic_write_json(marker, {"result": weights, "config": cell.config_yaml})
                        done[cell.train_hash] = weights
        if cell.train_hash in failed:
            cell.error = failed[cell.train_hash]
            continue
        weights = done[cell.train_hash]
        if weights:
            cfg = OmegaConf.create(cell.config_yaml)
            for _, _, node in config_mod.component_nodes(cfg):
                for key in WEIGHT_KEYS:
                    if key in node:
                        node[key] = weights
            cell.config_yaml = OmegaConf.to_yaml(cfg)


def run_matrix(matrix: str | Path | DictConfig, overrides=()) -> SweepResult:
    """Expand, train, evaluate and tabulate a matrix; writes results.md / results.csv /
    results.json in its output_dir."""
    m = matrix if isinstance(matrix, DictConfig) else load_matrix(matrix, overrides)
    if m.kind == SUITE:
        from lcr_core.experiments import suite

        return suite.run_suite(m)
    out = Path(str(m.output_dir))
    out.mkdir(parents=True, exist_ok=True)
    cells = expand(m)
    if not cells:
        raise ConfigError("the matrix has no cells (no axes and no cell list)")
    prepare(m, cells)
    seen: dict[str, Cell] = {}
    for cell in cells:
        if cell.hash in seen and not cell.error:
            raise ConfigError(f"cells {seen[cell.hash].name!r} and {cell.name!r} resolve to the same config")
        seen[cell.hash] = cell
    train_cells(m, cells)
    atomic_write_text(out / "matrix.yaml", OmegaConf.to_yaml(m))
    todo = [c for c in cells if not c.error]
    kind = str(m.kind)
    results = _ray(kind, todo, m.ray) if m.executor == "ray" else _local(kind, todo, int(m.workers))
    rows = [_row(c, kind, results.get(c.hash)) for c in cells]
    md, csv = tabulate(m, cells, rows)
    _plots(out, kind, cells, rows)
    atomic_write_text(out / "results.md", md)
    atomic_write_text(out / "results.csv", csv)
    atomic_write_json(out / "results.json", {"kind": kind, "rows": rows})
    return SweepResult(out, rows, md, csv, cells)


def recompute(output_dir: str | Path) -> list[dict]:
    """The rows of a finished sweep with every cell's metrics recomputed from its saved raw results
    (lcr_core.eval.runner.recompute); failed cells keep their error."""
    from lcr_core.eval import runner

    out = Path(output_dir)
    saved = json.loads((out / "results.json").read_text())
    rows = []
    for row in saved["rows"]:
        if row.get("error"):
            rows.append(row)
            continue
        labels = {k: v for k, v in row.items() if isinstance(v, str)}
        metrics = runner.recompute(out / "cells" / row["cell"])
        rows.append({**labels, **_scalar_metrics(saved["kind"], metrics)})
    return rows
