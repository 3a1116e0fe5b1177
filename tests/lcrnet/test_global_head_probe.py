"""Issue 6: the linear probe's triplet loss sat at the margin because a randomly initialised NetVLAD
gives every place the same descriptor. Toy encoder features shaped like the shipped backbone's S4
features: a component shared by every point of every scan, local "words" (cluster structure), and
places that differ only by small place-specific changes of each word, so that the mean feature of
every scan is nearly the same (cos ~0.99 between places; 0.98 in the real cached features)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from lcr_core.lcrnet.global_head import NetVLAD, assignment_entropy
from lcr_core.lcrnet.losses import triplet_loss

DIM, WORDS, PLACES = 32, 12, 8


def toy_world(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    common = F.normalize(torch.randn(DIM, generator=g), dim=0) * 2.0
    words = 0.4 * torch.randn(WORDS, DIM, generator=g)
    offsets = 0.05 * torch.randn(PLACES, WORDS, DIM, generator=g)  # what tells places apart

    def scan(place: int, n: int = 120) -> torch.Tensor:
        idx = torch.randint(WORDS, (n,), generator=g)
        return common + words[idx] + offsets[place, idx] + 0.1 * torch.randn(n, DIM, generator=g)

    return scan


def describe(head: NetVLAD, clouds: list[torch.Tensor]) -> torch.Tensor:
    return head(torch.cat(clouds), torch.tensor([len(c) for c in clouds]))


def probe_losses(head: NetVLAD, scan, steps: int, lr: float = 5e-4, seed: int = 1) -> list[float]:
    """Lazy triplet steps (margin 0.5): anchors of all places, 2 positives (the same place), 3
    negatives (other places), every cloud freshly sampled."""
    g = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(head.parameters(), lr=lr)
    out = []
    for _ in range(steps):
        neg_places = [[int(p) for p in (a + 1 + torch.randperm(PLACES - 1, generator=g)[:3]) % PLACES]
                      for a in range(PLACES)]
        d_a = describe(head, [scan(a) for a in range(PLACES)])
        d_p = describe(head, [scan(a) for a in range(PLACES) for _ in range(2)]).view(PLACES, 2, -1)
        d_n = describe(head, [scan(n) for ns in neg_places for n in ns]).view(PLACES, 3, -1)
        loss = triplet_loss(d_a, d_p, d_n, margin=0.5)
        opt.zero_grad()
        loss.backward()
        opt.step()
        out.append(loss.item())
    return out


def test_random_head_assigns_uniformly_describes_every_place_alike_and_does_not_learn():
    # The failure mode itself (the shipped stage 2), and proof that the probe test below can fail.
    torch.manual_seed(0)
    scan = toy_world()
    head = NetVLAD(DIM, clusters=8, out_dim=16)
    clouds = [scan(p) for p in range(PLACES)]
    assert assignment_entropy(head, torch.cat(clouds)) > 0.95
    d = describe(head, clouds)
    assert (d @ d.T)[~torch.eye(PLACES, dtype=torch.bool)].min() > 0.95
    losses = probe_losses(head, scan, steps=30)
    assert min(losses[-5:]) > 0.45  # the margin is 0.5


def test_init_from_features_gives_sharp_assignment_and_distinct_descriptors():
    torch.manual_seed(0)
    scan = toy_world()
    head = NetVLAD(DIM, clusters=8, out_dim=16)
    info = head.init_from_features([scan(p) for p in range(PLACES)], sharpness=100.0)
    clouds = [scan(p) for p in range(PLACES)]  # fresh clouds: not the ones clustered
    entropy = assignment_entropy(head, torch.cat(clouds))
    assert entropy < 0.5 and abs(entropy - info["entropy"]) < 0.1
    soft = head.soft_assignment(torch.cat(clouds))
    assert soft.argmax(1).unique().numel() >= 6  # no single cluster takes every feature
    assert torch.equal(head.proj.bias, torch.zeros_like(head.proj.bias))
    d = describe(head, clouds)
    assert (d @ d.T)[~torch.eye(PLACES, dtype=torch.bool)].mean() < 0.9
    assert torch.allclose(d.norm(dim=1), torch.ones(PLACES), atol=1e-5)


def test_a_few_probe_steps_bring_the_triplet_loss_well_below_the_margin():
    torch.manual_seed(0)
    scan = toy_world()
    head = NetVLAD(DIM, clusters=8, out_dim=16)
    head.init_from_features([scan(p) for p in range(PLACES)])
    losses = probe_losses(head, scan, steps=30)
    assert math.isfinite(losses[-1])
    assert sum(losses[-5:]) / 5 < 0.1  # a fifth of the margin, on fresh clouds every step
    # and places are retrieved: each fresh query's nearest database descriptor is its own place
    with torch.no_grad():
        db = describe(head, [scan(p) for p in range(PLACES)])
        q = describe(head, [scan(p) for p in range(PLACES)])
    assert (torch.cdist(q, db).argmin(1) == torch.arange(PLACES)).float().mean() >= 0.75


def test_linear_probe_run_starts_from_kmeans_clusters_on_its_cached_features(tmp_path):
    from lcr_core.lcrnet import checkpoint, train
    from tests.lcrnet.test_train import compose, write_folder

    folder = write_folder(tmp_path / "kitti")
    entropies = {}
    for init in (True, False):
        out = tmp_path / f"probe_{init}"
        lines: list[str] = []
        train.train(compose(folder, out, "epochs=1", "steps_per_epoch=1", "validate=false", "retrieval.batch=2",
                            "retrieval.positives=2", "retrieval.negatives=2", "data.negative_distance=20.0",
                            f"retrieval.init_clusters={str(init).lower()}", "init=null",  # a random backbone will do
                            name="linear_probe"), log=lines.append)
        assert any("k-means" in line for line in lines) == init
        feats = torch.cat([f.float() for f in torch.load(out / "features.pt", weights_only=True)["features"]])
        head = checkpoint.load(out / "model_last.pt").global_head
        entropies[init] = assignment_entropy(head, feats)
    assert entropies[True] < 0.5 < 0.9 < entropies[False]
