"""bench_lcrnet's model choice and paired rounds, and gpu_mode_ratio's measurement, on the CPU."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _module(name: str):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))  # gpu_mode_ratio imports bench_lcrnet by name
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmarked_model_is_the_checkpoint_only_for_its_config(tmp_path):
    bl = _module("bench_lcrnet")
    from lcr_core.lcrnet import checkpoint

    tiny = bl.load_config("tiny")
    torch_model = bl.LCRNet(tiny)
    path = checkpoint.save(tmp_path / "tiny.pt", torch_model)
    model, weights = bl.benchmarked_model(tiny, path)
    assert weights == str(path)
    for name, value in torch_model.state_dict().items():
        assert (model.state_dict()[name] == value).all(), name
    other, weights = bl.benchmarked_model(bl.load_config("small"), path)
    assert weights.startswith("random") and other.config.widths == [32, 64, 128, 256]
    _, weights = bl.benchmarked_model(tiny, tmp_path / "absent.pt")
    assert weights.startswith("random")


@pytest.fixture(scope="module")
def street_pair():
    rng = np.random.default_rng(0)
    ground = np.c_[rng.uniform(-20, 20, (3000, 2)), rng.normal(0, 0.02, 3000)]
    walls = np.c_[rng.uniform(-20, 20, 1500), np.repeat([-6.0, 6.0], 750), rng.uniform(0, 4, 1500)]
    a = np.concatenate([ground, walls]).astype(np.float32)
    return a, (a + np.array([1.0, 0.0, 0.0], dtype=np.float32)).astype(np.float32)


def test_mode_ratio_rounds_synchronise_around_each_clock_reading(street_pair):
    bl = _module("bench_lcrnet")
    model = bl.LCRNet(bl.load_config("tiny")).eval()
    a, b = street_pair
    pa, pb = model.pyramid(a), model.pyramid(b)
    calls = []
    ratios = bl.mode_ratio_rounds(model, pa, pb, 2, sync=lambda: calls.append(1))
    assert len(ratios) == 2 and all(r > 1.0 for r in ratios)  # a pair costs more than one retrieval
    assert len(calls) == 6


def test_gpu_mode_ratio_measures_on_the_cpu(street_pair, tmp_path):
    gm = _module("gpu_mode_ratio")
    a, b = street_pair
    path = tmp_path / "a.bin"
    np.c_[a, np.zeros(len(a), np.float32)].astype(np.float32).tofile(path)
    assert np.array_equal(gm.read_scan(str(path)), a)
    import torch

    model = gm.bl.LCRNet(gm.bl.load_config("tiny")).eval()
    out = gm.measure(model, a, b, torch.device("cpu"), rounds=2, warmup=1)
    assert len(out["rounds"]) == 2 and out["ratio"] > 1.0 and out["ratio_with_pyramids"] > 1.0
    assert out["pair_ms_with_pyramids"] > out["retrieval_ms_with_pyramid"] > 0.0
