"""`lcr train` end to end on a tiny KITTI-layout folder of synthetic street scans (tiny model)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lcr_core import config
from lcr_core.data.io import write_bin, write_kitti_poses
from lcr_core.data.sim.writer import calib_text
from lcr_core.errors import ConfigError
from lcr_core.io import atomic_write_text
from lcr_core.lcrnet import checkpoint, train
from tests.synthetic import pose_xy_yaw, scan_at, street_scene

# a straight drive, 3 m per scan, a scan far down the street (a negative for every other), and a
# second pass 60 s later with a lane offset: 3 continuous and 3 loop pairs
POSES = [(0.0, 0.0, 0.0), (3.0, 0.0, 0.02), (6.0, 0.0, 0.04), (60.0, 0.0, 0.0), (1.5, 1.0, 0.1)]
TIMES = [0.0, 0.3, 0.6, 1.2, 60.0]


def write_folder(root: Path) -> Path:
    scene = street_scene(0)
    poses = [pose_xy_yaw(*p) for p in POSES]
    seq = root / "sequences" / "00"
    for k, P in enumerate(poses):
        scan = scan_at(scene, P, beams=16, azimuths=240, seed=k)
        write_bin(seq / "velodyne" / f"{k:06d}.bin", scan.points)
    atomic_write_text(seq / "calib.txt", calib_text(np.eye(4)))
    atomic_write_text(seq / "times.txt", "".join(f"{t}\n" for t in TIMES))
    write_kitti_poses(root / "poses" / "00.txt", np.array(poses))
    return root


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return write_folder(tmp_path_factory.mktemp("kitti"))


def compose(folder: Path, out: Path, *extra: str, name: str = "registration"):
    src = f"[{{kitti: {folder}, sequence: '00', stride: 1}}]"
    return config.compose(name, ["model=tiny", f"output_dir={out}", f"data.train={src}", f"data.val={src}",
                                 f"data.cache_dir={out.parent / 'cache'}", "augment.enabled=false", "progress=false",
                                 "data.loop_fraction=null", "data.val_pairs=2", "optimizer.lr=0.001",
                                 "log_every=1", *extra], group="train")


def rows(path: Path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def train_interrupted(monkeypatch, cfg, at_step: int) -> None:
    """train.train(cfg), stopped by a KeyboardInterrupt at its `at_step`-th training step."""
    calls = {"n": 0}
    real = train.Trainer.train_step

    def interrupted(self, batch):
        calls["n"] += 1
        if calls["n"] == at_step:
            raise KeyboardInterrupt
        return real(self, batch)

    monkeypatch.setattr(train.Trainer, "train_step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train.train(cfg, log=lambda *_: None)
    monkeypatch.setattr(train.Trainer, "train_step", real)


def test_registration_learns_logs_and_resumes_an_interrupted_run_exactly(folder, tmp_path, monkeypatch):
    quiet = lambda *_: None  # noqa: E731
    straight = tmp_path / "straight"
    summary = train.train(compose(folder, straight, "epochs=2"), log=quiet)
    assert summary["epochs"] == 2 and summary["steps"] == 12  # 6 pairs per epoch
    for name in ("config.yaml", "last.pt", "model_last.pt", "best.pt", "steps.csv", "epochs.csv",
                 "history.json", "summary.json"):
        assert (straight / name).is_file(), name
    epochs = rows(straight / "epochs.csv")
    assert [int(r["epoch"]) for r in epochs] == [1, 2]
    assert {"rr", "rte", "rre", "loss_sparse", "loss_dense", "loss_keypoint_s1"} <= set(epochs[0])
    # the same pairs every epoch (no augmentation): the mean loss falls
    assert float(epochs[1]["loss_total"]) < float(epochs[0]["loss_total"])

    # the same run, interrupted 2 steps into its second epoch, then resumed
    out = tmp_path / "run"
    train_interrupted(monkeypatch, compose(folder, out, "epochs=2", "save_every_steps=2"), at_step=9)
    state = torch.load(out / "last.pt", weights_only=False)["train"]
    assert state["epoch"] == 1 and state["step_in_epoch"] == 2 and state["step"] == 8
    with pytest.raises(ConfigError, match="resume=true"):
        train.train(compose(folder, out, "epochs=2"), log=quiet)
    committed = tmp_path / "committed.pt"  # the state as another machine would find it in the repository
    committed.write_bytes((out / "last.pt").read_bytes())
    resumed = train.train(compose(folder, out, "epochs=2", "resume=true"), log=quiet)
    assert resumed["steps"] == 12 and resumed["epochs"] == 2
    assert [int(r["epoch"]) for r in rows(out / "epochs.csv")] == [1, 2]
    a = torch.load(out / "model_last.pt", weights_only=True)["state_dict"]
    b = torch.load(straight / "model_last.pt", weights_only=True)["state_dict"]
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    # continued in a fresh output_dir from the copied state: the same model, and a best.pt of its own
    moved = tmp_path / "moved"
    with pytest.raises(ConfigError, match="resume_from"):
        train.train(compose(folder, moved, "epochs=2", "resume=true", f"resume_from={tmp_path / 'none.pt'}"), log=quiet)
    train.train(compose(folder, moved, "epochs=2", "resume=true", f"resume_from={committed}"), log=quiet)
    c = torch.load(moved / "model_last.pt", weights_only=True)["state_dict"]
    assert all(torch.allclose(c[k], b[k], atol=1e-6) for k in c) and (moved / "best.pt").is_file()
    assert json.loads((moved / "summary.json").read_text())["best_epoch"] == 2
    # the checkpoints are what the plugins load
    from lcr_core.lcrnet import checkpoint

    model = checkpoint.load(out / "best.pt")
    assert model.config.widths == [16, 32, 64, 64]
    assert json.loads((out / "summary.json").read_text())["best_epoch"] in (1, 2)


def test_report_sequences_are_evaluated_beside_validation_and_never_choose_best(folder, tmp_path):
    from lcr_core.lcrnet.validation import selection_key

    src = f"[{{kitti: {folder}, sequence: '00', stride: 1}}]"
    out = tmp_path / "report"
    train.train(compose(folder, out, "epochs=1", f"data.report={src}", "data.report_pairs=2"), log=lambda *_: None)
    epoch = rows(out / "epochs.csv")[0]
    # the same two pairs as data.val through the same path: the same figures, under report_*
    for key in ("rr", "rre", "rte"):
        assert epoch[f"report_{key}"] == epoch[key], key
    metrics = {"rr": 50.0, "rte": 0.3}
    assert selection_key("registration", {**metrics, "report_rr": 100.0, "report_rte": 0.01}) == \
        selection_key("registration", metrics)


def _params(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


def test_linear_probe_trains_only_the_global_head_on_cached_features(folder, tmp_path):
    quiet = lambda *_: None  # noqa: E731
    stage1 = tmp_path / "stage1"
    train.train(compose(folder, stage1, "epochs=1", "validate=false", "steps_per_epoch=2"), log=quiet)
    out = tmp_path / "probe"
    summary = train.train(compose(folder, out, "epochs=3", f"init={stage1 / 'model_last.pt'}",
                                  "retrieval.batch=2", "retrieval.positives=2", "retrieval.negatives=2",
                                  "data.negative_distance=20.0", name="linear_probe"), log=quiet)
    assert summary["steps"] > 0 and (out / "features.pt").is_file()
    before, after = _params(stage1 / "model_last.pt"), _params(out / "model_last.pt")
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("global_head.") for k in changed)
    epochs = rows(out / "epochs.csv")
    assert epochs[0]["epoch"] == "0" and len(epochs) == 4  # the k-means head first, then 3 epochs
    assert all(k in epochs[0] for k in ("auc", "f1max", "recall_at_1"))
    aucs = [float(r["auc"]) for r in epochs]
    assert summary["best_epoch"] == aucs.index(max(aucs))  # the first best by validation AUC
    assert float(epochs[-1]["loss_triplet"]) < float(epochs[1]["loss_triplet"])


def test_probe_from_a_trained_head_with_reset_head_and_the_batch_triplet(folder, tmp_path):
    quiet = lambda *_: None  # noqa: E731
    stage1 = tmp_path / "stage1"
    train.train(compose(folder, stage1, "epochs=1", "validate=false", "steps_per_epoch=1"), log=quiet)
    probe = ["retrieval.batch=2", "retrieval.positives=2", "retrieval.negatives=2", "data.negative_distance=20.0",
             "validate=false", "steps_per_epoch=2"]
    first = tmp_path / "probe1"
    train.train(compose(folder, first, "epochs=1", f"init={stage1 / 'model_last.pt'}", *probe, name="linear_probe"),
                log=quiet)
    # a second probe from the first one's file: reset_head draws the head afresh before k-means, so
    # it trains exactly as a probe from stage 1 does (same backbone, seed and data), not from the trained head
    runs = {}
    for reset in ("true", "false"):
        out = tmp_path / f"probe2-{reset}"
        train.train(compose(folder, out, "epochs=1", f"init={first / 'model_last.pt'}",
                            f"retrieval.reset_head={reset}", *probe, name="linear_probe"), log=quiet)
        runs[reset] = _params(out / "model_last.pt")
    fresh = tmp_path / "probe-fresh"
    train.train(compose(folder, fresh, "epochs=1", f"init={stage1 / 'model_last.pt'}",
                        "retrieval.reset_head=true", *probe, name="linear_probe"), log=quiet)
    fresh_head = _params(fresh / "model_last.pt")
    assert all(torch.equal(runs["true"][k], fresh_head[k]) for k in fresh_head if k.startswith("global_head."))
    assert not torch.equal(runs["false"]["global_head.proj.weight"], fresh_head["global_head.proj.weight"])
    out = tmp_path / "batch"
    train.train(compose(folder, out, "epochs=1", f"init={stage1 / 'model_last.pt'}", "loss.batch_triplet=1.0",
                        *probe, name="linear_probe"), log=quiet)
    steps = rows(out / "steps.csv")
    assert "batch_triplet" in steps[0] and all(float(r["batch_triplet"]) >= 0 for r in steps)
    assert all(float(r["total"]) == pytest.approx(float(r["triplet"]) + float(r["batch_triplet"]), abs=2e-5)  # logged to 5 decimals
               for r in steps)


def test_probe_in_closed_form_whitens_the_cached_scans_descriptors(folder, tmp_path):
    quiet = lambda *_: None  # noqa: E731
    small_head = "model.global_dim=4"  # the whitening needs more scans (5) than output dimensions
    stage1 = tmp_path / "stage1"
    train.train(compose(folder, stage1, "epochs=1", "validate=false", "steps_per_epoch=1", small_head), log=quiet)
    probe = [f"init={stage1 / 'model_last.pt'}", "retrieval.batch=2", "retrieval.positives=2",
             "retrieval.negatives=2", "data.negative_distance=20.0", "retrieval.whiten=true", small_head]
    out = tmp_path / "white"
    summary = train.train(compose(folder, out, "epochs=0", *probe, name="linear_probe"), log=quiet)
    assert summary["steps"] == 0 and summary["best_epoch"] == 0
    assert "auc" in rows(out / "epochs.csv")[0]
    model = checkpoint.load(out / "best.pt").eval()
    cached = torch.load(out / "features.pt", weights_only=True)["features"]
    with torch.no_grad():
        y = model.global_head.proj(torch.cat([model.global_head.vlad(f.float()) for f in cached]))
    assert torch.allclose(y.T @ y, torch.eye(4), atol=1e-4)  # whitened over exactly the cached scans
    before, after = _params(stage1 / "model_last.pt"), _params(out / "best.pt")
    assert all(torch.equal(before[k], after[k]) for k in before if not k.startswith("global_head."))
    logged = []
    train.train(compose(folder, tmp_path / "yaw", "epochs=0", *probe, "retrieval.whiten_yaw_copies=1",
                        name="linear_probe"), log=logged.append)
    assert any("PCA whitening of 10 VLAD vectors (5 cached scans, 1 more of each at a random yaw" in line
               for line in logged)
    turned = _params(tmp_path / "yaw" / "best.pt")["global_head.proj.weight"]
    assert not torch.allclose(turned, after["global_head.proj.weight"])  # the turned copies change the fit
    wide = tmp_path / "stage1-wide"
    train.train(compose(folder, wide, "epochs=1", "validate=false", "steps_per_epoch=1"), log=quiet)
    with pytest.raises(ConfigError, match="retrieval.whiten: .*5 scans for 32 output dimensions"):
        train.train(compose(folder, tmp_path / "wide", "epochs=0", *probe[1:-1], f"init={wide / 'model_last.pt'}",
                            name="linear_probe"), log=quiet)


def test_batch_triplet_and_reset_head_are_refused_outside_the_probe(folder, tmp_path):
    with pytest.raises(ConfigError, match="loss.batch_triplet"):
        train.settings_from_config(compose(folder, tmp_path / "a", "loss.batch_triplet=1.0"))
    with pytest.raises(ConfigError, match="reset_head"):
        train.settings_from_config(compose(folder, tmp_path / "b", "retrieval.reset_head=true"))
    with pytest.raises(ConfigError, match="retrieval.whiten"):
        train.settings_from_config(compose(folder, tmp_path / "d", "retrieval.whiten=true"))
    with pytest.raises(ConfigError, match="whiten_yaw_copies=2: .*with retrieval.whiten=true"):
        train.settings_from_config(compose(folder, tmp_path / "e", "retrieval.whiten_yaw_copies=2", name="linear_probe"))
    with pytest.raises(ConfigError, match="batch_triplet_positive='easiest'"):
        train.settings_from_config(compose(folder, tmp_path / "c", "loss.batch_triplet_positive=easiest",
                                           name="linear_probe"))


@pytest.mark.parametrize("strategy", ["fine_tune", "end_to_end"])
def test_joint_strategies_update_backbone_and_head(folder, tmp_path, strategy):
    quiet = lambda *_: None  # noqa: E731
    extra = ["epochs=1", "steps_per_epoch=2", "validate=false", "data.negative_distance=20.0"]
    start = None
    if strategy == "fine_tune":
        stage1 = tmp_path / "stage1"
        train.train(compose(folder, stage1, "epochs=1", "validate=false", "steps_per_epoch=1"), log=quiet)
        start = stage1 / "model_last.pt"
        extra.append(f"init={start}")
    out = tmp_path / strategy
    summary = train.train(compose(folder, out, *extra, name=strategy), log=quiet)
    assert summary["steps"] == 2
    steps = rows(out / "steps.csv")
    assert {"triplet", "sparse", "dense"} <= set(steps[0])
    after = _params(out / "model_last.pt")
    if start is not None:
        before = _params(start)
        for prefix in ("encoder.", "global_head.", "matching."):
            assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith(prefix)), prefix


def test_bad_settings_are_config_errors(folder, tmp_path):
    with pytest.raises(ConfigError, match="strategy"):
        train.settings_from_config(compose(folder, tmp_path, "strategy=joint"))
    with pytest.raises(ConfigError, match="end_to_end"):
        train.settings_from_config(compose(folder, tmp_path, "init=x.pt", name="end_to_end"))
    with pytest.raises(ConfigError, match="unknown key"):
        compose(folder, tmp_path, "optimizer.momentum=0.9")


def test_cli_train_runs_an_epoch(folder, tmp_path, capsys):
    from lcr_core.cli import main

    out = tmp_path / "cli"
    src = f"[{{kitti: {folder}, sequence: '00', stride: 1}}]"
    rc = main(["train", "registration", "model=tiny", f"output_dir={out}", f"data.train={src}", "data.val=[]",
               f"data.cache_dir={tmp_path / 'cache'}", "epochs=1", "steps_per_epoch=2", "progress=false", "data.num_workers=1"])
    assert rc == 0
    assert "lcr train: wrote" in capsys.readouterr().out
    assert len(rows(out / "epochs.csv")) == 1


def test_probe_ema_saves_the_averaged_head_and_resumes_it(folder, tmp_path, monkeypatch):
    quiet = lambda *_: None  # noqa: E731
    stage1 = tmp_path / "stage1"
    train.train(compose(folder, stage1, "epochs=1", "validate=false", "steps_per_epoch=1"), log=quiet)
    probe = [f"init={stage1 / 'model_last.pt'}", "retrieval.batch=2", "retrieval.positives=2",
             "retrieval.negatives=2", "data.negative_distance=20.0", "validate=false", "steps_per_epoch=2",
             "retrieval.ema=0.5", "epochs=2", "save_every_steps=1"]
    straight = tmp_path / "straight"
    train.train(compose(folder, straight, *probe, name="linear_probe"), log=quiet)
    state = torch.load(straight / "last.pt", weights_only=False)
    saved = _params(straight / "model_last.pt")
    heads = [k for k in saved if k.startswith("global_head.")]
    # the file holds the average, the training state both the raw weights and the average
    assert all(torch.equal(saved[k], state["ema"][k.removeprefix("global_head.")]) for k in heads)
    assert any(not torch.equal(saved[k], state["model"][k]) for k in heads)
    assert all(torch.equal(saved[k], state["model"][k]) for k in saved if k not in heads)
    # interrupted after 3 of 4 steps, resumed: the same average
    out = tmp_path / "run"
    train_interrupted(monkeypatch, compose(folder, out, *probe, name="linear_probe"), at_step=4)
    train.train(compose(folder, out, *probe, "resume=true", name="linear_probe"), log=quiet)
    resumed = _params(out / "model_last.pt")
    assert all(torch.allclose(resumed[k], saved[k], atol=1e-6) for k in heads)
    with pytest.raises(ConfigError, match="retrieval.ema=1.5"):
        train.settings_from_config(compose(folder, tmp_path / "c", "retrieval.ema=1.5", name="linear_probe"))


TRAIN_CONFIGS = sorted(p.stem for p in (Path(__file__).parents[2] / "configs" / "train").glob("*.yaml"))


@pytest.mark.parametrize("name", TRAIN_CONFIGS)
def test_every_shipped_train_config_composes_into_valid_settings(name):
    settings, model_cfg = train.settings_from_config(config.compose(name, [], group="train"))
    assert settings.strategy in train.STRATEGIES and settings.data.train
    if name == "sim_random_probe":  # the shipped head's recipe (weights/MODEL_CARD.md); init= on the command line
        assert settings.retrieval.whiten and settings.retrieval.whiten_yaw_copies == 1 and settings.retrieval.reset_head
        assert settings.epochs == 0 and model_cfg.clusters == 32 and settings.init is None
        assert len(settings.data.train) == 64 and len(settings.data.val) == 4
        assert [e["preset"] for e in settings.data.train] == [f"rand-train-{i}" for i in range(64)]
        assert all(e["stride"] == 12 for e in settings.data.train)
