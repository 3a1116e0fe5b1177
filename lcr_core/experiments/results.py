"""The results of `lcr sweep`: a table row per cell, the flat and paper-layout tables, and the plots
over finished cells."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from lcr_core.eval import report
from lcr_core.experiments.matrix import DEFAULT_METRICS, Cell


def _scalar_metrics(kind: str, metrics: dict) -> dict:
    """Flat numbers for the table: SLAM's per-config dicts become numbers when a cell ran one config."""
    flat = {k: v for k, v in metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)}
    for stage, stats in (metrics.get("runtime") or {}).items():  # the paper's runtime table, per cell
        if isinstance(stats, dict) and "mean_ms" in stats:
            flat[f"{stage}_ms"] = stats["mean_ms"]
    if kind == "slam":
        for key in ("ape_rmse", "rpe_rmse", "ape_max"):
            per = metrics.get(key) or {}
            if len(per) == 1:
                flat[key] = next(iter(per.values()))
            else:
                flat.update({f"{key}[{name}]": v for name, v in per.items()})
        configs = metrics.get("configs") or {}
        if len(configs) == 1:
            summary = next(iter(configs.values()))
            flat.update({k: summary[k] for k in ("odometry_ape_rmse", "loops_accepted", "loops_false", "hz",
                                                      "relocalizations")
                         if k in summary})
    return flat


def _row(cell: Cell, kind: str, metrics: dict | None) -> dict:
    row = {**cell.labels, "cell": cell.hash}
    if cell.error:
        row["error"] = cell.error
    elif metrics is not None:
        if metrics.get("error"):
            row["error"] = metrics["error"]
        else:
            row.update(_scalar_metrics(kind, metrics))
            row["method"] = row.get("method", metrics.get("method"))
            row["sequence"] = row.get("sequence", metrics.get("sequence"))
    return row


COLUMN_AXES = ("sequence", "protocol")  # axes that become table columns in the paper's layout


def tabulate(matrix: DictConfig, cells: list[Cell], rows: list[dict]) -> tuple[str, str]:
    """The flat table (a row per cell, a column per metric; Markdown and CSV), and in the Markdown
    also the paper's layout: methods as rows, sequences (and protocols) as columns, best in bold."""
    kind = str(matrix.kind)
    labels = list(dict.fromkeys(k for c in cells for k in c.labels)) or ["method"]
    metrics = list(matrix.metrics) if matrix.metrics else DEFAULT_METRICS[kind]
    if kind == "slam":  # per-config columns of multi-config cells
        metrics += sorted({k for r in rows for k in r if "[" in k} - set(metrics))
    md, csv = report.flat_table(rows, labels + ["cell"], metrics)
    title = f"### {matrix.description or Path(str(matrix.output_dir)).name}\n\n"
    records = []
    for cell, row in zip(cells, rows):
        if row.get("error"):
            continue
        method = " / ".join(v for k, v in cell.labels.items() if k not in COLUMN_AXES) or str(row.get("method"))
        column = " ".join(cell.labels[k] for k in COLUMN_AXES if k in cell.labels) or str(row.get("sequence"))
        records.append(report.Record(method, column, row))
    if records:
        columns = tuple(k for k in report.columns_for(kind) if not isinstance(k, str) or k in metrics
                        or k in DEFAULT_METRICS[kind])
        md += "\n#### Paper layout\n\n" + report.markdown_table(records, columns)
    return title + md, csv


def _plots(out: Path, kind: str, cells: list[Cell], rows: list[dict]) -> None:
    """pr_curves.png (retrieval) or ape.png (SLAM) over every finished cell."""
    import numpy as np

    from lcr_core.eval import plots, protocols, runner

    finished = [(c, r) for c, r in zip(cells, rows) if not r.get("error")]
    if not finished:
        return
    if kind == "retrieval":
        curves = {}
        for cell, _ in finished:
            with np.load(out / "cells" / cell.hash / runner.RAW_FILES[kind]) as data:
                res = protocols.retrieval_metrics({k: data[k] for k in data.files})
            curves[" / ".join(cell.labels.values()) or cell.hash] = (res.precision, res.recall)
        plots.pr_curves(out / "pr_curves.png", curves)
    elif kind == "slam":
        from lcr_core import trajectory

        errors = {}
        for cell, _ in finished:
            with np.load(out / "cells" / cell.hash / runner.RAW_FILES[kind]) as data:
                for i, name in enumerate(data["names"]):
                    est = data[f"est_{i}"]
                    short = " / ".join(cell.labels.values()) or cell.hash
                    label = short if len(data["names"]) == 1 else f"{short} {name}"
                    errors[label] = trajectory.ape(data["gt"][: len(est)], est)["errors"]
        plots.ape_per_config(out / "ape.png", errors)
