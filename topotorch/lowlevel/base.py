"""The interface every low-level expert implements.

A low-level expert sees only arrays and class labels (words): it never looks
at a scene. It models whole trajectories X of shape (T, 2) per homotopy class
and, given the first ``t_obs`` noisy points of a query and the class
probabilities P(h | p) from a high-level predictor, returns a
:class:`~topotorch.distributions.TrajectoryMixture` over the whole trajectory.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from sklearn.base import BaseEstimator

from topotorch._params import validate_params
from topotorch.distributions import GridPosterior, TrajectoryMixture
from topotorch.errors import DataError, ModelFileError
from topotorch.topology.words import Word, reduce

log = logging.getLogger(__name__)


class LowLevelExpert(BaseEstimator, ABC):
    """scikit-learn style: hyperparameters in ``__init__``, learned attributes end in ``_``;
    a :class:`~sklearn.base.BaseEstimator`, so ``get_params``, ``set_params`` and
    ``sklearn.base.clone`` work on every expert.

    Learned attributes every expert provides after :meth:`fit`:

    - ``classes_``: the words (homotopy classes) the expert has a model for;
    - ``n_components_``: the total number of mixture components over all classes;
    - ``n_steps_``: T, the number of points per trajectory.

    Conditioning has three entry points, one per idea, on every expert:

    - :meth:`posterior`: the mixture given the first ``t_obs`` points (one horizon);
    - :meth:`posterior_grid`: the mixtures at every horizon of a list at once (a
      :class:`~topotorch.distributions.GridPosterior`);
    - :meth:`tracker`: the incremental posterior of one growing prefix (the online
      predictor's).

    An expert that conditions on every horizon in one pass may also offer
    ``iter_posterior_grid(Y, horizons, class_probs, candidates, full_class_probs)``,
    the memory-bounded form of :meth:`posterior_grid` that the evaluation driver
    (:func:`topotorch.evaluation.driver.horizon_metrics`) uses where it exists
    (see ``ClassGMM.iter_posterior_grid``); without it the driver asks
    :meth:`posterior` at each horizon.
    """

    # what each hyperparameter may be (scikit-learn's constraints; topotorch._params)
    _parameter_constraints: ClassVar[dict] = {}
    # the fewest points per track the expert fits on (one observed, one to predict); a
    # run checks the data's T against it before any fit
    min_steps: ClassVar[int] = 2

    def _validate_params(self) -> None:
        """Check the hyperparameters against ``_parameter_constraints`` (a ConfigError
        naming the bad one: ``<Class>: <key> must be ...``); ``fit`` calls it first. The
        one validation entry of every expert: one with rules that tie its parameters
        together checks them after calling this."""
        validate_params(self, f"{type(self).__name__}: ")

    # whether fit reads the training tracks' P(h | p) (``class_probs_train`` at
    # :meth:`training_horizons`): the high level pays a pass over the training tracks for
    # them, so the predictor computes them only for an expert that says so; and whether
    # each track's must come from a high level fitted without it (an expert that learns
    # from them: P(h | p) as out of sample as a test track's)
    reads_training_class_probs: ClassVar[bool] = False
    wants_held_out_class_probs: ClassVar[bool] = False

    @abstractmethod
    def fit(
        self,
        X: np.ndarray,
        words: Sequence[Word] | None = None,
        *,
        valid: np.ndarray | None = None,
        X_val: np.ndarray | None = None,
        words_val: Sequence[Word] | None = None,
        class_probs_val: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        horizons_val: Sequence[int] | None = None,
        class_probs_train: np.ndarray | None = None,
        horizons_train: Sequence[int] | None = None,
    ) -> LowLevelExpert:
        """Fit on trajectories ``X`` (N, T, 2) in metres with their full words.

        Every expert's ``fit`` takes these arguments, so that the predictor
        (:func:`topotorch.predictor.fit_expert`) hands every expert the same ones. An
        expert that does not use one accepts it and ignores it, and its docstring says
        which it ignores.

        Parameters
        ----------
        X : ndarray of shape (N, T, 2)
            Training trajectories in metres.
        words : sequence of Word, length N, or None
            Their full h-signatures (experts without classes ignore them; an expert
            with classes needs them).
        valid : bool ndarray of shape (N, T), optional
            True at real steps, False at steps held at the exit point (fixed
            time base); experts that use residuals ignore the invalid ones.
        X_val : ndarray of shape (M, T, 2), optional
            Validation trajectories. Everything the expert chooses (covariance
            structures, early stopping) is chosen on them when given; without
            them an expert falls back to a seeded internal holdout of ``X``.
            The test split is never passed here.
        words_val : sequence of Word, length M, optional
            The words of ``X_val``.
        class_probs_val : ndarray of shape (M, H, C), optional
            P(h | p) of each validation track at each of ``horizons_val`` over
            ``candidates``, from the predictor's high level: an expert that chooses by
            how well the whole model predicts scores its candidates under them; None:
            the training class frequencies.
        candidates : sequence of Word, optional
            The words ``class_probs_val`` and ``class_probs_train`` are over.
        horizons_val : sequence of int, optional
            The observed counts the prediction score conditions on (default 25, 50
            and 75% of T: :func:`topotorch.selection.prediction_horizons`).
        class_probs_train : ndarray of shape (N, H', C), optional
            P(h | p) of each training track at each of ``horizons_train``; given only
            to an expert whose ``reads_training_class_probs`` is True.
        horizons_train : sequence of int, optional
            The observed counts of ``class_probs_train`` (:meth:`training_horizons`).

        Returns
        -------
        self
        """

    @abstractmethod
    def posterior(
        self,
        Y: np.ndarray,
        t_obs: int,
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> TrajectoryMixture:
        """Condition on the first ``t_obs`` points of ``Y`` (B, >=t_obs, 2).

        ``class_probs`` (B, C) gives P(h | p) over ``candidates`` (default
        ``classes_``); ``None`` means the class frequencies seen in training.
        Candidates the expert has no model for lose their mass, which is
        renormalised over the modelled ones (so rows need not sum to one); if
        nothing is left (an all-zero row), the training class frequencies are
        used. Negative, NaN or inf entries raise DataError naming the rows, as
        do non-finite observed points. ``t_obs = 0`` gives the prior.
        """

    def posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> GridPosterior:
        """The posteriors of every query at every horizon, as one :class:`GridPosterior`.

        Parameters
        ----------
        Y : ndarray of shape (B, >= max(horizons), 2)
            Queries; at each horizon t only the first t points are read.
        horizons : sequence of int
            The observed point counts, each in [0, T].
        class_probs : ndarray of shape (B, H, C), or None
            P(h | p) over ``candidates`` at each horizon; None means the training
            class frequencies.
        candidates : sequence of Word, or None
            The words ``class_probs`` is over (default ``classes_``).

        Returns
        -------
        GridPosterior
            ``grid.mixture(j)`` is ``posterior(Y, horizons[j], class_probs[:, j])``.
            This default asks :meth:`posterior` at each horizon; experts that
            condition on every horizon at once (the Gaussian mixtures) override it.
        """
        hs = np.atleast_1d(np.asarray(horizons))
        if hs.ndim != 1 or hs.size == 0 or not np.issubdtype(hs.dtype, np.integer):
            raise DataError(f"horizons must be a non-empty 1-D list of ints, got {horizons!r}")
        hs = hs.astype(np.int64)
        mixtures = [
            self.posterior(Y, int(t), None if class_probs is None else class_probs[:, j],
                           candidates)
            for j, t in enumerate(hs)
        ]
        first = mixtures[0]
        factors = {int(t): m.future_scale_tril for t, m in zip(hs, mixtures, strict=True)}
        coherent = all(f is not None for f in factors.values())
        return GridPosterior(
            horizons=hs,
            log_weights=np.stack([m.log_weights for m in mixtures], axis=1),
            means=np.stack([m.means for m in mixtures], axis=1),
            covs=np.stack([m.covs for m in mixtures], axis=1),
            component_class=np.asarray(first.component_class).copy(),
            classes=list(first.classes),
            factors=factors.__getitem__ if coherent else None,
        )

    def training_horizons(self, n_steps: int, horizons: Sequence[int] | None) -> list[int] | None:
        """The observed counts at which :meth:`fit` reads the training tracks' P(h | p)
        (``class_probs_train``): by default the validation ``horizons``; an expert that
        trains on prefixes (the conditional MDN) gives its own cuts."""
        return None if horizons is None else [int(h) for h in horizons]

    def tracker(self) -> ExpertTracker:
        """A fresh incremental posterior for one growing prefix (the online predictor's).

        The default recomputes :meth:`posterior` on the whole prefix at every step;
        experts with an incremental form (the Gaussian mixtures) override this.
        """
        return ExpertTracker(self)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """The expert as data: its hyperparameters and its learned state.

        The state is every attribute set by ``fit`` (numpy arrays, and plain
        scikit-learn estimators, which :mod:`topotorch.io` stores as data too).
        """
        params = self.get_params(deep=False)
        state = {k: v for k, v in vars(self).items() if k not in params}
        return {"params": params, "state": state}

    @classmethod
    def from_dict(cls, data: dict, where: str = "model data") -> LowLevelExpert:
        """Inverse of :meth:`to_dict`; a bad mapping is a ModelFileError naming ``where``."""
        if not isinstance(data, dict) or not isinstance(data.get("params"), dict) \
                or not isinstance(data.get("state"), dict):
            raise ModelFileError(f"{where}: not a {cls.__name__} (expected params and state)")
        try:
            expert = cls(**data["params"])
        except TypeError as err:
            raise ModelFileError(f"{where}: bad params for {cls.__name__}: {err}") from None
        expert.__dict__.update(data["state"])
        return expert

    def modelled_class_log_probs(
        self,
        class_probs: np.ndarray | None,
        candidates: Sequence[Word] | None,
        shape: tuple[int, ...],
    ) -> np.ndarray:
        """log P(h | p) renormalised over the modelled classes: (*shape, len(classes_)).

        Parameters
        ----------
        class_probs : ndarray of shape (*shape, C), or None
            P(h | p) over ``candidates``; None gives the training class frequencies
            (``class_log_prior_``).
        candidates : sequence of Word, length C, or None
            The words ``class_probs`` is over (default ``classes_``).
        shape : tuple of int
            The leading shape of ``class_probs`` (queries, or queries and horizons).

        Returns
        -------
        ndarray
            Candidates without a model lose their mass; a row left with none falls back
            to the training class frequencies (counted in ``n_fallbacks_``, logged).
            Negative or non-finite entries, or a wrong shape, raise DataError.
        """
        n_cls = len(self.classes_)
        if class_probs is None:
            return np.broadcast_to(self.class_log_prior_, (*shape, n_cls))
        cands = list(self.classes_) if candidates is None else [tuple(c) for c in candidates]
        probs = np.asarray(class_probs, dtype=np.float64)
        if probs.shape != (*shape, len(cands)):
            raise DataError(
                f"class_probs must have shape {(*shape, len(cands))} "
                f"(queries, horizons, candidates), got {probs.shape}"
            )
        ok = (np.isfinite(probs) & (probs >= 0)).reshape(-1, len(cands))
        bad = np.flatnonzero(~ok.all(1))
        if bad.size:
            raise DataError(
                f"class_probs must be finite and >= 0; rows {bad[:10].tolist()} are not"
            )
        index = {w: i for i, w in enumerate(self.classes_)}
        to_model = np.zeros((len(cands), n_cls))
        for j, w in enumerate(cands):
            i = index.get(reduce(w))
            if i is not None:
                to_model[j, i] = 1.0
        mass = probs @ to_model
        total = mass.sum(-1, keepdims=True)
        empty = total[..., 0] <= 0
        n_empty = int(empty.sum())
        if n_empty:
            self.n_fallbacks_ = getattr(self, "n_fallbacks_", 0) + n_empty
            log.info(
                "%s: %d queries put no probability on a modelled class; "
                "using the training class frequencies",
                type(self).__name__,
                n_empty,
            )
            mass[empty] = np.exp(self.class_log_prior_)
            total[empty] = 1.0
        with np.errstate(divide="ignore"):
            return np.log(mass / total)


class ExpertTracker:
    """An expert's posterior over one growing prefix, one point at a time.

    This default keeps the points and asks the expert's ``posterior`` on the whole
    prefix; :meth:`LowLevelExpert.tracker` returns it unless an expert has a faster
    incremental form.

    Parameters
    ----------
    expert : LowLevelExpert
        A fitted expert.
    """

    def __init__(self, expert: LowLevelExpert):
        self.expert = expert
        self.reset()

    def reset(self) -> None:
        """Forget the prefix (a new trajectory starts)."""
        self.t = 0
        self._points: list[np.ndarray] = []

    def add(self, point: np.ndarray) -> None:
        """Observe the next step's (2,) point."""
        self._points.append(np.asarray(point, dtype=np.float64))
        self.t += 1

    def posterior(
        self,
        class_probs: np.ndarray,
        candidates: Sequence[Word],
        key: object = None,
    ) -> TrajectoryMixture:
        """The mixture (batch of one) given the points so far and P(h | p) over ``candidates``.

        ``key`` names ``class_probs`` (the partial it came from) for experts that cache
        work per partial; this one does not.
        """
        Y = np.array(self._points, dtype=np.float64).reshape(1, self.t, 2)
        return self.expert.posterior(Y, self.t, np.asarray(class_probs)[None], candidates)


def group_by_class(
    words: Sequence[Word], min_class_size: int, owner: str
) -> tuple[list[Word], dict[Word, list[int]]]:
    """Group reduced words into classes: (kept classes, member indices of every class).

    Kept classes are those with at least ``min_class_size`` members, largest
    first (ties by length, then letters); the others are skipped with a logged
    warning. ``min_class_size=1`` keeps every class. No class large enough is a
    DataError. ``min_class_size`` is an integer >= 1, as the experts' constraints
    declare it.
    """
    groups: dict[Word, list[int]] = {}
    for i, w in enumerate(words):
        groups.setdefault(reduce(w), []).append(i)
    order = sorted(groups, key=lambda w: (-len(groups[w]), len(w), w))
    kept = [w for w in order if len(groups[w]) >= int(min_class_size)]
    skipped = [w for w in order if len(groups[w]) < int(min_class_size)]
    if skipped:
        log.warning(
            "%s: skipping %d classes with fewer than %d trajectories: %s",
            owner,
            len(skipped),
            min_class_size,
            ", ".join(f"{w} ({len(groups[w])})" for w in skipped[:10]),
        )
    if not kept:
        raise DataError(
            f"{owner}: no class has at least min_class_size={min_class_size} trajectories "
            f"(largest: {len(groups[order[0]]) if order else 0})"
        )
    return kept, groups


def check_fit_extras(
    X: np.ndarray,
    X_val: np.ndarray | None,
    words_val: Sequence[Word] | None,
    valid: np.ndarray | None,
    owner: str,
    need_words: bool = True,
) -> tuple[np.ndarray | None, list[Word] | None, np.ndarray | None]:
    """Check the keyword arguments of ``fit``: (X_val float64, reduced words_val, valid bool).

    ``X_val`` must be (M, T, 2) with the T of ``X`` and finite; ``words_val``
    must have M words (required with ``X_val`` when ``need_words``);
    ``valid`` must be an (N, T) boolean mask. Bad input is a DataError.
    """
    n, t = X.shape[0], X.shape[1]
    xv, wv, mask = None, None, None
    if X_val is not None:
        xv = np.asarray(X_val, dtype=np.float64)
        if xv.ndim != 3 or xv.shape[1:] != (t, 2):
            raise DataError(f"{owner}: X_val must have shape (M, T={t}, 2), got {xv.shape}")
        bad = np.flatnonzero(~np.isfinite(xv).all(axis=(1, 2)))
        if bad.size:
            raise DataError(
                f"{owner}: X_val has non-finite points in trajectories {bad[:10].tolist()}"
            )
        if words_val is None:
            if need_words:
                raise DataError(f"{owner}: X_val was given without words_val")
        else:
            if len(words_val) != len(xv):
                raise DataError(
                    f"{owner}: {len(words_val)} words_val for {len(xv)} trajectories in X_val"
                )
            wv = [reduce(w) for w in words_val]
    elif words_val is not None:
        raise DataError(f"{owner}: words_val was given without X_val")
    if valid is not None:
        mask = np.asarray(valid)
        if mask.shape != (n, t) or mask.dtype != np.bool_:
            raise DataError(
                f"{owner}: valid must be a boolean mask of shape (N, T)={(n, t)}, "
                f"got {mask.dtype} {mask.shape}"
            )
    return xv, wv, mask
