"""ETH / UCY in the BIWI obsmat.txt layout, and the 8-observed / 12-predicted protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from tests.test_pipeline import compose_train
from topotorch.data.eth_ucy import make_eth_ucy_dataset, read_obsmat
from topotorch.pipeline import train


def write_obsmat(folder, n_people=40, step=10, seed=0):
    """Pedestrians crossing a 16 x 12 m plaza left to right, below or above a kiosk, in
    the obsmat layout: frame, id, x, z, y, vx, vz, vy (floats in exponent form)."""
    rng = np.random.default_rng(seed)
    rows = []
    for pid in range(1, n_people + 1):
        n = int(rng.integers(12, 30))
        y0 = rng.choice([2.5, 9.5]) + rng.normal(0, 0.4)
        x = np.linspace(0.5, 15.5, n) + rng.normal(0, 0.05, n)
        y = y0 + rng.normal(0, 0.05, n)
        f0 = int(rng.integers(0, 50)) * step
        for k in range(n):
            rows.append((f0 + k * step, pid, x[k], 0.0, y[k], 1.0, 0.0, 0.0))
    rows.sort()
    text = "\n".join("   ".join(f"{v:.7e}" for v in r) for r in rows) + "\n"
    (folder / "obsmat.txt").write_text(text)
    scene = {"name": "plaza", "boundary": [[0, 0], [16, 0], [16, 12], [0, 12]],
             "obstacles": [{"name": "kiosk", "polygon": [[7, 5], [9, 5], [9, 7], [7, 7]]}]}
    (folder / "plaza.yaml").write_text(yaml.safe_dump(scene))
    return folder / "obsmat.txt", folder / "plaza.yaml"


def test_obsmat_columns_frames_and_ids(tmp_path):
    path, _ = write_obsmat(tmp_path, n_people=3, step=6)
    tracks = read_obsmat(path)
    assert sorted(t.id for t in tracks) == ["1", "2", "3"]  # ids written as floats
    for t in tracks:
        np.testing.assert_allclose(np.diff(t.times), 0.4)  # 6 frames a step at 2.5 a second
        assert t.points[:, 0].min() < 1.0 and t.points[:, 0].max() > 15.0  # x: column 2
        assert 1.0 < t.points[:, 1].mean() < 11.0  # y: column 4, not z (column 3, all 0)
    fixed = read_obsmat(path, frame_step=12)
    np.testing.assert_allclose(np.diff(fixed[0].times), 0.2)


def test_the_dataset_is_fixed_rate_and_labels_the_kiosk(tmp_path):
    path, scene = write_obsmat(tmp_path)
    data = make_eth_ucy_dataset(path, scene)
    assert data.train.n_steps == 20 and data.train.valid is not None
    assert data.info["filters"]["preset"] == "none"
    words = set(data.pooled().words)
    assert words == {(), (1,)}  # below the kiosk: no crossing; above: across its ray
    # a 12-annotation pedestrian is valid on 12 steps of 20
    assert data.pooled().valid.sum(axis=1).min() >= 12


def test_eth_ucy_8_12_trains_under_the_future_protocol(tmp_path):
    path, scene = write_obsmat(tmp_path, n_people=60)
    cfg = compose_train(["name=eth", "experiment=eth_ucy_8_12", f"dataset.path={path}",
                         f"dataset.scene={scene}", "evaluation.n_samples=0",
                         "evaluation.n_resamples=100", "evaluation.figures=false"])
    assert cfg.evaluation.protocol == "future" and list(cfg.evaluation.t_obs) == [8]
    assert cfg.dataset.dt == pytest.approx(0.4) and cfg.dataset.n_steps == 20
    train(cfg, output_dir=tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["protocol"] == "future"
    assert list(metrics["methods"]["ours"]["ade"]) == ["t=8"]
    assert np.isfinite(metrics["methods"]["ours"]["ade"]["t=8"])
