import numpy as np

from topotorch.data.toy import make_toy_dataset, make_toy_trajectories
from topotorch.topology import signatures


def test_toy_dataset_has_exactly_the_papers_three_classes():
    data = make_toy_trajectories(1000, seed=0)
    counts = data.class_counts()
    assert set(counts) == {(), (1,), (1, 2)}
    assert all(c >= 150 for c in counts.values()), counts
    assert data.trajectories.shape == (1000, 50, 2)
    assert signatures(data.trajectories, data.scene, on_collision="raise") == data.words


def test_toy_paths_run_from_left_edge_to_another_edge():
    data = make_toy_trajectories(50, seed=3)
    assert np.allclose(data.trajectories[:, 0, 0], 0.0)
    end = data.trajectories[:, -1]
    on_other_edge = np.isclose(end[:, 1], 10) | np.isclose(end[:, 0], 10) | np.isclose(end[:, 1], 0)
    assert on_other_edge.all()
    assert not data.scene.in_obstacle(data.trajectories).any()
    assert (data.trajectories >= 0).all() and (data.trajectories <= 10).all()


def test_same_seed_same_data_and_split():
    a, b = make_toy_dataset(200, seed=5), make_toy_dataset(200, seed=5)
    np.testing.assert_array_equal(a.train.trajectories, b.train.trajectories)
    assert a.test.ids == b.test.ids and a.val.ids == b.val.ids
    # 20% test, then 10% of the other 160 for validation
    assert a.sizes == {"train": 144, "val": 16, "test": 40}
    c = make_toy_dataset(200, seed=6)
    assert not np.array_equal(a.train.trajectories, c.train.trajectories)


def test_demo_writes_a_png(tmp_path, capsys):
    from topotorch.cli.toy import main

    out = tmp_path / "toy.png"
    main(["--n", "30", "--out", str(out)])
    assert out.stat().st_size > 1000
    assert "classes" in capsys.readouterr().out
