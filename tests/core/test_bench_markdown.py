"""`make bench MARKDOWN=docs/benchmarks.md` replaces only the table between its markers."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["run_all"] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


META = {"date": "2026-01-02", "cpus": 2, "total_seconds": 321.4, "load_average": [1.5, 1.0, 1.0],
        "cpu_steal_s": 4.2, "quick": False}


def test_table_goes_between_the_markers_and_the_prose_around_it_stays():
    run_all = _run_all()
    doc = f"# Benchmarks\nintro\n{run_all.BEGIN}\nold table\n{run_all.END}\n## How each figure is measured\ntext\n"
    out = run_all.splice_markdown(doc, "| figure | measured |\n", META)
    assert out.startswith("# Benchmarks\nintro\n") and out.endswith(f"{run_all.END}\n## How each figure is measured\ntext\n")
    assert "old table" not in out and "| figure | measured |" in out
    assert "2026-01-02" in out and "321 s" in out and "4 s of CPU stolen" in out
    # a second run replaces the first table, not appends to it
    again = run_all.splice_markdown(out, "| new |\n", META)
    assert again.count(run_all.BEGIN) == 1 and "| figure |" not in again and "| new |" in again


def test_a_file_without_markers_gets_the_table_alone():
    run_all = _run_all()
    out = run_all.splice_markdown("unrelated text\n", "| t |\n", META)
    assert "unrelated" not in out and out.startswith(run_all.BEGIN) and out.rstrip().endswith(run_all.END)
    assert run_all.splice_markdown(None, "| t |\n", {**META, "quick": True}).count("(--quick)") == 1


def test_the_docs_page_has_the_markers():
    run_all = _run_all()
    text = (ROOT / "docs" / "benchmarks.md").read_text()
    assert text.count(run_all.BEGIN) == 1 and text.index(run_all.BEGIN) < text.index(run_all.END)


def test_long_sequence_rows_judge_the_budgeted_runs_against_the_unbudgeted_one():
    run_all = _run_all()
    free = {"hz": 12.0, "hz_per_cpu_second": 9.0, "peak_rss_mb": 3000.0, "mb_per_1000_keyframes": 900.0}
    results = {"bench_long": {"sequence": "sim-long-00, first 600 frames", "configs": {
        "aloam_budget_null": free,
        "aloam_budget_128MB": {**free, "hz": 8.0, "peak_rss_mb": 700.0, "mb_per_1000_keyframes": 5.0,
                               "ape_change_m": 0.0, "same_loops_as_unbudgeted": True},
        "aloam_lcrnet_budget_128MB": {**free, "peak_rss_mb": 1600.0, "mb_per_1000_keyframes": 120.0, "keyframes": 2286,
                                      "ape_change_m": 0.02, "same_loops_as_unbudgeted": False}}}}
    table = run_all.evaluate_targets(results)
    met = {k: v["met"] for k, v in table.items() if "memory_budget" in k}
    assert met["aloam, memory_budget=null: peak memory"] is None  # no budget: reported, not judged
    assert met["aloam, memory_budget=128MB: peak memory"] and not met["aloam, memory_budget=128MB: frames per second"]
    assert met["aloam, memory_budget=128MB: the same accepted loops as no budget"]
    # a run of fewer than 1,000 keyframes is too short to judge growth: the budget is still filling
    assert met["aloam, memory_budget=128MB: growth per 1,000 keyframes"] is None
    assert "judged on runs of 1,000" in table["aloam, memory_budget=128MB: growth per 1,000 keyframes"]["target"]
    lcr = {k.split(": ")[1]: v for k, v in met.items() if k.startswith("aloam_lcrnet")}
    assert lcr == {"frames per second": True, "scans per CPU-second": None, "peak memory": False,
                   "growth per 1,000 keyframes": False, "APE change from no budget": False,
                   "the same accepted loops as no budget": False}
    assert table["long sequence (bench_long)"]["value"] == "sim-long-00, first 600 frames"
    results["bench_long"]["configs"] = {"aloam_lcrnet_budget_128MB_threaded": {**free, "peak_rss_mb": 1400.0}}
    met = {k: v["met"] for k, v in run_all.evaluate_targets(results).items() if "memory_budget" in k}
    assert met["aloam_lcrnet, memory_budget=128MB, threaded: peak memory"]  # the mode is not the budget
