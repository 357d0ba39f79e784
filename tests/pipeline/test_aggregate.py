"""The multirun report: seeds summarised per combination, ties counted, noise marked."""

import csv
import json

import numpy as np
import pytest
import yaml

from topotorch.cli.aggregate import main
from topotorch.errors import DataError
from topotorch.pipeline.aggregate import (
    aggregate,
    baseline_groups,
    combination_labels,
    load_runs,
    nearest_half_label,
    read_run,
    run_folders,
    summarise,
)
from topotorch.pipeline.outputs import RunStatus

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


def write_run(sweep, name, overrides, metrics, completed=True, config=None):
    run = sweep / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
    if config is not None:
        (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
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


ALL = "(all runs)"  # the label of a sweep whose runs differ in the seed only
# table columns: combination, horizon, n seeds, ours, naive, constant_velocity, then per
# baseline: vs, 95% CI, +/-/=
VS_NAIVE, CI_NAIVE, TIES_NAIVE, VS_CV, CI_CV, TIES_CV = range(6, 12)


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
    c = cell(summarise(load_runs(sweep)), ALL)
    assert c.n_seeds == 3
    assert c.medians["ours"] == pytest.approx((0.4, 0.1))
    naive = c.comparisons["naive"]
    assert (naive.mean, naive.sd) == pytest.approx((0.2, 0.1))
    assert (naive.ci_low, naive.ci_high) == pytest.approx((0.15, 0.25))
    cv = c.comparisons["constant_velocity"]
    assert (cv.mean, cv.sd) == pytest.approx((0.5, 0.0))
    md = (sweep / "results.md").read_text()
    cells = table_row(md, ALL)
    assert cells[:4] == [ALL, "48%", "3", "0.4 ± 0.1"]
    assert cells[VS_NAIVE] == "+20.0% ± 10.0%" and cells[VS_CV] == "+50.0% ± 0.0%"
    # the mean over seeds of the CI bounds, 0.2 -+ 0.05
    assert cells[CI_NAIVE] == "[+15.0%, +25.0%]" and cells[CI_CV] == "[+45.0%, +55.0%]"
    # the naive medians are ours / (1 - improvement): 0.333, 0.5, 0.714
    want = np.array([0.3 / 0.9, 0.4 / 0.8, 0.5 / 0.7])
    assert cells[4] == f"{want.mean():.3g} ± {want.std(ddof=1):.3g}"


def test_one_seed_has_no_sd(tmp_path):
    sweep = sweep_of(tmp_path, {"highlevel=ngram": [run_metrics(0.25)]})
    aggregate(sweep, figure=False)
    cells = table_row((sweep / "results.md").read_text(), ALL)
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
    assert table_row(md, "lowlevel=a")[VS_NAIVE] == "+20.0% ± 10.0% ≈"
    assert table_row(md, "lowlevel=b")[VS_NAIVE] == "+15.0% ± 5.0%"
    # equal improvements over constant velocity are within noise of each other
    cv = cell(cells, "lowlevel=a").comparisons["constant_velocity"]
    assert cv.within_noise and table_row(md, "lowlevel=a")[VS_CV].endswith("≈")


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
    comp = cell(summarise(load_runs(sweep)), ALL).comparisons
    assert (comp["naive"].better, comp["naive"].worse, comp["naive"].tie) == (2, 1, 1)
    assert (comp["constant_velocity"].better, comp["constant_velocity"].tie) == (0, 4)
    cells = table_row((sweep / "results.md").read_text(), ALL)
    assert cells[TIES_NAIVE] == "2/1/1" and cells[TIES_CV] == "0/0/4"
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
    assert table_row((sweep / "results.md").read_text(), ALL)[1] == "48%"
    aggregate(sweep, at="76%", figure=False)
    assert table_row((sweep / "results.md").read_text(), ALL)[1] == "76%"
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
    cells = table_row((sweep / "results.md").read_text(), ALL)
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
    assert f"| {ALL} | 24% |" in out and out.rstrip().endswith("1 runs")


# ---------------------------------------------------------------------- labels
def test_labels_keep_only_the_overrides_that_differ_between_runs():
    labels, fixed = combination_labels([
        ["x=1", "a=1", "seed=0"],
        ["+a=1", "x=2", "seed=1", "hydra.verbose=true"],  # +a=1 sets the same key alike
        ["a=1", "seed=2"],  # sets none of the keys that differ
    ])
    assert labels == ["x=1", "x=2", "(defaults)"] and fixed == ["a=1"]
    assert combination_labels([["a=1", "seed=0"], ["a=1", "seed=1"]]) == ([ALL, ALL], ["a=1"])
    assert combination_labels([["b=1", "a=1"], ["a=2", "b=2"]])[0] == ["a=1 b=1", "a=2 b=2"]
    assert combination_labels([["b=1", "a=1"], ["a=1", "b=2"]])[0] == ["b=1", "b=2"]


def test_rows_are_labelled_by_the_swept_keys_and_the_fixed_ones_listed_once(tmp_path):
    sweep = tmp_path / "sweep"
    k = 0
    for high in ("vomp", "ngram"):
        for low in ("gmm", "mdn"):
            for seed in (0, 1):
                write_run(sweep, str(k), [f"highlevel={high}", "evaluation.figures=False",
                                          f"lowlevel={low}", "save_model=False",
                                          f"seed={seed}", "hydra.job.chdir=true"],
                          run_metrics(0.3))
                k += 1
    want = {f"highlevel={h} lowlevel={lo}" for h in ("vomp", "ngram") for lo in ("gmm", "mdn")}
    rows = aggregate(sweep, figure=False)
    assert {r["combination"] for r in rows} == want
    with open(sweep / "results.csv") as fh:
        assert {r["combination"] for r in csv.DictReader(fh)} == want
    md = (sweep / "results.md").read_text()
    head, tables = md.split("\n## ", 1)
    assert "fixed in every run: `evaluation.figures=False save_model=False`." in head
    assert "save_model" not in tables and "figures" not in tables
    assert table_row(md, "highlevel=ngram lowlevel=mdn")[2] == "2"


def test_a_sweep_over_seeds_only_is_labelled_all_runs(tmp_path):
    sweep = sweep_of(tmp_path, {"save_model=False": [run_metrics(0.3), run_metrics(0.4)]})
    aggregate(sweep, figure=False)
    md = (sweep / "results.md").read_text()
    assert "fixed in every run: `save_model=False`." in md.split("\n## ", 1)[0]
    assert table_row(md, ALL)[:3] == [ALL, "48%", "2"]


# ---------------------------------------------------------------------- seeds and CIs
def test_n_seeds_and_the_paired_ci_are_in_both_files(tmp_path):
    sweep = sweep_of(tmp_path, {
        "x=1": [run_metrics(0.3, {"naive": imp, "constant_velocity": 0.2})
                for imp in (0.1, 0.2, 0.3)],
        "x=2": [run_metrics(0.3)],
    })
    aggregate(sweep, figure=False)
    md = (sweep / "results.md").read_text()
    ade = md.split("## ADE\n", 1)[1]
    header = [c.strip() for c in ade.strip().splitlines()[0].strip("|").split("|")]
    assert header[2] == "n seeds"
    assert header[CI_NAIVE] == "95% CI vs naive" and header[CI_CV] == "95% CI vs constant_velocity"
    assert table_row(md, "x=1")[2] == "3" and table_row(md, "x=2")[2] == "1"
    assert table_row(md, "x=1")[CI_NAIVE] == "[+15.0%, +25.0%]"
    assert table_row(md, "x=2")[CI_NAIVE] == "[+5.0%, +15.0%]"
    with open(sweep / "results.csv") as fh:
        rows = {r["combination"]: r for r in csv.DictReader(fh)
                if (r["metric"], r["horizon"]) == ("ade", "48%")}
    assert rows["x=1"]["n_seeds"] == "3" and rows["x=2"]["n_seeds"] == "1"
    assert float(rows["x=1"]["improvement_naive_ci_low"]) == pytest.approx(0.15)
    assert float(rows["x=1"]["improvement_naive_ci_high"]) == pytest.approx(0.25)


# ---------------------------------------------------------------------- baseline lines
def run_config(seed, lowlevel="topotorch.lowlevel.gmm.ClassGMM", covariance="full",
               naive_covariance="full"):
    """A .hydra/config.yaml as Hydra writes it: interpolations left unresolved."""
    return {
        "lowlevel": {"_target_": lowlevel, "n_components": 3, "covariance": covariance,
                     "obs_noise": "${obs_noise}", "random_state": "${seed}"},
        "baseline": {
            "naive": {"_target_": "topotorch.lowlevel.gmm.NaiveGMM", "n_components": 3,
                      "covariance": naive_covariance, "obs_noise": "${obs_noise}",
                      "random_state": "${seed}"},
            "constant_velocity": {"_target_":
                                  "topotorch.lowlevel.constant_velocity.ConstantVelocity",
                                  "obs_noise": "${obs_noise}", "random_state": "${seed}"},
        },
        "seed": seed, "obs_noise": 0.1, "name": "${hydra:runtime.choices.highlevel}",
    }


def baseline_table(md):
    section = md.split("## Baselines\n", 1)[1]
    rows = [r for r in section.splitlines() if r.startswith("| ")][1:]
    return {r.strip("|").split("|")[0].strip(): [c.strip() for c in r.strip("|").split("|")]
            for r in rows}


def test_one_baseline_line_per_distinct_component_count(tmp_path):
    sweep = tmp_path / "sweep"
    k = 0
    for low, n_components, ours in (("gmm", 9, 0.3), ("big", 18, 0.6)):
        for high in ("vomp", "ngram"):
            for seed in (0, 1):
                m = run_metrics(ours + 0.09 * seed)  # naive: ours / 0.9
                m["n_components"] = {"ours": n_components, "naive": n_components,
                                     "constant_velocity": 1}
                write_run(sweep, str(k), [f"highlevel={high}", f"lowlevel={low}",
                                          f"seed={seed}"], m, config=run_config(seed))
                k += 1
    runs = load_runs(sweep)
    groups = baseline_groups(runs)
    assert [g.baseline for g in groups].count("naive") == 2
    assert [g.baseline for g in groups].count("constant_velocity") == 1
    aggregate(sweep, figure=False)
    table = baseline_table((sweep / "results.md").read_text())
    small = "naive GMM (n_components 9; runs: lowlevel=gmm)"
    large = "naive GMM (n_components 18; runs: lowlevel=big)"
    assert set(table) == {small, large, "constant velocity (runs: all)"}
    for label, ours in ((small, 0.3), (large, 0.6)):
        want = np.array([ours, ours + 0.09]) / 0.9  # per seed: the two high levels alike
        # baseline, runs, n seeds, horizon, ADE
        assert table[label][1:5] == ["4", "2", "48%",
                                     f"{want.mean():.3g} ± {want.std(ddof=1):.3g}"]
    with open(sweep / "results.csv") as fh:
        rows = {r["combination"]: r for r in csv.DictReader(fh)
                if (r["metric"], r["horizon"]) == ("ade", "48%")}
    assert rows["highlevel=vomp lowlevel=big"]["naive_config"] == large
    assert rows["highlevel=ngram lowlevel=gmm"]["naive_config"] == small


def test_baseline_groups_follow_what_the_naive_gmm_copies_and_what_it_is_scored_on(tmp_path):
    sweep = tmp_path / "sweep"
    # beside a per-class GMM the naive GMM copies the low level's covariance: its own
    # node's covariance is not used, so a change there makes no new baseline
    cases = [(["lowlevel.covariance=full"], run_config(0)),
             (["lowlevel.covariance=diag"], run_config(0, covariance="diag")),
             (["lowlevel.covariance=full", "baseline.naive.covariance=tied"],
              run_config(0, naive_covariance="tied"))]
    for k, (overrides, config) in enumerate(cases):
        write_run(sweep, str(k), [*overrides, "seed=0"], run_metrics(0.3), config=config)
    naive = [g for g in baseline_groups(load_runs(sweep)) if g.baseline == "naive"]
    assert sorted(len(g.runs) for g in naive) == [1, 2]
    (diag,) = [g for g in naive if len(g.runs) == 1]
    assert diag.label == ("naive GMM (n_components 9; covariance diag; "
                          "runs: lowlevel.covariance=diag)")
    # the same baseline scored under two protocols is two lines
    other = tmp_path / "other"
    for k, protocol in enumerate(("paper", "future")):
        write_run(other, str(k), [f"evaluation.protocol={protocol}", "seed=0"],
                  run_metrics(0.3), config=run_config(0))
    labels = sorted(g.label for g in baseline_groups(load_runs(other)) if g.baseline == "naive")
    assert labels == ["naive GMM (n_components 9; runs: evaluation.protocol=future)",
                      "naive GMM (n_components 9; runs: evaluation.protocol=paper)"]


def test_runs_from_before_a_component_moved_aggregate_with_the_runs_after(tmp_path):
    """A folder's run whose config names ConstantVelocity where it lived before its move
    (topotorch.lowlevel.baselines) is the same baseline as a run naming it where it is."""
    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        config = run_config(seed)
        if seed == 0:
            config["baseline"]["constant_velocity"]["_target_"] = (
                "topotorch.lowlevel.baselines.ConstantVelocity")
        write_run(sweep, str(seed), [f"seed={seed}"], run_metrics(0.3), config=config)
    aggregate(sweep, figure=False)
    table = baseline_table((sweep / "results.md").read_text())
    assert table["constant velocity (runs: all)"][1:3] == ["2", "2"]
    # a target that is not one of topotorch's components, moved or not, is still refused
    bad = tmp_path / "bad"
    config = run_config(0)
    config["baseline"]["constant_velocity"]["_target_"] = "topotorch.lowlevel.old.Thing"
    write_run(bad, "0", ["seed=0"], run_metrics(0.3), config=config)
    with pytest.raises(DataError, match="'topotorch.lowlevel.old.Thing' is not one of"):
        aggregate(bad, figure=False)


# ---------------------------------------------------------------------- progress bars
def test_progress_bars_name_the_method(monkeypatch):
    import tqdm.auto

    from topotorch.data.toy import make_toy_dataset
    from topotorch.evaluation.driver import evaluate, progress_description
    from topotorch.highlevel.vomp import VOMP
    from topotorch.lowlevel.constant_velocity import ConstantVelocity
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
    from topotorch.predictor import NaivePredictor, TopologyInformedPredictor

    assert progress_description("ours") == "ours: horizon metrics"
    assert progress_description("naive") == "naive GMM: horizon metrics"
    assert progress_description("constant_velocity") == "constant velocity: horizon metrics"
    descs = []

    def recording_tqdm(iterable, desc=None, **kwargs):
        descs.append(desc)
        return iterable

    monkeypatch.setattr(tqdm.auto, "tqdm", recording_tqdm)
    data = make_toy_dataset(120, seed=0, n_steps=20)
    expert = ClassGMM(allocation="fixed", covariance="full", basis="none", n_components=2)
    model = TopologyInformedPredictor(VOMP(), expert).fit(data.train)
    baselines = {"naive": NaivePredictor(NaiveGMM.matching(model.lowlevel)).fit(data.train),
                 "constant_velocity": NaivePredictor(ConstantVelocity()).fit(data.train)}
    evaluate(model, baselines, data.test, [5, 10], progress=True, n_samples=0)
    assert descs == ["ours: horizon metrics", "ours with the true class: horizon metrics",
                     "naive GMM: horizon metrics", "constant velocity: horizon metrics"]


def test_a_component_count_that_changes_with_the_seed_is_named_by_its_seeds(tmp_path):
    # the per-class GMM's size is chosen on validation, so the naive GMM's can differ by seed
    sweep = tmp_path / "sweep"
    k = 0
    for high in ("vomp", "ngram"):
        for seed, n_components in ((0, 9), (1, 7), (2, 9)):
            m = run_metrics(0.3)
            m["n_components"] = {"ours": n_components, "naive": n_components}
            write_run(sweep, str(k), [f"highlevel={high}", f"seed={seed}"], m,
                      config=run_config(seed))
            k += 1
    labels = sorted(g.label for g in baseline_groups(load_runs(sweep)) if g.baseline == "naive")
    assert labels == ["naive GMM (n_components 7; runs: seed 1)",
                      "naive GMM (n_components 9; runs: seed 0, 2)"]


def test_a_table_never_mixes_the_splits_runs_were_scored_on(tmp_path):
    sweep = tmp_path / "search"
    for i in range(3):  # a search's trials, scored on validation only
        write_run(sweep, str(i), [f"lowlevel.n_components={i + 1}"],
                  {**run_metrics(0.3 + i / 10), "scored_on": "validation"})
    write_run(sweep, "best", ["lowlevel.n_components=1"],  # its best, rerun on test
              {**run_metrics(0.9), "scored_on": "test"})
    runs = load_runs(sweep)
    assert sorted(r.name for r in runs) == ["0", "1", "2"]
    assert "scored on validation" in (aggregate(sweep, figure=False) and
                                      (sweep / "results.md").read_text())


def test_one_reader_of_run_folders_for_a_run_and_a_sweep(tmp_path):
    """A run folder given itself reads as the one run; a sweep's are read in folder order,
    its unfinished runs and the evaluations written into a run's folder left out."""
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["highlevel=vomp", "seed=3"], run_metrics(0.3))
    write_run(sweep, "1", ["highlevel=ngram"], run_metrics(0.4), completed=False)
    only = write_run(sweep, "2", ["+lowlevel.kappa=2"], run_metrics(0.5),
                     config={"seed": 7, "baseline": {}})
    evaluation = sweep / "0" / "evaluations" / "t"
    evaluation.mkdir(parents=True)
    (evaluation / "metrics.json").write_text(json.dumps(run_metrics(0.9)))
    RunStatus(evaluation).finish()
    assert [p.name for p in run_folders(sweep)] == ["0", "2"]
    assert run_folders(only) == [only]
    run = read_run(only)
    assert (run.name, run.seed, run.overrides, run.folder) == ("2", "7", ["+lowlevel.kappa=2"],
                                                               only)
    assert run.metrics["methods"]["ours"]["ade"]["48%"] == 0.5
    assert read_run(sweep / "0").seed == "3"
    with pytest.raises(DataError, match="metrics_by_horizon.csv"):
        run.by_horizon()
    (only / "metrics_by_horizon.csv").write_text("method,t,ade_median\nours,12,0.5\n")
    assert run.by_horizon() == [{"method": "ours", "t": "12", "ade_median": "0.5"}]


def test_a_selected_key_is_followed_where_the_file_has_it_else_its_default(tmp_path):
    # the agent-centric experts read their anchor as ${oc.select:dataset.obs_len,8}
    with_key, without = run_config(0), run_config(1)
    for config in (with_key, without):
        config["baseline"]["naive"] = {
            "_target_": "topotorch.lowlevel.agent_centric.AgentCentric",
            "anchor": "${oc.select:dataset.obs_len,8}", "frame": "auto",
            "expert": config["baseline"]["naive"]}
    with_key["dataset"] = {"obs_len": 6}
    sweep = tmp_path / "sweep"
    write_run(sweep, "0", ["seed=0"], run_metrics(0.3), config=with_key)
    write_run(sweep, "1", ["seed=1"], run_metrics(0.3), config=without)
    runs = {r.seed: r for r in load_runs(sweep)}
    assert runs["0"].baseline_settings["naive"]["anchor"] == 6
    assert runs["1"].baseline_settings["naive"]["anchor"] == 8
