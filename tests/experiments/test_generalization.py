"""The generalization suite: registration and retrieval rows over held-out sensor x world x revisit
columns and the real KITTI loop pairs, in one table with a target check per column. The full suite's
columns cover every held-out factor; the small one runs end to end."""

import json
import math

import pytest
from omegaconf import OmegaConf

from lcr_core.data.sim import randomized
from lcr_core.data.sim.sensors import sensor
from lcr_core.data.sim.sequences import get_spec
from lcr_core.errors import ConfigError
from lcr_core.experiments import suite, sweep
from tests import kitti_loops

REGISTRATION = ["lcrnet_lgr", "lcrnet_ransac", "lcrnet_lgr_fine", "fpfh_ransac", "sc_icp"]
RETRIEVAL = ["lcrnet", "scan_context"]
UNIT = ("auc", "f1max", "recall_at_1", "ir", "mr", "hr", "pir", "pmr", "phr")  # fractions


def _draws(m):
    """(beams, world, reverse with a blind sector, held-out factors) per column, from the generator."""
    out = {}
    for label, overrides in m.axes.sequence.items():
        (preset,) = [o.split("=", 1)[1] for o in overrides if o.startswith("dataset.preset=")]
        spec = get_spec(preset)
        s = sensor(spec.sensor, **spec.sensor_params)
        out[label] = (s.beams, spec.world, randomized.reverses(spec) and s.blind_sector_deg > 0,
                      randomized.held_out_factors(spec))
    return out


def test_the_full_suite_covers_every_held_out_factor_and_composes():
    m = sweep.load_matrix("generalization")
    draws = _draws(m)
    assert all(randomized.is_held_out(label) and factors for label, (*_, factors) in draws.items())
    lo, hi = randomized.HELD_OUT.beams
    assert {b for b, *_ in draws.values()} >= {b for b in randomized.BEAMS if lo <= b <= hi}
    assert any(w in randomized.HELD_OUT.worlds for _, w, _, _ in draws.values())
    assert any(rev and "sensor" not in f for _, _, rev, f in draws.values())  # the revisit factor alone
    assert any(lo <= b <= hi and w not in randomized.HELD_OUT.worlds for b, w, _, _ in draws.values())
    for label, (beams, world, reverse, _) in draws.items():  # the comments beside the columns are true
        description = suite.describe_column(OmegaConf.create({"preset": label}))
        assert description.startswith(f"{beams}b, {world}, {'reverse' if reverse else ''}")
    assert _draws(sweep.load_matrix("generalization_small")).keys() <= draws.keys()
    rows = {}
    for name in m.parts:
        sub = suite.part_matrix(m, name)
        cells = sweep.expand(sub)
        sweep.prepare(sub, cells)
        assert not [c.error for c in cells if c.error]
        assert {c.labels["sequence"] for c in cells} == set(draws)
        rows[name] = list(dict.fromkeys(c.labels["method"] for c in cells))
        for c in cells:
            cfg = OmegaConf.create(c.config_yaml)
            assert cfg.kind == name and cfg[name].name == c.labels["method"].removesuffix("_fine")
            assert ("icp_refine" in cfg[name]) is c.labels["method"].endswith("_fine")
            assert cfg.dataset.preset == c.labels["sequence"] and cfg.output_dir.startswith(str(m.output_dir))
    assert rows == {"registration": REGISTRATION, "retrieval": RETRIEVAL}


def test_suite_keys_are_checked_and_ordinary_matrices_keep_their_keys(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("kind: suite\noutput_dir: x\nparts: {registration: {axes: {}}}\n")
    with pytest.raises(ConfigError, match="parts.registration needs a 'base'"):
        sweep.load_matrix(bad)
    plain = tmp_path / "m.yaml"
    plain.write_text("kind: retrieval\nbase: retrieval_small\noutput_dir: x\nparts: {}\n")
    with pytest.raises(ConfigError, match="unknown matrix key"):
        sweep.load_matrix(plain)


def test_target_checks_follow_the_numbers():
    reg = suite.check_target("registration", {"rr": 90.0, "rte": 0.1}, {"rr": 90.0, "rte": 0.2})
    assert reg == {"pass": True, "detail": "pass"}
    assert not suite.check_target("registration", {"rr": 80.0, "rte": 0.1}, {"rr": 90.0, "rte": 0.2})["pass"]
    assert not suite.check_target("registration", {"rr": 0.0, "rte": None}, {"rr": 0.0, "rte": None})["pass"]
    assert not suite.check_target("retrieval", {"auc": 0.9, "f1max": 0.8}, {"auc": 0.9, "f1max": 0.7})["pass"]
    assert suite.check_target("retrieval", {"auc": 0.9, "f1max": 0.8}, {"auc": 0.8, "f1max": 0.7})["pass"]
    assert suite.check_target("retrieval", None, {"auc": 0.8})["pass"] is None


def _table(markdown):
    """{row label: {column: cell}} of the suite's table."""
    lines = [line for line in markdown.splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return {cells[0]: dict(zip(header[1:], cells[1:]))
            for cells in ([c.strip() for c in line.strip("|").split("|")] for line in lines[:1] + lines[2:])}


def _run(tmp_path, capsys=None):
    from lcr_core.cli import main

    args = ["sweep", "generalization_small", f"output_dir={tmp_path / 'sweep'}",
            f"cell.dataset.cache_dir={tmp_path / 'sim'}", f"cell.eval.cache_dir={tmp_path / 'eval'}"]
    assert main(args) == 0
    return json.loads((tmp_path / "sweep" / "results.json").read_text()), (tmp_path / "sweep" / "results.md").read_text()


def test_the_small_suite_runs_into_one_table_with_targets_and_the_kitti_column(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(suite.KITTI_ENV, str(tmp_path / "no-kitti-here"))
    saved, md = _run(tmp_path)
    assert md in capsys.readouterr().out  # printed as written
    rows, table = saved["rows"], _table(md)
    columns = ["rand-heldout-14", "rand-heldout-16"]
    assert list(table[""]) == [*columns, "kitti", "ms per stage (simulated columns)"]
    assert saved["kitti"].startswith("absent") and table["columns"]["kitti"].startswith("absent")
    assert "held out: sensor, revisit" in table["columns"]["rand-heldout-14"]
    assert "yard" in table["columns"]["rand-heldout-16"]
    by = {(r["method"], r["sequence"]): r for r in rows}
    assert len(rows) == len(by) == (len(REGISTRATION) + len(RETRIEVAL)) * len(columns)
    assert not [r["error"] for r in rows if r.get("error")]
    for (method, column), r in by.items():
        kind = "registration" if method in REGISTRATION else "retrieval"
        assert r["part"] == kind
        values = {k: r[k] for k in UNIT if k in r}
        if kind == "registration":
            values["rr"] = r["rr"] / 100.0
            assert r["pairs"] == 3 and r["registration_ms"] > 0
            assert set(UNIT[3:]) <= set(r) if method.startswith("lcrnet") else not set(UNIT[3:]) & set(r)
            shown = f"{r['rr']:.1f} / " + ("–" if r.get("rte") is None else f"{r['rte']:.2f}")
        else:
            assert r["queries"] > 0 and r["descriptor_ms"] > 0 and r["query_ms"] > 0
            shown = f"{r['auc']:.3f} / {r['f1max']:.3f}"
        assert values and all(0.0 <= v <= 1.0 for v in values.values()), (method, column, values)
        assert table[method][column] == shown
        assert table[method]["kitti"] == "absent"
        runtime = table[method]["ms per stage (simulated columns)"]
        assert runtime.startswith("registration " if kind == "registration" else "descriptor ")
    def holds(name, a, b):  # the targets, from the rows' numbers
        if name == "lcrnet_lgr vs fpfh_ransac":
            return a["rr"] >= b["rr"] and None not in (a.get("rte"), b.get("rte")) and a["rte"] < b["rte"]
        return a["auc"] > b["auc"] and a["f1max"] > b["f1max"]

    for name in ("lcrnet_lgr vs fpfh_ransac", "lcrnet vs scan_context"):
        method, versus = name.split(" vs ")
        row = next(v for k, v in table.items() if k.startswith(f"target: {name}"))
        for column in columns:
            expected = holds(name, by[(method, column)], by[(versus, column)])
            assert saved["targets"][column][name]["pass"] is expected
            assert row[column] == "pass" if expected else row[column].startswith("FAIL")
        assert saved["targets"]["kitti"][name]["pass"] is None and row["kitti"] == "n/a"

    # the real KITTI pairs where they are: registration rows only, the simulated cells read back
    if not (kitti_loops.DATA / "pairs.txt").is_file():
        pytest.skip("the real KITTI loop pairs are absent (tests/kitti_loops.py)")
    monkeypatch.delenv(suite.KITTI_ENV)
    from lcr_core.eval import runner

    monkeypatch.setattr(runner, "evaluate", lambda *a, **k: pytest.fail("a finished cell was rerun"))
    saved, md = _run(tmp_path)
    table = _table(md)
    assert saved["kitti"] == "present: 3 real KITTI loop pairs"
    kitti = {r["method"]: r for r in saved["rows"] if r["sequence"] == "kitti"}
    assert sorted(kitti) == sorted(REGISTRATION)
    for method, r in kitti.items():
        assert not r.get("error") and r["pairs"] == 3 and 0.0 <= r["rr"] / 100.0 <= 1.0
        assert table[method]["kitti"].startswith(f"{r['rr']:.1f} / ")
    assert all(table[m]["kitti"] == "n/a" for m in RETRIEVAL)
    check = saved["targets"]["kitti"]["lcrnet_lgr vs fpfh_ransac"]
    a, b = kitti["lcrnet_lgr"], kitti["fpfh_ransac"]
    assert check["pass"] is (a["rr"] >= b["rr"] and a["rte"] < b["rte"])
    assert math.isfinite(kitti["fpfh_ransac"]["rte"])
