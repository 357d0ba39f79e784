"""The line a run ends with: the verdict at half way against each baseline, and the folder."""

from __future__ import annotations

import logging

from topotorch.pipeline.verdict import announce, verdict_line


def _comparison(ours, base, improvement, ci, n=24):
    return {"n": n, "ours_median": ours, "baseline_median": base, "improvement": improvement,
            "ci": list(ci), "tie": ci[0] <= 0 <= ci[1]}


def _summary(**paired):
    # horizons at 24%, 48% and 76% of T=50: the one nearest half way is 48%
    horizons = {"24%": 12, "48%": 24, "76%": 38}
    return {
        "scored_on": "test", "n_steps": 50, "horizons": horizons,
        "methods": {"ours": {"ade": {"24%": 9.0, "48%": 1.23, "76%": 9.0}}},
        "paired": {b: {"ade": {"24%": _comparison(9, 9, 0.5, (-1, 1)), "48%": c,
                               "76%": _comparison(9, 9, 0.5, (-1, 1))}}
                   for b, c in paired.items()},
    }


def test_the_line_gives_each_baseline_in_plain_words_at_half_way():
    summary = _summary(naive=_comparison(1.23, 1.40, 0.12, (0.05, 0.18)),
                       constant_velocity=_comparison(1.23, 1.10, -0.118, (-0.3, 0.02)))
    line = verdict_line(summary, "/runs/a")
    assert line == ("ADE at 48% (test, 24 tracks): ours 1.23 m vs naive GMM 1.4 m, "
                    "+12% [CI +5.0, +18%], better; vs constant velocity 1.1 m, -12% "
                    "[CI -30, +2.0%], a tie; run folder /runs/a")
    assert "\n" not in line


def test_a_worse_result_is_called_worse_and_evaluate_says_where_it_wrote():
    summary = _summary(naive=_comparison(1.6, 1.4, -0.143, (-0.25, -0.04)))
    line = verdict_line(summary, "/runs/a/evaluations/x", where="written to")
    assert line.endswith("vs naive GMM 1.4 m, -14% [CI -25, -4.0%], worse; "
                         "written to /runs/a/evaluations/x")


def test_without_a_comparison_the_line_still_names_the_folder():
    assert verdict_line({}, "/runs/b") == "ADE: no baseline to compare with; run folder /runs/b"


def test_the_line_is_logged_and_printed_once(capsys, caplog):
    with caplog.at_level(logging.INFO, logger="topotorch"):
        announce("ADE at 50%: a line")
    assert "ADE at 50%: a line" in caplog.text
    assert capsys.readouterr().out == "ADE at 50%: a line\n"
    # where the log already reaches the terminal (Hydra's console handler), no second copy
    import sys

    console = logging.StreamHandler(sys.stdout)
    logging.getLogger("topotorch").addHandler(console)
    try:
        announce("ADE at 50%: once")
    finally:
        logging.getLogger("topotorch").removeHandler(console)
    assert capsys.readouterr().out.count("ADE at 50%: once") == 1
