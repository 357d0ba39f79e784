"""Run the online predictor over every track of a CSV and write per-step predictions.

    topotorch-predict --model <model file> --input <csv> --output <jsonl> \\
        [--plot <png>] [--top-k 3] [--dt <s>] [--plot-track <id>] [--scale 1.0]
    python -m topotorch.cli.predict model_path=<model file> input=<csv> output=<jsonl>

Each option may also be written ``name=value`` (``model_path``, ``input``, ``output``,
``plot``, ``plot_track``, ``top_k``, ``dt``, ``scale``), as in the train command.

``input`` has rows (time s, agent id, x, y) in any order, with or without a header
(see :func:`topotorch.data.csv.read_csv_tracks`); ``scale`` converts x, y to metres.
Each track is streamed through one :class:`~topotorch.online.OnlinePredictor`, reset
between tracks. ``output`` gets one JSON object per line and model step:
``track``, ``step`` (points observed), ``time`` (s, of that step), ``partial`` (the
reduced partial signature, letters separated by spaces), ``top_classes`` (the
``top_k`` most likely classes with P(h | p, Y)), ``top_component`` and
``top_component_class``, ``future_mean`` (the mean of the top component over the
steps not yet observed, [[x, y], ...] metres), ``outside_region`` and
``in_obstacle``.

A model trained with ``time_base: fixed_rate`` (or any model given ``dt``) is fed
the raw observations with their times and predicts causally. A model trained with
the normalized time base needs the whole track first: each track is resampled over
its whole duration and then replayed step by step (the paper's evaluation, not an
online prediction; the command says so on stderr).

``plot`` draws one track (``plot_track``, default the first): the scene, the track
and the top component's predicted future at a quarter, half and three quarters of
its steps, and P(h | p, Y) of its most likely classes over the steps.

A bad input file is one line on stderr with exit code 2 (a bad option: argparse's usage
and exit code 2).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from topotorch._atomic import atomic_write, same_file, same_output
from topotorch.cli._guard import guarded, number
from topotorch.errors import ConfigError, DataError, add_note
from topotorch.topology.words import format_word

# option -> (dest, help); ``dest=value`` is accepted too, as in the train and evaluate commands
OPTIONS = {
    "--model": ("model_path", "FILE", "the model file (a run's model.pt)"),
    "--input": ("input", "CSV", "the CSV of (time s, agent id, x, y) rows to predict"),
    "--output": ("output", "JSONL", "the JSON-lines file to write (never the input)"),
    "--plot": ("plot", "PNG", "a figure of one track's predictions"),
    "--plot-track": ("plot_track", "ID", "the id of the track to plot (default: the first)"),
    "--top-k": ("top_k", "K", "classes listed per step (default 3)"),
    "--dt": ("dt", "SECONDS", "seconds per model step (default: the model's own time base)"),
    "--scale": ("scale", "FACTOR", "factor converting x, y to metres (default 1.0)"),
}
_BY_DEST = {dest: flag for flag, (dest, _, _) in OPTIONS.items()}


def build_parser() -> argparse.ArgumentParser:
    doc = __doc__.strip()
    parser = argparse.ArgumentParser(
        prog="python -m topotorch.cli.predict", description=doc.splitlines()[0],
        epilog="\n".join(doc.splitlines()[2:]),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    types = {"top_k": number(int), "dt": number(float), "scale": number(float)}
    defaults = {"top_k": 3, "scale": 1.0}
    for flag, (dest, metavar, help_text) in OPTIONS.items():
        parser.add_argument(flag, dest=dest, help=help_text, type=types.get(dest, str),
                            default=defaults.get(dest), metavar=metavar,
                            required=dest in ("model_path", "input", "output"))
    return parser


def parse_args(argv: list[str]) -> dict:
    """The checked arguments as a dict; ``key=value`` items are read as ``--option value``."""
    translated = []
    for item in argv:
        key, sep, value = item.partition("=")
        if sep and not item.startswith("-") and key in _BY_DEST:
            translated += [_BY_DEST[key], value]
        else:
            translated.append(item)
    parser = build_parser()
    given = [a.partition("=")[0] for a in translated]
    given = [a for a in given if a in OPTIONS]
    for flag in set(given):
        if given.count(flag) > 1:  # argparse would keep the last one without a word
            parser.error(f"argument {flag} is given twice")
    return vars(parser.parse_args(translated))


def _record(track_id: str, pred, top_k: int) -> dict:
    comp = pred.top_component
    cls = int(pred.mixture.component_class[comp])
    return {
        "track": track_id,
        "step": pred.step,
        "time": None if pred.time is None else round(float(pred.time), 6),
        "partial": format_word(pred.partial),
        "top_classes": [
            {"class": format_word(w), "prob": round(p, 6)} for w, p in pred.top_classes(top_k)
        ],
        "top_component": comp,
        "top_component_class": format_word(pred.mixture.classes[cls]) if cls >= 0 else None,
        "future_mean": np.round(pred.future_mean(), 4).tolist(),
        "outside_region": pred.outside_region,
        "in_obstacle": pred.in_obstacle,
    }


def _stream(online, track, replay: bool, n_steps: int):
    """Yield the Prediction after each update that completed a model step."""
    from topotorch.data.resampling import resample_normalized

    online.reset()
    if replay:
        points = resample_normalized(track, n_steps)
        times = np.linspace(track.times[0], track.times[-1], n_steps)
        for p, t in zip(points, times, strict=True):
            pred = online.update(p)
            yield pred, float(t)
        return
    last = 0
    for p, t in zip(track.points, track.times, strict=True):
        pred = online.update(p, t=float(t))
        if pred.step > last:
            last = pred.step
            yield pred, pred.time


def refuse_writing_inputs(args: dict) -> None:
    """A ConfigError when ``output`` or ``plot`` is the input recording or the model file,
    or one is the other (the figure would replace the predictions)."""
    inputs = {"input": "the input recording", "model_path": "the model file"}
    for out_key, what in (("output", "the predictions"), ("plot", "the figure")):
        if not args.get(out_key):
            continue
        for in_key, name in inputs.items():
            how = same_file(args[out_key], args[in_key])
            if how is not None:
                raise ConfigError(f"{out_key}={args[out_key]} is {name} ({in_key}="
                                  f"{args[in_key]}; {how}): give {what} another file")
    how = args.get("plot") and same_output(args["plot"], args["output"])
    if how:
        raise ConfigError(f"plot={args['plot']} is the predictions' file (output="
                          f"{args['output']}; {how}): give the figure another file")


def run(args: dict) -> int:
    """Predict every track; returns the number of lines written. A Ctrl-C says which
    outputs were written and which are as they were (each is written whole or not)."""
    written: list[str] = []
    try:
        return _predict(args, written)
    except KeyboardInterrupt as err:
        left = [args[k] for k in ("output", "plot") if args[k] and args[k] not in written]
        add_note(err, "; ".join(
            ([f"wrote {', '.join(written)}"] if written else ["nothing written"])
            + ([f"{' and '.join(left)} kept as before"] if left else [])))
        raise


def _predict(args: dict, written: list[str]) -> int:
    import topotorch
    from topotorch.data.csv import read_csv_tracks
    from topotorch.errors import OffSceneWarning
    from topotorch.online import OnlinePredictor

    refuse_writing_inputs(args)
    if args["plot"]:  # an unknown figure format is refused before any work
        from topotorch import plots

        plots.figure_format(args["plot"], f"plot={args['plot']}")
    bundle = topotorch.load(args["model_path"])
    online = OnlinePredictor(bundle, dt=args["dt"])
    replay = online.dt is None
    if replay:
        print(
            f"note: {args['model_path']} uses the normalized time base (no dt): each track "
            "is resampled over its whole duration and replayed, which is not causal; give "
            "dt=<s> or train with dataset.time_base=fixed_rate for online prediction",
            file=sys.stderr,
        )
    tracks = read_csv_tracks(args["input"], scale=args["scale"])
    plot_id = args["plot_track"] or tracks[0].id
    if args["plot"] and plot_id not in {t.id for t in tracks}:
        raise DataError(f"plot_track={plot_id!r}: no such track in {args['input']}")
    out_path = Path(args["output"])
    n_lines, skipped, flagged, shown, truncated = 0, [], [], None, []
    # written beside, renamed at the end: a predict that fails leaves an old output as it was
    with atomic_write(out_path, "w") as out, warnings.catch_warnings():
        warnings.simplefilter("ignore", OffSceneWarning)  # flagged per line and summarised
        for track in tracks:
            if replay and len(track) < 2:
                skipped.append(track.id)
                continue
            preds = []
            if not replay:
                end = track.times[0] + online.dt * (online.n_steps_ - 1)
                beyond = int(np.sum(track.times > end + 1e-9 * max(1.0, abs(end))))
                if beyond:
                    truncated.append((track.id, beyond))
            for pred, t in _stream(online, track, replay, online.n_steps_):
                rec = _record(track.id, pred, args["top_k"])
                if replay:
                    rec["time"] = round(t, 6)
                out.write(json.dumps(rec, allow_nan=False) + "\n")
                n_lines += 1
                if track.id == plot_id:
                    preds.append(pred)
            last = online.last_prediction
            if last is not None and (last.outside_region or last.in_obstacle):
                flagged.append(track.id)
            if track.id == plot_id:
                shown = (track, preds)
    written.append(args["output"])
    if skipped:
        print(
            f"note: skipped {len(skipped)} track(s) with one point (cannot be resampled): "
            + ", ".join(skipped[:10]),
            file=sys.stderr,
        )
    if truncated:
        horizon = online.dt * (online.n_steps_ - 1)
        print(
            f"note: {len(truncated)} track(s) last longer than the model's T={online.n_steps_} "
            f"steps of dt={online.dt:g} s ({horizon:g} s): predictions stop at step T, so "
            f"{sum(n for _, n in truncated)} later rows were not predicted (first: "
            + ", ".join(f"{i} ({n} rows)" for i, n in truncated[:5])
            + "); split long tracks, or train a model of more steps",
            file=sys.stderr,
        )
    if flagged:
        print(
            f"note: {len(flagged)} track(s) left the region or entered an obstacle "
            "(see outside_region / in_obstacle): " + ", ".join(flagged[:10]),
            file=sys.stderr,
        )
    if args["plot"] and shown is not None:
        plots.plot_online_track(online.scene_, *shown, args["plot"], list(online.candidates_))
        written.append(args["plot"])
    print(f"wrote {n_lines} predictions for {len(tracks) - len(skipped)} tracks to {out_path}",
          file=sys.stderr)
    return n_lines


def main(argv: list[str] | None = None) -> int:
    """Predict every track of a CSV; 0 on success, 2 on a bad argument or input."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    guarded(run, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
