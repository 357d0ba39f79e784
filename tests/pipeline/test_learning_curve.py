"""The learning curve of a sweep over dataset.split.n_train: per recipe and size, over
seeds."""

import csv

import pytest
import yaml

from tests.pipeline.test_aggregate import run_metrics, write_run
from topotorch.pipeline.aggregate import aggregate, load_runs, summarise
from topotorch.pipeline.learning_curve import (
    SIZE_KEY,
    curve_points,
    is_learning_curve,
    render_learning_curve,
)
from topotorch.resources import config_dir


def curve_sweep(tmp_path, improvements, size_key=SIZE_KEY):
    """improvements: {(recipe, n_train): [improvement of seed 0, seed 1, ...]}; each run
    overrides ``size_key``."""
    sweep = tmp_path / "sweep"
    k = 0
    for (recipe, n), imps in improvements.items():
        for seed, imp in enumerate(imps):
            ci = (imp - 0.05, imp + 0.05)
            m = run_metrics(1.0, imp={"naive": imp, "constant_velocity": 0.0},
                            ci={"naive": ci, "constant_velocity": (-0.1, 0.1)})
            write_run(sweep, str(k), ["experiment=curve", f"+recipe={recipe}",
                                      f"{size_key}={n}", f"seed={seed}"], m)
            k += 1
    return sweep


def test_points_per_recipe_and_size_with_seed_statistics(tmp_path):
    sweep = curve_sweep(tmp_path, {("paper", 30): [0.2, 0.4], ("paper", 300): [0.0, 0.02],
                                   ("library", 30): [-0.1, -0.3], ("library", 300): [0.1, 0.1]})
    runs = load_runs(sweep)
    assert is_learning_curve([r.combination for r in runs])
    points = curve_points(summarise(runs), "naive")
    ade = {(p.recipe, p.n_train): p for p in points if p.metric == "ade" and p.label == "48%"}
    assert set(ade) == {("+recipe=paper", 30), ("+recipe=paper", 300),
                        ("+recipe=library", 30), ("+recipe=library", 300)}
    p = ade[("+recipe=paper", 30)]
    assert p.comparison.mean == pytest.approx(0.3) and p.n_seeds == 2
    assert (p.comparison.better, p.comparison.worse, p.comparison.tie) == (2, 0, 0)
    q = ade[("+recipe=paper", 300)]
    assert (q.comparison.better, q.comparison.worse, q.comparison.tie) == (0, 0, 2)
    assert ade[("+recipe=library", 30)].comparison.worse == 2
    md = render_learning_curve(points)
    section = md.split("## +recipe=paper: ADE\n", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in section.splitlines() if r.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["30", "300"]  # sizes ascending
    assert "+30.0% ± 14.1% [+25, +35] (2/0/0)" in rows[0]


@pytest.mark.parametrize("experiment", ["gc_learning_curve", "pillars_learning_curve"])
def test_the_packaged_curves_sweep_the_size_key(experiment):
    data = yaml.safe_load((config_dir() / "experiment" / f"{experiment}.yaml").read_text())
    assert SIZE_KEY in data["hydra"]["sweeper"]["params"]


@pytest.mark.parametrize("size_key", [SIZE_KEY, "dataset.n_train"])  # and older sweeps
def test_aggregate_writes_the_curve_only_for_a_size_sweep(tmp_path, size_key):
    sweep = curve_sweep(tmp_path, {("paper", 30): [0.2], ("paper", 60): [0.1]}, size_key)
    aggregate(sweep)
    assert (sweep / "learning_curve.md").exists() and (sweep / "learning_curve.png").exists()
    md = (sweep / "learning_curve.md").read_text()
    # only the size differs: one recipe, named so, its overrides listed once
    assert "Fixed in every run: `experiment=curve +recipe=paper`." in md.split("\n## ", 1)[0]
    assert "## (all runs): ADE" in md and "## experiment=curve" not in md
    with open(sweep / "learning_curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["n_train"] for r in rows} == {"30", "60"}
    assert {r["metric"] for r in rows} == {"ade", "amd", "nll"}
    other = tmp_path / "other"
    write_run(other, "0", ["lowlevel.n_components=2", "seed=0"], run_metrics(1.0))
    write_run(other, "1", ["lowlevel.n_components=3", "seed=0"], run_metrics(1.0))
    aggregate(other)
    assert not (other / "learning_curve.md").exists()
    assert not is_learning_curve([f"{size_key}=30 x=1", "x=2"])  # one without a size


def test_the_oracle_bound_gets_its_own_row(tmp_path):
    sweep = tmp_path / "sweep"
    for seed, (ours, bound) in enumerate([(0.05, 0.20), (0.07, 0.30)]):
        m = run_metrics(1.0, imp={"naive": ours, "constant_velocity": 0.0},
                        ci={"naive": (ours - 0.1, ours + 0.1), "constant_velocity": (-0.1, 0.1)})
        # the oracle's record against the naive GMM, as metrics.json writes it
        m["oracle"] = {"bound": {"naive": {
            metric: {lb: {**rec, "improvement": bound, "ci": [bound - 0.05, bound + 0.05]}
                     for lb, rec in per.items()}
            for metric, per in m["paired"]["naive"].items()}}}
        m["methods"]["oracle"] = {metric: {lb: 0.8 for lb in per}
                                  for metric, per in m["methods"]["ours"].items()}
        write_run(sweep, str(seed), ["experiment=curve", f"{SIZE_KEY}=30",
                                     f"seed={seed}"], m)
        write_run(sweep, f"b{seed}", ["experiment=curve", f"{SIZE_KEY}=60",
                                      f"seed={seed}"], run_metrics(1.0))
    points = curve_points(summarise(load_runs(sweep)), "naive")
    p = next(p for p in points if p.metric == "ade" and p.n_train == 30)
    assert p.bound.mean == pytest.approx(0.25) and p.bound.better == 2
    assert p.comparison.mean == pytest.approx(0.06) and p.comparison.tie == 2
    assert next(p for p in points if p.n_train == 60).bound is None  # runs without one
    md = render_learning_curve(points)
    rows = [r for r in md.split("## (all runs): ADE\n", 1)[1].split("\n## ", 1)[0].splitlines()
            if r.startswith("| 30")]
    assert len(rows) == 2 and rows[1].startswith("| 30 oracle | 2 | 0.8 (oracle) |")
    assert "+25.0% ± 7.1% [+20, +30] (2/0/0)" in rows[1]


def test_the_summary_tables_lead_with_ours_and_the_oracle(tmp_path):
    sweep = curve_sweep(tmp_path, {("paper", 30): [0.2, 0.4], ("paper", 300): [0.0, 0.02]})
    md = render_learning_curve(curve_points(summarise(load_runs(sweep)), "naive"))
    summary = md.split("### Summary, (all runs): ADE\n", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in summary.splitlines() if r.startswith("| 30") or r.startswith("| 300")]
    assert rows[0].startswith("| 30 | 2 | +30.0% (2/0/0)")
    assert rows[1].startswith("| 300 | 2 | +1.0% (0/0/2)")
    assert md.index("### Summary") < md.index("## (all runs): ADE")
