"""The transfer matrix: front-ends x loop closing, columns of our presets rendered with other sensors,
reversed revisits and tunnels. The full matrix composes; a two-cell subset of the small one runs end to
end into a table with its rows and columns."""

import numpy as np
from omegaconf import OmegaConf

from lcr_core.data.sim.dataset import SimDataset
from lcr_core.experiments import sweep

ROWS = {f"{fe} / {lc}" for fe in ("kiss_icp", "aloam", "floam") for lc in ("sc_icp", "lcrnet")}


def test_the_transfer_matrices_cross_every_front_end_and_loop_closer_with_every_column():
    for name, columns in (("slam_transfer", {"town00-64b", "town00-32b-blind70", "town00-16b", "town01-reversed-64b",
                                              "town01-reversed-32b-blind70", "town01-reversed-16b", "tunnel02-64b",
                                              "tunnel01-32b-blind70", "rand-heldout-10-40b"}),
                          ("slam_transfer_small", {"demo-64b", "demo-32b-blind70", "demo-16b"})):
        m = sweep.load_matrix(name)
        cells = sweep.expand(m)
        sweep.prepare(m, cells)
        assert not [c.error for c in cells if c.error]
        assert {f"{c.labels['front_end']} / {c.labels['loop_closing']}" for c in cells} == ROWS
        assert {c.labels["sequence"] for c in cells} == columns and len(cells) == len(ROWS) * len(columns)
        assert len({c.hash for c in cells}) == len(cells)
        for c in cells:  # the rows are the shipped configs, whichever front-end they swap in
            cfg = OmegaConf.create(c.config_yaml)
            assert cfg.slam_configs == [{"sc_icp": "aloam_sc_icp", "lcrnet": "aloam_lcrnet"}[c.labels["loop_closing"]]]
            assert f"odometry={c.labels['front_end']}" in cfg.slam_overrides
            if "blind70" in c.labels["sequence"] and "tunnel01" not in c.labels["sequence"]:
                assert cfg.dataset.sensor == "hdl32" and cfg.dataset.sensor_params.blind_sector_deg == 70.0
            if c.labels["sequence"].endswith("16b"):
                assert len(cfg.dataset.sensor_params.elevations_deg) == 16


def test_sensor_params_render_a_blind_sector_and_16_beams(tmp_path):
    common = dict(preset="sim-demo", cache_dir=str(tmp_path), frames=3, azimuths=256, progress=False, sensor="hdl32")
    blind = SimDataset(**common, sensor_params={"blind_sector_deg": 70.0})[2].points
    full = SimDataset(**common)[2].points
    behind = lambda p: (np.abs(np.degrees(np.arctan2(p[:, 1], p[:, 0]))) > 150.0).sum()  # noqa: E731
    assert behind(full) > 100 and behind(blind) == 0
    rings = SimDataset(**common, sensor_params={"elevations_deg": list(np.linspace(15.0, -15.0, 16))})[2].points
    elevation = np.degrees(np.arctan2(rings[:, 2], np.linalg.norm(rings[:, :2], axis=1)))
    assert len(np.unique(np.round(elevation[np.linalg.norm(rings, axis=1) > 5.0]))) <= 40 < len(full) // 100
    assert len(rings) < 0.7 * len(full)


def test_a_two_cell_subset_of_the_small_matrix_runs_into_its_table(tmp_path):
    m = sweep.load_matrix("slam_transfer_small", [f"output_dir={tmp_path / 'sweep'}", "workers=1",
                                                  f"cell.dataset.cache_dir={tmp_path / 'sim'}", "cell.dataset.frames=40"])
    short = ("system.progress=false, system.checkpoint_every=0, odometry=kiss_icp, loop_closing.exclude_recent=8, "
             "loop_closing.rate_hz=0, loop_closing.rho_s=0.6")
    m.axes = {"front_end": {"kiss_icp": [f"slam_overrides=[{short}]"]},
              "loop_closing": {"sc_icp": m.axes.loop_closing.sc_icp},
              "sequence": {k: m.axes.sequence[k] for k in ("demo-64b", "demo-32b-blind70")}}
    result = sweep.run_matrix(m)
    assert len(result.rows) == 2 and not [r.get("error") for r in result.rows if r.get("error")]
    for row in result.rows:
        assert row["front_end"] == "kiss_icp" and row["loop_closing"] == "sc_icp"
        assert np.isfinite(row["ape_rmse"]) and "loops_accepted" in row and row["loops_false"] == 0
        assert row["odometry_ape_rmse"] > 0  # the target's reference, from the same run
    layout = result.markdown.split("#### Paper layout")[1]
    header = next(line for line in layout.splitlines() if line.startswith("|"))
    assert "demo-64b" in header and "demo-32b-blind70" in header
    assert any(line.startswith("| kiss_icp / sc_icp |") for line in layout.splitlines())
    assert (tmp_path / "sweep" / "results.csv").read_text().count("\n") == 3
