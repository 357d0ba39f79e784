"""What a dataset holds, before any training: the filter funnel, the classes and their
split, track lengths and durations, the rays' crossings and the warnings worth reading.

:func:`describe_dataset` builds the report (a JSON-ready dict) from a
:class:`~topotorch.data.trajectories.DatasetSplits`; :func:`format_report` renders it
as text. ``python -m topotorch.describe`` (same config as ``train.py``) prints both and
draws the scene with the tracks coloured by class.
"""

from __future__ import annotations

import numpy as np

from topotorch.data._steps import relax_hint
from topotorch.data.trajectories import DatasetSplits
from topotorch.topology._signature import signatures
from topotorch.topology.words import Word, format_word

__all__ = ["describe_dataset", "format_report"]


def _label(word: Word) -> str:
    return f"({format_word(word).replace(' ', ', ')})"


def _quantiles(values) -> dict | None:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if not v.size:
        return None
    q = np.quantile(v, [0.0, 0.25, 0.5, 0.75, 1.0])
    return {k: round(float(x), 3) for k, x in zip(("min", "q25", "median", "q75", "max"), q,
                                                  strict=True)}


def describe_dataset(data: DatasetSplits) -> dict:
    """The report of ``data`` (see the module docstring); every count is of tracks."""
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
    inside = scene.in_obstacle(pooled.trajectories).any(axis=1) if scene.n_obstacles else []
    if np.any(inside):
        ids = [pooled.ids[i] for i in np.flatnonzero(inside)[:5]]
        warnings.append(f"{int(np.sum(inside))} tracks have a point inside an obstacle "
                        f"(e.g. {', '.join(ids)}): check the scene's polygons, or drop them "
                        "with dataset.avoid_obstacles=true")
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
        "warnings": warnings,
    }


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
    lines.append(f"warnings: {len(report['warnings'])}")
    lines += [f"  - {w}" for w in report["warnings"]]
    return "\n".join(lines)
