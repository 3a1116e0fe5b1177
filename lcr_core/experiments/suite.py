"""Suites of `lcr sweep` (`kind: suite`): one matrix per part (a registration and a retrieval matrix,
say) over shared columns, the real KITTI loop pairs as one more column, and ONE table over all of them
with a target check per column.

    kind: suite
    output_dir: outputs/experiments/NAME
    overrides: []                # every cell of every part
    axes: {sequence: {...}}      # shared by every part: the table's columns
    parts:                       # name -> a matrix without output_dir (kind: its name unless given)
      registration: {base: registration_sim, overrides: [...], axes: {method: {...}}}
      retrieval: {base: retrieval_sim, axes: {method: {...}}}
    kitti: auto                  # a folder of KITTI loop pairs; auto: $LCR_KITTI_LOOPS, else the test
                                 # suite's (tests/kitti_loops.py); null: no KITTI column
    targets:                     # per column: method's numbers against versus's (TARGET_RULES)
      - {kind: registration, method: lcrnet_lgr, versus: fpfh_ransac}

Each part is an ordinary matrix in output_dir/<part>/ (its cells resume, its own results.md); the
KITTI pairs are registered by every registration row into output_dir/kitti/<hash>/, read back when
finished. The suite writes results.md, results.csv and results.json in output_dir.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import traceback
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from lcr_core.eval import report
from lcr_core.experiments import sweep
from lcr_core.experiments.matrix import MATRIX_DEFAULTS, _digest
from lcr_core.experiments.results import COLUMN_AXES, _scalar_metrics
from lcr_core.io import atomic_write_json, atomic_write_text

KITTI = "kitti"
KITTI_ENV = "LCR_KITTI_LOOPS"
# What a table cell shows per kind (no bold: a column mixes kinds), and the runtime stages of its row.
CELL_METRICS = {"registration": ("rr", "rte"), "retrieval": ("auc", "f1max"), "slam": ("ape_rmse", "rpe_rmse")}
STAGES = {"registration": ("registration_ms",), "retrieval": ("descriptor_ms", "query_ms"), "slam": ()}
# A target holds in a column when every (metric, comparison) holds between the two rows' numbers.
TARGET_RULES = {"registration": (("rr", ">="), ("rte", "<")), "retrieval": (("auc", ">"), ("f1max", ">")),
                "slam": (("ape_rmse", "<"),)}
_COMPARE = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<": lambda a, b: a < b}
_SHOWN = {">=": "≥", ">": ">", "<": "<"}


def part_matrix(m: DictConfig, name: str) -> DictConfig:
    """The ordinary matrix of part `name`: its own axes first (the rows), then the suite's (columns)."""
    part = m.parts[name]
    sub = OmegaConf.create(MATRIX_DEFAULTS)
    sub.kind = str(part.get("kind", name))
    sub.base = str(part.base)
    sub.output_dir = str(Path(str(m.output_dir)) / name)
    sub.description = f"{m.description or Path(str(m.output_dir)).name}: {name}"
    sub.overrides = [str(o) for o in m.overrides] + [str(o) for o in (part.get("overrides") or [])]
    sub.axes = OmegaConf.merge(part.get("axes") or {}, m.axes)
    sub.metrics = part.get("metrics")
    sub.executor, sub.workers, sub.ray = m.executor, m.workers, m.ray
    return sub


def kitti_folder(setting) -> Path | None:
    """The KITTI loop-pair folder of `kitti: auto | DIR` (it may not exist: the column is then marked
    absent); None for `kitti: null`."""
    if setting is None or setting is False:
        return None
    if str(setting) != "auto":
        return Path(str(setting))
    if os.environ.get(KITTI_ENV):
        return Path(os.environ[KITTI_ENV])
    # the test suite's fixture module says where the pairs live; an installed package has no tests/
    module = Path(__file__).resolve().parents[2] / "tests" / "kitti_loops.py"
    if not module.is_file():
        return Path(KITTI_ENV)  # a name that is no folder: the column reads "absent"
    spec = importlib.util.spec_from_file_location("_lcr_kitti_loops", module)
    loaded = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loaded)
    return Path(loaded.DATA)


def kitti_pairs(folder: Path) -> tuple[list[tuple[int, int, np.ndarray]], str]:
    """(source, target, 4x4 source -> target) per pair, and the file read: pairs_refined.txt (KITTI's
    ground truth refined by ICP, accurate to centimetres) when present, else pairs.txt."""
    name = "pairs_refined.txt" if (folder / "pairs_refined.txt").is_file() else "pairs.txt"
    out = []
    for line in (folder / name).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            v = line.split()
            T = np.eye(4)
            T[:3] = np.array(v[2:14], float).reshape(3, 4)
            out.append((int(v[0]), int(v[1]), T))
    return out, name


class _KittiScans:
    """The pair scans (NNNNNN.npy, N x 3 or N x 4) by frame id, as a dataset of protocols.Sequence."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def __getitem__(self, frame: int):
        from lcr_core.types import Scan

        a = np.load(self.folder / f"{int(frame):06d}.npy")
        return Scan(points=a[:, :3], intensity=a[:, 3] if a.shape[1] > 3 else None, index=int(frame))


def run_kitti(folder: Path, cell_config: str, out: Path, registry=None) -> tuple[str, dict]:
    """Register every KITTI pair with the registration of a cell's config, from the identity, into
    out/<hash>/ (metrics.json, pairs.npz); a finished one is read back. Returns (hash, its metrics or
    {'error': ...})."""
    from lcr_core.eval import protocols, runner

    cfg = OmegaConf.create(cell_config)
    node = OmegaConf.to_container(cfg.registration, resolve=True)
    settings = runner._settings(cfg)
    pairs, truth_file = kitti_pairs(folder)
    where = out / _digest(json.dumps([node, str(folder.resolve()), truth_file, settings.initial], sort_keys=True))
    if (where / "metrics.json").is_file():
        return where.name, json.loads((where / "metrics.json").read_text())
    try:
        if registry is None:
            from lcr_core.registry import load_registry

            registry = load_registry()
        component = registry.build("registration", cfg.registration, where="registration")
        frames = np.array([f for s, t, _ in pairs for f in (s, t)], np.int64)
        # frame 2p is pair p's source, posed at its source -> target transform; 2p + 1 its target, at
        # the origin: Sequence.relative(2p, 2p + 1) is then that transform
        poses = np.stack([T for _, _, T in pairs for T in (T, np.eye(4))]) if pairs else np.zeros((0, 4, 4))
        seq = protocols.Sequence(_KittiScans(folder), frames, poses, np.zeros(len(frames)), KITTI)
        timer = protocols.StageTimer()
        raw = protocols.run_registration(seq, component, np.arange(len(frames)).reshape(-1, 2), settings.initial,
                                         timer, settings.inlier_distance, settings.patch_inlier_distance)
        metrics = protocols.registration_metrics(raw, settings.rre_max, settings.rte_max)
    except Exception as exc:
        where.mkdir(parents=True, exist_ok=True)
        atomic_write_text(where / "error.txt", traceback.format_exc())
        return where.name, {"error": f"{type(exc).__name__}: {exc}"}
    result = runner._jsonable({"kind": "registration", "method": node.get("name"), "sequence": KITTI,
                               "truth": truth_file, "runtime": timer.summary(), **metrics})
    where.mkdir(parents=True, exist_ok=True)
    runner._save_npz(where / runner.RAW_FILES["registration"], raw)
    atomic_write_text(where / "config.yaml", OmegaConf.to_yaml(cfg.registration, resolve=True))
    atomic_write_json(where / "metrics.json", result)
    return where.name, result


def describe_column(dataset) -> str:
    """What a simulated column is, from the generator itself: beams, world, revisit kind, blind
    sector, and the held-out factors it has (randomized.held_out_factors)."""
    import dataclasses

    from lcr_core.data.sim import randomized
    from lcr_core.data.sim.sensors import sensor
    from lcr_core.data.sim.sequences import get_spec

    if dataset is None or not dataset.get("preset"):
        return "–"
    try:
        spec = get_spec(str(dataset.preset))
    except Exception:
        return "–"
    if dataset.get("sensor"):
        spec = dataclasses.replace(spec, sensor=str(dataset.sensor))
    if dataset.get("sensor_params"):
        params = {k: tuple(v) if isinstance(v, list | tuple) else v
                  for k, v in OmegaConf.to_container(dataset.sensor_params, resolve=True).items()}
        spec = dataclasses.replace(spec, sensor_params={**spec.sensor_params, **params})
    s = sensor(spec.sensor, **spec.sensor_params)
    revisit = "reverse" if randomized.reverses(spec) else "same" if len(set(spec.laps)) == 1 else "inner"
    blind = f" + {s.blind_sector_deg:.0f}° blind" if s.blind_sector_deg else ""
    factors = randomized.held_out_factors(spec)
    return f"{s.beams}b, {spec.world}, {revisit}{blind}; held out: {', '.join(factors) or 'none'}"


def check_target(kind: str, a: dict | None, b: dict | None) -> dict:
    """{'pass': True | False | None (nothing to compare), 'detail': ...} of one target in one column."""
    if not a or not b or a.get("error") or b.get("error"):
        return {"pass": None, "detail": "n/a"}
    failed = []
    for key, op in TARGET_RULES[kind]:
        x, y = a.get(key), b.get(key)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in (x, y)):
            failed.append(f"{key} missing")
        elif not _COMPARE[op](x, y):
            failed.append(f"{report.METRICS.get(key, (key,))[0]} {x:.3g} vs {y:.3g}")
    return {"pass": not failed, "detail": "pass" if not failed else "FAIL: " + ", ".join(failed)}


def _cell_text(kind: str, row: dict | None) -> str:
    if row is None:
        return "–"
    if row.get("error"):
        return "error"
    return " / ".join(report._fmt(row.get(k), report._spec(k)[2]) for k in CELL_METRICS[kind])


def _runtime_text(kind: str, rows: list[dict]) -> str:
    """Mean milliseconds per stage over the row's finished columns."""
    parts = []
    for stage in STAGES[kind]:
        values = [r[stage] for r in rows if isinstance(r.get(stage), int | float)]
        if values:
            parts.append(f"{stage[:-3]} {np.mean(values):.1f}")
    return ", ".join(parts) or "–"


def tabulate(m: DictConfig, parts: dict[str, tuple[str, list[dict]]], columns: list[str],
             descriptions: dict[str, str], kitti_state: str | None) -> tuple[str, dict]:
    """The suite's table (methods as rows per part, columns as the shared axis plus KITTI) and the
    target checks {column: {target name: check}}."""
    cols = columns + ([KITTI] if kitti_state else [])
    by = {(part, r["_method"], r["_column"]): r for part, (_, rows) in parts.items() for r in rows}
    header = ["", *cols, "ms per stage (simulated columns)"]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "|".join([":-:"] * (len(header) - 1)) + "|",
             "| columns | " + " | ".join(descriptions.get(c, "–") for c in columns)
             + (f" | {kitti_state}" if kitti_state else "") + " | |"]
    for part, (kind, rows) in parts.items():
        heads = " / ".join(report._spec(k)[0] for k in CELL_METRICS[kind])
        lines.append(f"| **{part}: {heads}** |" + " |" * (len(cols) + 1))
        for method in dict.fromkeys(r["_method"] for r in rows):
            cells = []
            for c in cols:
                row = by.get((part, method, c))
                if c == KITTI and (kitti_state.startswith("absent") or row is None):
                    cells.append("absent" if kitti_state.startswith("absent") else "n/a")
                else:
                    cells.append(_cell_text(kind, row))
            mine = [r for r in rows if r["_method"] == method and r["_column"] != KITTI and not r.get("error")]
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {_runtime_text(kind, mine)} |")
    checks: dict[str, dict] = {c: {} for c in cols}
    for target in m.targets or []:
        kind = str(target.kind)
        part = next((p for p, (k, _) in parts.items() if k == kind), None)
        name = f"{target.method} vs {target.versus}"
        rule = ", ".join(f"{report._spec(k)[0]} {_SHOWN[op]}" for k, op in TARGET_RULES[kind])
        cells = []
        for c in cols:
            check = check_target(kind, by.get((part, str(target.method), c)), by.get((part, str(target.versus), c)))
            checks[c][name] = check
            cells.append(check["detail"])
        lines.append(f"| target: {name} ({rule}) | " + " | ".join(cells) + " | |")
    title = f"### {m.description or Path(str(m.output_dir)).name}\n\n"
    return title + "\n".join(lines) + "\n", checks


def run_suite(m: DictConfig) -> sweep.SweepResult:
    """Run every part, then the KITTI column, and write the one table; returns the rows of every part
    (a `part` label on each) and of the KITTI cells."""
    out = Path(str(m.output_dir))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "matrix.yaml", OmegaConf.to_yaml(m))
    columns = list(m.axes.get(COLUMN_AXES[0], {}) or {})
    folder = kitti_folder(m.kitti)
    kitti_state = None if folder is None else f"absent (no folder {folder.name})"
    if folder is not None and folder.is_dir():
        kitti_state = f"present: {len(kitti_pairs(folder)[0])} real KITTI loop pairs"
    parts, all_rows, all_cells, descriptions = {}, [], [], {}
    registry = None
    for name in m.parts:
        sub = part_matrix(m, name)
        result = sweep.run_matrix(sub)
        kind = str(sub.kind)
        rows = []
        for cell, row in zip(result.cells, result.rows):
            method = " / ".join(v for k, v in cell.labels.items() if k not in COLUMN_AXES) or str(row.get("method"))
            column = cell.labels.get(COLUMN_AXES[0], str(row.get("sequence")))
            rows.append({"part": name, **row, "_method": method, "_column": column})
            if column not in descriptions and cell.config_yaml:
                descriptions[column] = describe_column(OmegaConf.create(cell.config_yaml).get("dataset"))
        if kind == "registration" and folder is not None and folder.is_dir():
            if registry is None:
                from lcr_core.registry import load_registry

                registry = load_registry()
            firsts = {}
            for cell, row in zip(result.cells, rows):
                if cell.config_yaml and not cell.error:
                    firsts.setdefault(row["_method"], (cell, row))
            for method, (cell, row) in firsts.items():
                where, metrics = run_kitti(folder, cell.config_yaml, out / KITTI, registry)
                labels = {k: v for k, v in cell.labels.items() if k not in COLUMN_AXES}
                flat = {"error": metrics["error"]} if metrics.get("error") else _scalar_metrics(kind, metrics)
                rows.append({"part": name, **labels, "sequence": KITTI, "cell": where, "method": row.get("method"),
                             **flat, "_method": method, "_column": KITTI})
        parts[name] = (kind, rows)
        all_rows += rows
        all_cells += result.cells
    md, checks = tabulate(m, parts, columns, descriptions, kitti_state)
    md += ("\nRegistration cells: RR (%) / RTE (m, over the successful pairs); retrieval cells: AUC / F1max; "
           "KITTI: registration only (too few pairs for a retrieval curve). Each part's own table: "
           + ", ".join(f"{name}/results.md" for name in m.parts) + ".\n")
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in all_rows]
    metrics = list(dict.fromkeys(k for name in m.parts for k in sweep.DEFAULT_METRICS[parts[name][0]]))
    _, csv = report.flat_table(public, ["part", "method", "sequence", "cell"], metrics)
    atomic_write_text(out / "results.md", md)
    atomic_write_text(out / "results.csv", csv)
    atomic_write_json(out / "results.json", {"kind": "suite", "rows": public, "targets": checks,
                                             "columns": {c: descriptions.get(c) for c in columns},
                                             "kitti": kitti_state})
    return sweep.SweepResult(out, public, md, csv, all_cells)
