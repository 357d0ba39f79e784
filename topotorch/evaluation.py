"""Evaluate a topology-informed model and its naive baseline over a grid of horizons."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from topotorch.data.trajectories import TrajectorySet
from topotorch.errors import ConfigError
from topotorch.metrics import horizon_metrics
from topotorch.topology.signature import partial_signatures
from topotorch.topology.words import Word

HEADLINE_METRICS = ("ade", "amd", "kld")  # the paper's three
SUMMARY_FRACTIONS = (0.25, 0.5, 0.75)

log = logging.getLogger(__name__)


def horizon_grid(n_steps: int, step_fraction: float = 0.05) -> np.ndarray:
    """Observed point counts at every ``step_fraction`` of T, from the first step to T."""
    if not 0 < step_fraction <= 1:
        raise ConfigError(f"step_fraction must be in (0, 1], got {step_fraction}")
    fractions = np.arange(1, int(round(1 / step_fraction)) + 1) * step_fraction
    return np.unique(np.clip(np.round(fractions * n_steps).astype(int), 1, n_steps))


@dataclass
class EvaluationResult:
    """Per-query metrics (N, H) per method, plus the signature metrics of ours."""

    horizons: np.ndarray
    n_steps: int
    methods: dict[str, dict[str, np.ndarray]]
    signature: dict[str, np.ndarray] = field(default_factory=dict)
    class_probs: np.ndarray | None = None  # (N, H, C) P(h | p) of ours
    candidates: list[Word] = field(default_factory=list)
    partials: list[list[Word]] = field(default_factory=list)  # (N, H)

    @property
    def fractions(self) -> np.ndarray:
        return self.horizons / self.n_steps

    def column(self, fraction: float) -> int:
        """Index of the grid horizon nearest ``fraction`` of T."""
        return int(np.argmin(np.abs(self.fractions - fraction)))

    def summary(self, fractions: Sequence[float] = SUMMARY_FRACTIONS) -> dict:
        """Medians at the given fractions of T and the relative improvement over naive."""
        out: dict = {"horizons": {}, "methods": {}, "improvement": {}}
        for f in fractions:
            key = f"{int(round(100 * f))}%"
            j = self.column(f)
            out["horizons"][key] = int(self.horizons[j])
            for method, metrics in self.methods.items():
                med = out["methods"].setdefault(method, {})
                for name, values in metrics.items():
                    med.setdefault(name, {})[key] = float(np.median(values[:, j]))
            if "naive" in self.methods:
                for name in self.methods["naive"]:
                    naive = out["methods"]["naive"][name][key]
                    ours = out["methods"]["ours"][name][key]
                    imp = out["improvement"].setdefault(name, {})
                    imp[key] = float((naive - ours) / naive) if naive != 0 else 0.0
            if self.signature:
                sig = out.setdefault("signature", {})
                for name in ("log_loss", "top1_accuracy", "brier", "fallback_rate"):
                    sig.setdefault(name, {})[key] = float(self.signature[name][j])
        return out

    def by_horizon(self) -> list[dict]:
        """Rows for ``metrics_by_horizon.csv``: median and quartiles per horizon and method."""
        rows = []
        for j, t in enumerate(self.horizons):
            for method, metrics in self.methods.items():
                row = {"t": int(t), "fraction": round(float(t / self.n_steps), 4),
                       "method": method}
                for name, values in metrics.items():
                    q25, q50, q75 = np.quantile(values[:, j], [0.25, 0.5, 0.75])
                    row[f"{name}_median"], row[f"{name}_q25"], row[f"{name}_q75"] = q50, q25, q75
                if method == "ours" and self.signature:
                    for name in ("log_loss", "top1_accuracy", "brier", "fallback_rate"):
                        row[f"sig_{name}"] = float(self.signature[name][j])
                rows.append(row)
        return rows


def evaluate(
    model,
    baseline,
    test: TrajectorySet,
    horizons: Sequence[int],
    progress: bool = False,
    k: int = 5,
) -> EvaluationResult:
    """Every metric, every test trajectory, every horizon, for ours and the baseline."""
    from topotorch.highlevel.evaluation import signature_metrics

    model.check_scene(test.scene)
    Y = test.trajectories
    horizons = np.asarray(horizons, dtype=int)
    partials_all = partial_signatures(Y, test.scene)  # N lists of T words
    partials = [[p[t - 1] for t in horizons] for p in partials_all]
    flat = [w for row in partials for w in row]
    known = set(model.candidates_)
    unseen = [w for w in test.words if w not in known]
    if unseen:
        # their P(h | p) falls back to the longest known prefix (counted in n_fallbacks_)
        log.info(
            "%d of %d test trajectories have a word never seen in training (first: %s); "
            "they can only be predicted through the fallback", len(unseen), len(test.words),
            unseen[0],
        )
    distinct = list(dict.fromkeys(flat + [p[-1] for p in partials_all]))
    table = dict(zip(distinct, model.class_probs(distinct), strict=True))
    class_probs = np.array([[table[w] for w in row] for row in partials])  # (N, H, C)
    full = np.array([table[p[-1]] for p in partials_all])
    ours = horizon_metrics(
        model.lowlevel, Y, horizons, class_probs, model.candidates_, full, k=k, progress=progress
    )
    methods = {"ours": ours}
    if baseline is not None:
        methods["naive"] = horizon_metrics(baseline.expert, Y, horizons, k=k, progress=progress)
    sig = signature_metrics(model.highlevel, test.words, partials)
    return EvaluationResult(
        horizons=horizons,
        n_steps=test.n_steps,
        methods=methods,
        signature=sig,
        class_probs=class_probs,
        candidates=list(model.candidates_),
        partials=partials,
    )
