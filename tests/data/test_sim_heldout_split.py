"""The held-out split of the randomized sequences is enforced: `lcr train` and `lcr calibrate`
refuse held-out sequences before anything is rendered (training may only report on them)."""

from __future__ import annotations

import pytest

from lcr_core import cli, config
from lcr_core.errors import ConfigError
from lcr_core.lcrnet.train_settings import settings_from_config
from lcr_core.slam import calibrate


@pytest.mark.parametrize("key", ["train", "val"])
def test_train_refuses_a_held_out_entry(key):
    entries = "[{preset: rand-train-1, stride: 6}, {preset: rand-heldout-4, stride: 6}]"
    cfg = config.compose("sim_random", [f"data.{key}={entries}"], group="train")
    with pytest.raises(ConfigError, match=rf"train\.data\.{key}\[1\].*'rand-heldout-4' is a held-out sequence"):
        settings_from_config(cfg)


def test_a_preset_range_is_checked_entry_by_entry():
    cfg = config.compose("sim_random", ["data.train=[{preset: rand-heldout-3..4, stride: 6}]"], group="train")
    with pytest.raises(ConfigError, match=r"train\.data\.train\[0\].*'rand-heldout-3' is a held-out sequence"):
        settings_from_config(cfg)


def test_held_out_sequences_may_be_reported_on_during_training():
    cfg = config.compose("sim_random", ["data.report=[{preset: rand-heldout-4, stride: 6}]"], group="train")
    settings, _ = settings_from_config(cfg)  # data.report never chooses best.pt (test_train.py)
    assert settings.data.report[0]["preset"] == "rand-heldout-4"


def test_train_cli_stops_with_one_line(tmp_path, capsys):
    rc = cli.main(["train", "sim_random", f"output_dir={tmp_path}", "data.train=[{preset: rand-heldout-0}]"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "rand-heldout-0" in err and "held-out" in err and not (tmp_path / "config.yaml").exists()


def test_sim_random_uses_no_held_out_sequence():
    settings, _ = settings_from_config(config.compose("sim_random", [], group="train"))
    names = [e["preset"] for e in settings.data.train + settings.data.val]
    assert names and all(n.startswith(("rand-train-", "rand-val-")) for n in names)
    assert not {e["preset"] for e in settings.data.train} & {e["preset"] for e in settings.data.val}


def _slam_cfg(tmp_path, *extra):
    return config.compose("aloam_sc_icp", ["registration=icp", f"output_dir={tmp_path}",
                                           f"dataset.cache_dir={tmp_path / 'sim'}", *extra])


def test_calibrate_refuses_held_out_presets(tmp_path):
    with pytest.raises(ConfigError, match="calibrate --presets: 'rand-heldout-2' is a held-out sequence"):
        calibrate.run(_slam_cfg(tmp_path), presets=["sim-demo", "rand-heldout-2"], echo=lambda *a: None)
    with pytest.raises(ConfigError, match="dataset.preset: 'rand-heldout-5'"):
        calibrate.run(_slam_cfg(tmp_path, "dataset.preset=rand-heldout-5"), echo=lambda *a: None)
    assert not (tmp_path / "sim").exists()  # refused before rendering anything


def test_calibrate_cli_names_the_entry(tmp_path, capsys):
    rc = cli.main(["calibrate", "aloam_sc_icp", "registration=icp", f"output_dir={tmp_path}",
                   f"dataset.cache_dir={tmp_path / 'sim'}", "--presets", "rand-heldout-9"])
    assert rc == 2 and "rand-heldout-9" in capsys.readouterr().err
