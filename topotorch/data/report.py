"""What a dataset holds, before any training: the filter funnel, the classes and their
split, track lengths and durations, the rays' crossings and the warnings worth reading.

:func:`describe_dataset` builds the report (a JSON-ready dict) from a
:class:`~topotorch.data.trajectories.DatasetSplits`; :func:`format_report` renders it
as text. ``python -m topotorch.cli.describe`` (same config as ``train.py``) prints both and
draws the scene with the tracks coloured by class.
"""

from __future__ import annotations

import numpy as np

from topotorch.data._steps import relax_hint
from topotorch.data.trajectories import DatasetSplits
from topotorch.topology.signature import signatures
from topotorch.topology.words import Word, format_word

__all__ = [
    "constant_velocity_errors",
    "describe_dataset",
    "error_summary",
    "format_report",
]


def _label(word: Word) -> str:
    return f"({format_word(word).replace(' ', ', ')})"


def _quantiles(values) -> dict | None:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if not v.size:
        return None
    q = np.quantile(v, [0.0, 0.25, 0.5, 0.75, 1.0])
    return {k: round(float(x), 3) for k, x in zip(("min", "q25", "median", "q75", "max"), q,
                                                  strict=True)}


def constant_velocity_errors(X, t_obs: int, valid=None) -> tuple[np.ndarray, np.ndarray]:
    """Per-track ADE and FDE (m) of constant velocity over the unobserved steps.

    The prediction is the last observed displacement repeated: step h after the
    ``t_obs`` observed points is ``x[t_obs-1] + h (x[t_obs-1] - x[t_obs-2])``, the
    mean of :class:`topotorch.lowlevel.constant_velocity.ConstantVelocity` (with ``t_obs = 1``
    the velocity is zero). ADE is the mean error over the real unobserved steps,
    FDE the error at the last of them; a track with none (or whose last two observed
    steps are not real) is NaN.

    Parameters
    ----------
    X : array of shape (N, T, 2)
        Trajectories in metres.
    t_obs : int
        Observed points, 1 <= t_obs < T.
    valid : bool array of shape (N, T), optional
        Real steps (None: all).

    Returns
    -------
    ade, fde : ndarray of shape (N,)
    """
    X = np.asarray(X, dtype=np.float64)
    n, t_all = X.shape[0], X.shape[1]
    t = int(t_obs)
    if not 1 <= t < t_all:
        raise ValueError(f"t_obs must be in [1, T - 1 = {t_all - 1}], got {t_obs}")
    mask = np.ones((n, t_all), bool) if valid is None else np.asarray(valid, dtype=bool)
    last = X[:, t - 1]
    v = last - X[:, t - 2] if t >= 2 else np.zeros_like(last)
    h = np.arange(1, t_all - t + 1, dtype=np.float64)
    pred = last[:, None] + h[None, :, None] * v[:, None]
    err = np.linalg.norm(X[:, t:] - pred, axis=-1)  # (N, T - t)
    future = mask[:, t:] & mask[:, [t - 1]] & (mask[:, [t - 2]] if t >= 2 else True)
    count = future.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ade = np.where(count > 0, np.where(future, err, 0.0).sum(axis=1) / count, np.nan)
    last_step = err.shape[1] - 1 - np.argmax(future[:, ::-1], axis=1)
    fde = np.where(count > 0, err[np.arange(n), last_step], np.nan)
    return ade, fde


def error_summary(ade, fde) -> dict:
    """``{"n", "ade_mean", "ade_median", "fde_mean", "fde_median"}`` over the finite
    values (metres, rounded to the millimetre); None where there are none."""
    ade, fde = np.asarray(ade, dtype=np.float64), np.asarray(fde, dtype=np.float64)
    ok = np.isfinite(ade) & np.isfinite(fde)
    out: dict = {"n": int(ok.sum())}
    for name, v in (("ade", ade[ok]), ("fde", fde[ok])):
        out[f"{name}_mean"] = round(float(v.mean()), 4) if v.size else None
        out[f"{name}_median"] = round(float(np.median(v)), 4) if v.size else None
    return out


def _protocol(data: DatasetSplits, pooled, t_obs: int | None) -> dict:
    """What the configured protocol scores, and how hard it is: the tracks (or windows)
    per split and constant velocity's errors over all of them at ``t_obs`` observed
    points (the dataset's own ``info["t_obs"]`` by default, else half of T)."""
    info = data.info
    n_steps = pooled.n_steps
    windows = "windows" in info and "files" in info
    if t_obs is None:
        t_obs = info.get("t_obs") or max(2, n_steps // 2)
    t_obs = int(t_obs)
    if not 1 <= t_obs < n_steps:
        from topotorch.errors import ConfigError

        raise ConfigError(f"t_obs must be in [1, T - 1 = {n_steps - 1}], got {t_obs}")
    ade, fde = constant_velocity_errors(pooled.trajectories, t_obs, pooled.valid)
    out = {"unit": "pedestrian-windows" if windows else "tracks", "n": len(pooled),
           "splits": data.sizes, "n_steps": n_steps, "t_obs": t_obs,
           "constant_velocity": error_summary(ade, fde)}
    if windows:
        out["min_peds"] = info.get("min_peds")
        out["windows"] = [{"name": f["name"], "role": f["role"], "layout": f["layout"],
                           "frame_step": f["frame_step"], "pedestrians": f["n_pedestrians"],
                           **{rule: f["windows"][rule] for rule in ("every", "min_peds")},
                           "constant_velocity": f["constant_velocity"],
                           "classes": f.get("classes")}
                          for f in info["files"]]
        out["constant_velocity_every_window"] = info.get("constant_velocity")
        if info.get("parts"):
            out["parts"] = info["parts"]
    return out


def describe_dataset(data: DatasetSplits, t_obs: int | None = None) -> dict:
    """The report of ``data`` (see the module docstring); every count is of tracks (of
    pedestrian-windows for ETH/UCY). ``protocol`` gives the tracks or windows the
    configured protocol scores and constant velocity's ADE / FDE over them at ``t_obs``
    observed points (default: the dataset's, e.g. ETH/UCY's ``obs_len``, else T / 2);
    for ETH/UCY, each file's window counts with and without the ``min_peds`` rule."""
    info, scene = data.info, data.scene
    pooled = data.pooled()
    splits = {"train": data.train, "val": data.val, "test": data.test}
    counts = {name: part.class_counts() for name, part in splits.items()}
    classes = sorted(pooled.class_counts().items(), key=lambda kv: (-kv[1], len(kv[0]), kv[0]))
    class_rows = [{"class": _label(w), "total": n,
                   **{name: counts[name].get(w, 0) for name in splits}} for w, n in classes]
    lengths = np.linalg.norm(np.diff(pooled.trajectories, axis=1), axis=-1).sum(axis=1)
    full = signatures(pooled.trajectories, scene, reduce=False, on_collision="ignore")
    rays = []
    for k, obs in enumerate(scene.obstacles, start=1):
        crossing = sum(1 for w in full if k in w or -k in w)
        net = sum(1 for w in pooled.words if k in w or -k in w)
        rays.append({"obstacle": k, "name": obs.name or "", "tracks_crossing": crossing,
                     "in_reduced_signature": net})
    warnings = []
    for k, j in scene.ray_conflicts():
        warnings.append(f"the ray of obstacle {k} passes through obstacle {j}: its letters mix "
                        f"two obstacles; give obstacle {k} another ray_direction")
    for r in info.get("steps", []):
        if r["kept"] + r["removed"] and r["removed"] > (r["kept"] + r["removed"]) / 2:
            warnings.append(f"{r['step']} removed {r['removed']} of {r['kept'] + r['removed']} "
                            f"tracks ({r['reason']}){relax_hint(r['step'])}")
    ones = [row["class"] for row in class_rows if row["total"] == 1]
    if ones:
        warnings.append(f"{len(ones)} classes of one track ({', '.join(ones[:8])}"
                        f"{', ...' if len(ones) > 8 else ''}): each is modelled by its track "
                        "and the pooled covariance, and cannot be both trained and tested")
    unseen = [row["class"] for row in class_rows if row["train"] == 0]
    if unseen:
        warnings.append(f"{len(unseen)} classes have no training track "
                        f"({', '.join(unseen[:8])}): their tracks can only be predicted as "
                        "other classes")
    inside = scene.collisions(pooled.trajectories) if scene.n_obstacles else []
    if np.any(inside):
        ids = [pooled.ids[i] for i in np.flatnonzero(inside)[:5]]
        warnings.append(f"{int(np.sum(inside))} tracks have a point inside an obstacle or a "
                        f"step through one (e.g. {', '.join(ids)}): kept, with the words "
                        "their points give; check the scene's polygons (dataset=csv drops "
                        "tracks with a point inside with dataset.avoid_obstacles=true)")
    if scene.n_obstacles == 0:
        warnings.append("the scene has no obstacles: every track has the empty signature (), "
                        "one class, and topology is inert (give a scene YAML with obstacles)")
    for ray in rays:
        if ray["tracks_crossing"] == 0:
            warnings.append(f"no track crosses the ray of obstacle {ray['obstacle']}: it adds "
                            "no class")
    durations = pooled.durations if pooled.durations is not None else []
    return {
        "n_read": info.get("n_read"),
        "filters": info.get("filters"),
        "funnel": [dict(r) for r in info.get("steps", [])],
        "n_tracks": len(pooled),
        "splits": data.sizes,
        "n_classes": len(class_rows),
        "classes": class_rows,
        "path_length_m": _quantiles(lengths),
        "duration_s": _quantiles(durations),
        "rays": rays,
        "protocol": _protocol(data, pooled, t_obs),
        "warnings": warnings,
    }


def _errors(cv: dict | None) -> str:
    if not cv or not cv.get("n"):
        return "no track to score"
    return (f"ADE mean {cv['ade_mean']:.3f} / median {cv['ade_median']:.3f} m, FDE mean "
            f"{cv['fde_mean']:.3f} / median {cv['fde_median']:.3f} m (n={cv['n']})")


def _format_protocol(p: dict | None) -> list[str]:
    if not p:
        return []
    s = p["splits"]
    lines = [f"protocol: {p['n']} {p['unit']} of {p['n_steps']} points (train {s['train']}, "
             f"validation {s['val']}, test {s['test']}), {p['t_obs']} observed",
             f"  constant velocity over them: {_errors(p['constant_velocity'])}"]
    if "windows" in p:
        lines.append(f"windows per file (pedestrian-windows in windows; every window | with "
                     f">= {p['min_peds']} pedestrians):")
        for f in p["windows"]:
            every, rule = f["every"], f["min_peds"]
            lines.append(f"  {f['name']} ({f['role']}, {f['layout']}, frame step "
                         f"{f['frame_step']:g}, {f['pedestrians']} pedestrians): "
                         f"{every['pedestrian_windows']} in {every['windows']} | "
                         f"{rule['pedestrian_windows']} in {rule['windows']}")
            lines.append(f"    constant velocity: {_errors(f['constant_velocity'])}")
            if f.get("classes") is not None:
                lines.append("    classes (pedestrian-windows in a split): " + (", ".join(
                    f"({w}) {n}" for w, n in f["classes"].items()) or "none"))
        if len(p["windows"]) > 1:
            lines.append("  constant velocity over every file's windows: "
                         f"{_errors(p.get('constant_velocity_every_window'))}")
        for part, entry in p.get("parts", {}).items():
            lines.append(f"  {part}: {entry['pedestrian_windows']} pedestrian-windows; "
                         f"constant velocity {_errors(entry['constant_velocity'])}")
    return lines


def format_report(report: dict) -> str:
    """The report as the text ``describe`` prints."""
    lines = [] if report["n_read"] is None else [f"tracks read: {report['n_read']}"]
    if report.get("filters"):
        lines.append("filters: " + ", ".join(f"{k}={v}" for k, v in report["filters"].items()))
    lines.append("filter funnel:")
    for r in report["funnel"]:
        lines.append(f"  {r['step']:<22} -{r['removed']:<6} kept {r['kept']:<6} ({r['reason']})")
    s = report["splits"]
    lines.append(f"tracks kept: {report['n_tracks']} (train {s['train']}, validation "
                 f"{s['val']}, test {s['test']}), {report['n_classes']} classes")
    width = max([len(r["class"]) for r in report["classes"]] + [5])
    lines.append(f"  {'class':<{width}}  total  train    val   test")
    for r in report["classes"]:
        lines.append(f"  {r['class']:<{width}}  {r['total']:>5}  {r['train']:>5}  "
                     f"{r['val']:>5}  {r['test']:>5}")
    for key, unit in (("path_length_m", "m"), ("duration_s", "s")):
        q = report[key]
        if q:
            lines.append(f"{key.split('_')[0]} ({unit}): min {q['min']}, quartiles {q['q25']} / "
                         f"{q['median']} / {q['q75']}, max {q['max']}")
    lines.append("rays (tracks crossing / with the letter in their reduced signature):")
    for r in report["rays"]:
        name = f" {r['name']}" if r["name"] else ""
        lines.append(f"  obstacle {r['obstacle']}{name}: {r['tracks_crossing']} / "
                     f"{r['in_reduced_signature']}")
    lines += _format_protocol(report.get("protocol"))
    lines.append(f"warnings: {len(report['warnings'])}")
    lines += [f"  - {w}" for w in report["warnings"]]
    return "\n".join(lines)
