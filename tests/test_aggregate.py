"""The multirun report: seeds summarised per combination, ties counted, noise marked."""

import csv
import json

import numpy as np
import pytest
import yaml

from topotorch.cli.aggregate import main
from topotorch.errors import DataError
from topotorch.pipeline.outputs import RunStatus
from topotorch.pipeline.sweep import aggregate, load_runs, nearest_half_label, summarise

HORIZONS = {"24%": 12, "48%": 24, "76%": 38}  # n_steps = 50: "48%" is the nearest to half
BASELINES = ("naive", "constant_velocity")
METRICS = ("ade", "fde", "amd", "kld", "nll")


def run_metrics(ours, imp=None, ci=None, kld=None, horizons=HORIZONS, n_steps=50):
    """A metrics.json in the pipeline's shape.

    ``ours``: ours' median of every metric at every horizon (``kld`` overrides KLD);
    ``imp[b]``: the improvement over baseline b everywhere (its median follows from it);
    ``ci[b]``: that improvement's interval.
    """
    imp = imp or {b: 0.1 for b in BASELINES}
    ci = ci or {b: (imp[b] - 0.05, imp[b] + 0.05) for b in BASELINES}
    own = {m: {lb: (kld if m == "kld" and kld is not None else ours) for lb in horizons}
           for m in METRICS}
    methods = {"ours": own}
    paired, improvement = {}, {}
    for b in BASELINES:
        base = {m: {lb: v / (1 - imp[b]) for lb, v in own[m].items()} for m in METRICS}
        methods[b] = base
        paired[b] = {m: {lb: {"n": 200, "baseline_median": base[m][lb], "ours_median": v,
                              "improvement": imp[b], "ci": list(ci[b]),
                              "median_diff": base[m][lb] - v,
                              "median_diff_ci": [0.0, 1.0], "better_share": 0.6,
                              "tie": bool(ci[b][0] <= 0 <= ci[b][1])}
                         for lb, v in own[m].items()} for m in METRICS}
        improvement[b] = {m: {lb: imp[b] for lb in horizons} for m in METRICS}
    section = {"methods": methods, "paired": paired, "improvement": improvement,
               "signature": {"log_loss": dict.fromkeys(horizons, 0.5),
                             "top1_accuracy": dict.fromkeys(horizons, 0.7)}}
    return {"protocol": "paper", "scored_on": "test",
            "splits": {"train": 720, "val": 80, "test": 200}, "cv_folds": None,
            "n_steps": n_steps, "horizons": dict(horizons), "baselines": list(BASELINES),
            **section, "validation": section,
            "n_components": {"ours": 9, "naive": 9}, "n_classes": 3}


def write_run(sweep, name, overrides, metrics, completed=True):
    run = sweep / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
    (run / "metrics.json").write_text(json.dumps(metrics))
    status = RunStatus(run)
    status.finish() if completed else status.start()
    return run


def sweep_of(tmp_path, combos):
    """combos: {override: [metrics of seed 0, seed 1, ...]} -> a Hydra-like sweep folder."""
    sweep = tmp_path / "sweep"
    k = 0
    for override, seeds in combos.items():
        for seed, m in enumerate(seeds):
            write_run(sweep, str(k), [override, f"seed={seed}"], m)
            k += 1
    return sweep


def cell(cells, combo, metric="ade", label="48%"):
    (c,) = [c for c in cells if (c.combination, c.metric, c.label) == (combo, metric, label)]
    return c


def table_row(md, combo, metric="ADE"):
    section = md.split(f"## {metric}\n", 1)[1].split("\n## ", 1)[0]
    (row,) = [r for r in section.splitlines() if r.startswith(f"| {combo} |")]
    return [c.strip() for c in row.strip("|").split("|")]


def test_mean_and_sd_over_seeds_of_medians_and_improvements(tmp_path):
    seeds = [run_metrics(0.3, {"naive": 0.1, "constant_velocity": 0.5}),
             run_metrics(0.4, {"naive": 0.2, "constant_velocity": 0.5}),
             run_metrics(0.5, {"naive": 0.3, "constant_velocity": 0.5})]
    sweep = sweep_of(tmp_path, {"highlevel=vomp": seeds})
    rows = aggregate(sweep, figure=False)
    assert [r["seed"] for r in rows] == ["0", "1", "2"]
    c = cell(summarise(load_runs(sweep)), "highlevel=vomp")
    assert c.n_seeds == 3
    assert c.medians["ours"] == pytest.approx((0.4, 0.1))
    naive = c.comparisons["naive"]
    assert (naive.mean, naive.sd) == pytest.approx((0.2, 0.1))
    assert (naive.ci_low, naive.ci_high) == pytest.approx((0.15, 0.25))
    cv = c.comparisons["constant_velocity"]
    assert (cv.mean, cv.sd) == pytest.approx((0.5, 0.0))
    md = (sweep / "results.md").read_text()
    cells = table_row(md, "highlevel=vomp")
    assert cells[:4] == ["highlevel=vomp", "48%", "3", "0.4 ± 0.1"]
    assert "+20.0% ± 10.0%" in cells and "+50.0% ± 0.0%" in cells
    # the naive medians are ours / (1 - improvement): 0.333, 0.5, 0.714
    want = np.array([0.3 / 0.9, 0.4 / 0.8, 0.5 / 0.7])
    assert cells[4] == f"{want.mean():.3g} ± {want.std(ddof=1):.3g}"


def test_one_seed_has_no_sd(tmp_path):
    sweep = sweep_of(tmp_path, {"highlevel=ngram": [run_metrics(0.25)]})
    aggregate(sweep, figure=False)
    cells = table_row((sweep / "results.md").read_text(), "highlevel=ngram")
    assert cells[3] == "0.25" and "±" not in " ".join(cells)


def test_within_noise_is_marked_against_the_next_ranked_combination(tmp_path):
    def seeds(mean, sd):  # three seeds with this mean and sample sd of the naive improvement
        return [run_metrics(0.3, {"naive": mean + d * sd, "constant_velocity": 0.1})
                for d in (-1.0, 0.0, 1.0)]

    sweep = sweep_of(tmp_path, {
        "lowlevel=a": seeds(0.20, 0.10),  # 0.05 above b, noise hypot(0.1, 0.05) = 0.11: marked
        "lowlevel=b": seeds(0.15, 0.05),  # 0.45 above c, noise 0.05: not marked
        "lowlevel=c": seeds(-0.30, 0.01),  # last in the ranking: nothing to compare with
    })
    aggregate(sweep, figure=False)
    cells = summarise(load_runs(sweep))
    marks = {k: cell(cells, f"lowlevel={k}").comparisons["naive"].within_noise for k in "abc"}
    assert marks == {"a": True, "b": False, "c": False}
    md = (sweep / "results.md").read_text()
    assert "≈" in md.split("## ADE", 1)[0]  # the legend line comes before the tables
    ade = md.split("## ADE\n", 1)[1].split("\n## ", 1)[0]
    order = [r.split("|")[1].strip() for r in ade.splitlines() if r.startswith("| lowlevel=")]
    assert order == ["lowlevel=a", "lowlevel=b", "lowlevel=c"]  # ranked by the mean
    vs_naive = 6  # combination, horizon, seeds, ours, naive, cv, vs naive
    assert table_row(md, "lowlevel=a")[vs_naive] == "+20.0% ± 10.0% ≈"
    assert table_row(md, "lowlevel=b")[vs_naive] == "+15.0% ± 5.0%"
    # equal improvements over constant velocity are within noise of each other
    cv = cell(cells, "lowlevel=a").comparisons["constant_velocity"]
    assert cv.within_noise and table_row(md, "lowlevel=a")[-2].endswith("≈")


def test_within_noise_with_one_seed_uses_the_intervals(tmp_path):
    def one(imp, ci):
        return [run_metrics(0.3, {"naive": imp, "constant_velocity": 0.1},
                            {"naive": ci, "constant_velocity": (0.0, 0.2)})]

    sweep = sweep_of(tmp_path, {
        "x=1": one(0.30, (0.20, 0.40)),  # overlaps x=2's interval: within noise
        "x=2": one(0.25, (0.15, 0.35)),  # clear of x=3's interval: a real difference
        "x=3": one(0.00, (-0.10, 0.10)),
    })
    cells = summarise(load_runs(sweep))
    marks = [cell(cells, f"x={k}").comparisons["naive"].within_noise for k in (1, 2, 3)]
    assert marks == [True, False, False]


def test_tie_counts_follow_each_seeds_interval(tmp_path):
    cis = [(0.1, 0.3), (-0.05, 0.2), (-0.3, -0.1), (0.01, 0.02)]
    seeds = [run_metrics(0.3, {"naive": (lo + hi) / 2, "constant_velocity": 0.1},
                         {"naive": (lo, hi), "constant_velocity": (-0.1, 0.3)})
             for lo, hi in cis]
    sweep = sweep_of(tmp_path, {"highlevel=vomp": seeds})
    aggregate(sweep, figure=False)
    comp = cell(summarise(load_runs(sweep)), "highlevel=vomp").comparisons
    assert (comp["naive"].better, comp["naive"].worse, comp["naive"].tie) == (2, 1, 1)
    assert (comp["constant_velocity"].better, comp["constant_velocity"].tie) == (0, 4)
    cells = table_row((sweep / "results.md").read_text(), "highlevel=vomp")
    assert cells[-3] == "2/1/1" and cells[-1] == "0/0/4"
    with open(sweep / "results.csv") as fh:
        row = next(r for r in csv.DictReader(fh) if (r["metric"], r["horizon"]) == ("ade", "48%"))
    assert (row["naive_ci_better"], row["naive_ci_worse"], row["naive_ci_tie"]) == ("2", "1", "1")


def test_tiny_kld_values_keep_significant_digits(tmp_path):
    seeds = [run_metrics(0.3, kld=3.42e-4), run_metrics(0.3, kld=3.42e-4)]
    sweep = sweep_of(tmp_path, {"highlevel=vomp": seeds,
                                "highlevel=ngram": [run_metrics(0.3, kld=5.57e-07)]})
    aggregate(sweep, figure=False)
    md = (sweep / "results.md").read_text()
    assert table_row(md, "highlevel=vomp", "KLD")[3] == "0.000342 ± 0"
    assert table_row(md, "highlevel=ngram", "KLD")[3] == "5.57e-07"
    assert "0.000 " not in md and "0.000 |" not in md


def test_nearest_half_label_is_chosen_by_observed_steps():
    assert nearest_half_label(HORIZONS, 50) == "48%"
    assert nearest_half_label({"25%": 25, "50%": 50, "75%": 75}, 100) == "50%"
    assert nearest_half_label({"t=8": 8, "t=12": 12, "t=16": 16}, 20) == "t=8"  # 0.4, 0.6: tie
    # labels are names only: the steps decide, not the text
    assert nearest_half_label({"50%": 10, "later": 26}, 50) == "later"


def test_table_uses_the_nearest_label_or_the_one_asked_for(tmp_path):
    sweep = sweep_of(tmp_path, {"highlevel=vomp": [run_metrics(0.3)]})
    aggregate(sweep, figure=False)
    assert table_row((sweep / "results.md").read_text(), "highlevel=vomp")[1] == "48%"
    aggregate(sweep, at="76%", figure=False)
    assert table_row((sweep / "results.md").read_text(), "highlevel=vomp")[1] == "76%"
    with pytest.raises(DataError, match="50%"):
        aggregate(sweep, at="50%", figure=False)


def test_csv_has_a_row_per_combination_metric_and_horizon(tmp_path):
    sweep = sweep_of(tmp_path, {"highlevel=vomp": [run_metrics(0.3), run_metrics(0.4)],
                                "highlevel=ngram": [run_metrics(0.5)]})
    rows = aggregate(sweep, figure=False)
    assert len(rows) == 3 and not (sweep / "results.png").exists()
    with open(sweep / "results.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 2 * len(METRICS) * len(HORIZONS)
    row = next(r for r in table if (r["combination"], r["metric"], r["horizon"])
               == ("highlevel=vomp", "amd", "24%"))
    assert float(row["ours_mean"]) == pytest.approx(0.35)
    assert float(row["t"]) == 12 and row["in_table"] == "False"
    with open(sweep / "runs.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 3
    assert not list(sweep.glob("**/.*.tmp"))


def test_grouping_ignores_seed_and_hydra_overrides_and_unfinished_runs(tmp_path):
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["highlevel=vomp", "seed=0", "hydra.verbose=true"], run_metrics(0.3))
    write_run(sweep, "1", ["seed=1", "highlevel=vomp"], run_metrics(0.5))
    write_run(sweep, "2", ["highlevel=vomp", "seed=2"], run_metrics(9.0), completed=False)
    aggregate(sweep, figure=False)
    cells = table_row((sweep / "results.md").read_text(), "highlevel=vomp")
    assert cells[2] == "2" and cells[3].startswith("0.4 ± ")


def test_figure_is_written(tmp_path):
    sweep = sweep_of(tmp_path, {"highlevel=vomp": [run_metrics(0.3), run_metrics(0.4)],
                                "highlevel=ngram": [run_metrics(0.5)]})
    aggregate(sweep)
    assert (sweep / "results.png").stat().st_size > 5_000


def test_no_finished_run_is_a_data_error_and_a_one_line_cli_error(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["seed=0"], run_metrics(0.3), completed=False)
    with pytest.raises(DataError, match="no finished runs"):
        aggregate(sweep, figure=False)
    with pytest.raises(SystemExit) as exit_:
        main([str(sweep), "--no-figure"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no finished runs") and err.count("\n") == 1


def test_old_metrics_shape_is_named(tmp_path):
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["seed=0"], {"methods": {"ours": {}}})
    with pytest.raises(DataError, match="metrics.json lacks"):
        aggregate(sweep, figure=False)


def test_cli_prints_the_table(tmp_path, capsys):
    sweep = sweep_of(tmp_path, {"highlevel=vomp": [run_metrics(0.3)]})
    main([str(sweep), "--no-figure", "--at", "24%"])
    out = capsys.readouterr().out
    assert "| highlevel=vomp | 24% |" in out and out.rstrip().endswith("1 runs")
