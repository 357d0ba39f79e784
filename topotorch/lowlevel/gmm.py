"""Per-class Gaussian mixtures (the paper's low level) and the naive GMM baseline.

``ClassGMM`` fits one scikit-learn ``GaussianMixture`` per homotopy class,
``NaiveGMM`` one over all trajectories; both condition on an observed prefix with
the algebra of :mod:`topotorch.distributions.conditioning` (through the experts' common
layer, :mod:`topotorch.lowlevel._gaussian_mixture`): whitened residuals through
Cholesky factors, every horizon at once.

``fit`` fits the setting it is given; a setting left ``"auto"`` (the basis, each
class's covariance structure, the component counts of ``allocation="validation"`` /
``"bic"``, ``pooling_kappa``) is chosen by :mod:`topotorch.selection.mixture`, which
leaves the expert fitted at the winner.
"""


from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from sklearn.mixture import GaussianMixture
from sklearn.utils._param_validation import Interval, StrOptions

from topotorch._params import SEED, Array, ListOf, ordered
from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel._gaussian_mixture import (
    LOG_PROBABILITY,
    _ConditionedGaussianMixture,
)
from topotorch.lowlevel.base import check_fit_extras, group_by_class
from topotorch.lowlevel.basis import (
    AUTO_BASES,
    BASES,
    MIN_BASIS,
    basis_matrix,
    check_basis,
    expansion_matrix,
    projection_matrix,
)
from topotorch.lowlevel.covariance import (
    AUTO_STRUCTURES,
    POOLINGS,
    STRUCTURES,
    ComponentParams,
    fit_structure,
    interpolation_matrix,
    pooled_within_covariance,
    shrink_covariances,
    shrinkage_weights,
)
from topotorch.lowlevel.weighting import CLASS_WEIGHTINGS
from topotorch.selection import (
    mixture_prediction_scores,
    prediction_horizons,
    prediction_scores,
)
from topotorch.selection.mixture import (
    allocate_components,
    bic_curve,
    choose_basis,
    choose_kappa,
    choose_structure,
)
from topotorch.topology.words import Word

__all__ = ["ClassGMM", "NaiveGMM"]

log = logging.getLogger(__name__)

ALLOCATIONS = ("fixed", "proportional", "bic", "validation")

_AT_LEAST_ONE = Interval(Integral, 1, None, closed="left")

# what the mixture settings may be: those of NaiveGMM, which ClassGMM and AdaptedGMM (its
# shared fit) have too. Rules that tie them together (n_basis at least the basis' minimum,
# no basis with a time stride) are checked by topotorch.lowlevel.basis.check_basis.
MIXTURE_CONSTRAINTS: dict[str, list] = {
    "n_components": [_AT_LEAST_ONE],
    "covariance": [StrOptions(ordered((*STRUCTURES, "auto")))],
    "time_stride": [_AT_LEAST_ONE],
    "basis": [StrOptions(ordered((*BASES, "auto")))],
    "n_basis": [Interval(Integral, min(MIN_BASIS.values()), None, closed="left"),
                StrOptions({"auto"})],
    "reg_covar": [Interval(Real, 0, None, closed="left")],  # added to every diagonal
    "obs_noise": [Interval(Real, 0, None, closed="neither")],  # sigma^2, m^2
    "max_iter": [_AT_LEAST_ONE],
    "n_init": [_AT_LEAST_ONE],
    "random_state": [SEED],
    "n_factors": [_AT_LEAST_ONE],
    "pooling": [StrOptions(ordered(POOLINGS))],
    "pooling_kappa": [Interval(Real, 0, None, closed="left"), StrOptions({"auto"}), None],
    "auto_candidates": [ListOf(StrOptions(ordered(STRUCTURES)))],
    "auto_holdout": [Interval(Real, 0, 1, closed="neither")],
    "basis_candidates": [ListOf(StrOptions(ordered(BASES)))],
}
# the class weighting of the experts with classes (ClassGMM)
WEIGHTING_CONSTRAINTS: dict[str, list] = {
    "class_weighting": [StrOptions(ordered(CLASS_WEIGHTINGS))],
    "tau": [StrOptions({"auto"}), Interval(Real, 0, 10, closed="both")],
}


def _record_basis(est, basis: str, n_basis) -> None:
    """A given basis, recorded as :func:`topotorch.selection.mixture.choose_basis`
    records a chosen one."""
    est.basis_ = basis
    est.n_basis_ = None if basis == "none" else int(n_basis)
    est.basis_scores_, est.basis_source_ = {}, "given"


@dataclass
class _CoarseSpace:
    """The space the mixtures are fitted in and its linear expansion to all T steps.

    ``encode`` maps trajectories (N, T, 2) to features (N, D'): the points at
    every ``time_stride``-th step (plus the last), or the least-squares basis
    weights. ``expand`` (2T, D') maps features back to time-major flattened
    trajectories (interpolation kron(A, I2), or the basis expansion
    kron(Phi, I2)). ``project`` (D', 2T) is the basis' least-squares
    projection (None without a basis). ``residual``: whether trajectories
    leave a residual off the expansion's range, whose per-coordinate second
    moment goes onto the expanded covariances' diagonal.
    """

    expand: np.ndarray
    idx: np.ndarray | None = None
    project: np.ndarray | None = None
    residual: bool = False
    phi: np.ndarray | None = None

    def encode(self, X: np.ndarray) -> np.ndarray:
        n = len(X)
        if self.project is None:
            return X[:, self.idx].reshape(n, 2 * len(self.idx))
        return X.reshape(n, -1) @ self.project.T

    def residual_variance(self, flat: np.ndarray, coarse: np.ndarray) -> np.ndarray:
        """(2T,) per-coordinate mean squared residual of ``flat`` off its expanded features."""
        resid = flat - coarse @ self.expand.T
        return (resid**2).mean(axis=0)


def _expanded_covariances(covs: np.ndarray, expand: np.ndarray,
                          resid_var: np.ndarray | None) -> np.ndarray:
    """(K, 2T, 2T) coarse-space covariances (K, D', D') expanded to all T steps, the
    residual variance off the expansion (None: none) on the diagonal."""
    out = expand[None] @ covs @ expand.T[None]
    if resid_var is not None:
        out = out + np.diag(resid_var)[None]
    return out


def _expanded_prediction_scores(p: ComponentParams, X: np.ndarray, expand: np.ndarray,
                                resid_var: np.ndarray | None, noise: float, horizons
                                ) -> np.ndarray:
    """(M,) prediction scores of tracks ``X`` (M, T, 2) under a mixture fitted in the
    coarse space, expanded to all T steps as the fitted expert will hold it."""
    return mixture_prediction_scores(X, p.weights, p.means @ expand.T,
                                     _expanded_covariances(p.covs, expand, resid_var),
                                     noise, horizons)


def _coarse_space(n_steps: int, time_stride, basis: str, n_basis) -> _CoarseSpace:
    """The fitting space of a GMM with these settings (checked by :func:`check_basis`)."""
    if basis == "none":
        idx, A = interpolation_matrix(n_steps, int(time_stride))
        return _CoarseSpace(expand=np.kron(A, np.eye(2)), idx=idx,
                            residual=int(time_stride) > 1)
    phi = basis_matrix(basis, n_steps, int(n_basis))
    return _CoarseSpace(expand=expansion_matrix(phi),
                        project=np.kron(projection_matrix(phi), np.eye(2)),
                        residual=True, phi=phi)


class ClassGMM(_ConditionedGaussianMixture):
    """One Gaussian mixture per homotopy class over the flattened (2T,) trajectory.

    The defaults are those of ``lowlevel=per_class``
    (``conf/lowlevel/per_class.yaml``): counts, covariance structures,
    basis and pooling strength chosen on the validation tracks given to
    :meth:`fit` (each falls back as described below without them). The
    paper's low level is ``allocation="fixed", covariance="full",
    basis="none", pooling="none"`` (``lowlevel=gmm_paper``, ``recipe=paper``).

    Args:
        n_components: components per class (``fixed``), or the default
            per-class count from which the total budget is derived.
        allocation: ``fixed`` (n_components per class, the paper),
            ``proportional`` (``total_components`` shared in proportion to
            class sizes, at least 1 each), ``bic`` (per class by BIC on the
            training tracks, greedily under the total budget) or
            ``validation`` (the default: the same greedy search, each class's
            count chosen by the log-likelihood of its validation tracks,
            ``X_val``; classes without validation tracks fall back to BIC,
            recorded in ``allocation_source_``).
        total_components: the budget of ``proportional``, ``bic`` and ``validation``;
            default n_components * number of classes.
        covariance: one of ``full``, ``diag``, ``tied``, ``spherical``,
            ``shrunk``, ``lowrank`` or ``auto`` (the default: per class, one of
            ``auto_candidates`` by the mean log-likelihood of the class's
            validation tracks given to ``fit``; without them, of a seeded
            holdout of its training tracks).
        time_stride: fit on every ``time_stride``-th step (plus the last) and
            expand to all T steps by linear interpolation, adding the
            interpolation residual's per-coordinate second moment to the diagonal.
            Needs ``basis="none"``.
        basis: ``"auto"`` (the default: the best of ``basis_candidates``, each
            with the sizes of ``n_basis``, by the mean log-likelihood of the
            validation tracks; without them the first candidate, ``"none"``),
            ``"none"`` (the mixture is over the 2T coordinates,
            or the ``time_stride`` steps), ``"bspline"`` or ``"dct"`` (a
            ProMP-style trajectory basis, :mod:`topotorch.lowlevel.basis`):
            each track is projected per axis onto ``n_basis`` functions of
            time by least squares (tiny ridge), the mixture is fitted to the
            2 * n_basis weights, and each component N(m, C) over weights is
            expanded to all T steps as N(Phi m, Phi C Phi^T + diag(r)), Phi =
            kron(basis, I2) and r the per-coordinate mean squared residual of
            the class's tracks off their reconstruction (as with
            ``time_stride``). Conditioning on observed points is then exact
            Gaussian conditioning of the weights through the basis rows at
            the observed steps, with noise sigma^2 + r there. Structure
            choice, allocation by validation and pooling work in weight
            space (validation tracks scored with their projected noise).
            Cannot be combined with ``time_stride > 1``.
        n_basis: basis functions per axis (``bspline``: >= 4, ``dct``: >= 2;
            at most T), or ``"auto"`` (the default: 6, 10 or 16, below T,
            chosen with the basis); ignored with ``basis="none"``.
        reg_covar: added to the diagonal of every covariance.
        obs_noise: sigma^2 (m^2) of the observation noise, in the likelihood
            and in the conditioning alike.
        min_class_size: smaller classes are skipped with a warning (default
            1: every class is modelled, a class of one track gets that track
            as its mean and the pooled covariance, without EM).
        pooling: ``"shrink"`` (the default), which pools strength across classes
            with a strength chosen on validation (kappa = 0, no shrinkage of
            components with two tracks' worth of weight or more, is on the
            grid, and is what large classes choose): each
            component's covariance S_k becomes w S_k + (1 - w) S_pooled with
            w = n_k / (n_k + kappa), n_k its effective number of tracks
            (weight times class size) and S_pooled the pooled
            within-component covariance of all training tracks (each track
            around its own class's component means, weighted by
            responsibility, over N - K degrees of freedom), all in the
            coarse space of ``time_stride``; a component with less than two
            tracks' worth of weight takes S_pooled outright. ``"none"``: the
            per-class fits as they are (a class of one track still gets
            S_pooled, the only covariance it can have). Covariance
            structures and component counts are chosen on the unpooled fits.
        pooling_kappa: kappa in tracks, or ``"auto"`` / None: chosen from
            ``POOLING_GRID`` (0, 1, 3, 10, 30, 100, 300) by the mean
            log-likelihood of the validation tracks (each under its own
            class's mixture, noisy model, as :meth:`score_samples` with
            words; tracks of classes not modelled are left out), reusing the
            EM fits; without validation tracks ``DEFAULT_KAPPA`` (3).
        auto_candidates: the structures ``covariance="auto"`` chooses from.
        auto_holdout: held-out fraction of the ``auto`` fallback split.
        n_factors: rank of ``lowrank``.
        max_components: per-class cap of ``bic`` and ``validation`` (default
            2 * n_components).
        basis_candidates: the bases ``basis="auto"`` chooses from (``"none"``
            among them: no basis).
        class_weighting: how P(h | p) and the observed points combine into the
            class weights (:mod:`topotorch.lowlevel.weighting`): ``joint``
            (P(h | p) P(Y | h), the default), ``paper`` (P(h | p) alone, the
            weights within a class from Y) or ``tempered`` (P(h | p) P(Y | h)^tau).
        tau: the exponent of ``tempered``, or ``"auto"``: chosen by
            :class:`~topotorch.predictor.TopologyInformedPredictor` on the
            validation split (the log-likelihood of the unobserved points given
            the observed ones); ``tau_`` is the value in use.
    """

    def __init__(
        self,
        n_components: int = 3,
        allocation: str = "validation",
        total_components: int | None = None,
        covariance: str = "auto",
        time_stride: int = 1,
        basis: str = "auto",
        n_basis: int | str = "auto",
        reg_covar: float = 1e-6,
        obs_noise: float = 0.1,
        min_class_size: int = 1,
        max_iter: int = 100,
        n_init: int = 1,
        random_state: int = 0,
        auto_candidates: Sequence[str] = AUTO_STRUCTURES,
        auto_holdout: float = 0.25,
        n_factors: int = 5,
        max_components: int | None = None,
        pooling: str = "shrink",
        pooling_kappa: float | str | None = "auto",
        class_weighting: str = "joint",
        tau: float | str = "auto",
        basis_candidates: Sequence[str] = AUTO_BASES,
    ) -> None:
        self.n_components = n_components
        self.allocation = allocation
        self.total_components = total_components
        self.covariance = covariance
        self.time_stride = time_stride
        self.basis = basis
        self.n_basis = n_basis
        self.reg_covar = reg_covar
        self.obs_noise = obs_noise
        self.min_class_size = min_class_size
        self.max_iter = max_iter
        self.n_init = n_init
        self.random_state = random_state
        self.auto_candidates = auto_candidates
        self.auto_holdout = auto_holdout
        self.n_factors = n_factors
        self.max_components = max_components
        self.pooling = pooling
        self.pooling_kappa = pooling_kappa
        self.class_weighting = class_weighting
        self.tau = tau
        self.basis_candidates = basis_candidates

    _parameter_constraints: ClassVar[dict] = {
        **MIXTURE_CONSTRAINTS,
        **WEIGHTING_CONSTRAINTS,
        "allocation": [StrOptions(ordered(ALLOCATIONS))],
        "total_components": [_AT_LEAST_ONE, None],
        "min_class_size": [_AT_LEAST_ONE],
        "max_components": [_AT_LEAST_ONE, None],
    }
    # every component belongs to one of the classes, whose training frequencies it keeps
    _state_constraints: ClassVar[dict] = {
        **_ConditionedGaussianMixture._state_constraints,
        "component_class_": [Array("i", ("K",), Interval(Integral, 0, None, closed="left"),
                                   below="C")],
        "class_log_prior_": [Array("f", ("C",), LOG_PROBABILITY, any_finite=True)],
    }

    def _validate_params(self) -> None:
        super()._validate_params()
        check_basis(self.basis, self.n_basis, self.time_stride, "ClassGMM",
                    self.basis_candidates)
        if self.allocation == "fixed" and self.total_components is not None:
            log.warning("ClassGMM: total_components=%s is not used with allocation='fixed' "
                        "(n_components=%s per class); set allocation=proportional, bic or "
                        "validation to use it", self.total_components, self.n_components)

    def naive_twin(self, **overrides) -> NaiveGMM:
        """The naive baseline beside this fitted expert, unfitted:
        :meth:`NaiveGMM.matching` (as many components, the same settings)."""
        return NaiveGMM.matching(self, **overrides)

    # -- fitting --------------------------------------------------------------------

    def _fit_one(self, Xc: np.ndarray, k: int, structure: str, seed: int) -> ComponentParams:
        return fit_structure(
            Xc,
            k,
            structure,
            reg_covar=float(self.reg_covar),
            max_iter=int(self.max_iter),
            n_init=int(self.n_init),
            random_state=seed,
            n_factors=int(self.n_factors),
        )

    def _structures(self, kept, groups, coarse, X, xv, sizes, seeds, val_groups, predict,
                    fitted: dict) -> dict:
        """class -> covariance structure: the given one, or (``"auto"``) each class's by
        :func:`~topotorch.selection.mixture.choose_structure` on its validation tracks
        (else a seeded holdout of its training tracks), its fits kept in ``fitted``
        ((class index, structure, k) -> params). Records ``auto_scores_`` and
        ``auto_source_``."""
        self.auto_scores_, self.auto_source_ = {}, {}
        if self.covariance != "auto":
            return {w: self.covariance for w in kept}
        structures, on_holdout = {}, []
        k_default = np.minimum(int(self.n_components), sizes)
        for ci, w in enumerate(kept):
            k_c, seed_c, Xc = int(k_default[ci]), int(seeds[ci]), coarse[groups[w]]
            if sizes[ci] < 2:  # one track: no EM, the pooled covariance
                s, scores, source = "diag", {}, "too_small"
            else:
                cache: dict = {}
                s, scores, source = choose_structure(
                    self.auto_candidates,
                    lambda st, rows, Xc=Xc, k=k_c, sd=seed_c: self._fit_one(
                        Xc if rows is None else Xc[rows], k, st, sd),
                    lambda p, rows, w=w: predict(p, w, xv[val_groups[w]] if rows is None
                                                 else X[groups[w]][rows]),
                    w in val_groups, len(Xc), float(self.auto_holdout), seed_c, cache)
                fitted.update({(ci, st, k_c): p for st, p in cache.items()})
                if w not in val_groups:
                    on_holdout.append(w)
            structures[w], self.auto_scores_[w], self.auto_source_[w] = s, scores, source
        if on_holdout:
            log.info(
                "ClassGMM: %s; covariance='auto' chooses the structure of %d classes on a "
                "seeded %.0f%% holdout of their training tracks: %s",
                "no validation tracks given" if xv is None else "no validation tracks of them",
                len(on_holdout), 100 * float(self.auto_holdout),
                ", ".join(str(w) for w in on_holdout[:10]),
            )
        return structures

    def _counts(self, kept, groups, coarse, xv, t, hs, sizes, seeds, val_groups, structures,
                predict, fitted: dict) -> list[ComponentParams]:
        """Each class's mixture at its count: ``fixed`` / ``proportional`` by rule,
        ``bic`` / ``validation`` greedily under the budget
        (:func:`~topotorch.selection.mixture.allocate_components`) by BIC on the class's
        training tracks, or -2 times how well its mixture predicts its validation tracks
        (per-track scores in nats per coordinate, summed and scaled by the mean number of
        coordinates predicted: nats of the future points, BIC's units). Fits already in
        ``fitted`` are reused. Records ``allocation_source_`` for the greedy ones."""
        def fit(ci, w, k):
            p = fitted.get((ci, structures[w], k))
            return self._fit_one(coarse[groups[w]], k, structures[w], int(seeds[ci])) \
                if p is None else p

        if self.allocation in ("fixed", "proportional"):
            alloc = self._allocate(sizes)
            for ci, w in enumerate(kept):
                if alloc[ci] < int(self.n_components) and self.allocation == "fixed":
                    log.info(
                        "ClassGMM: class %s has %d trajectories, fewer than n_components=%d; "
                        "fitting %d components", w, sizes[ci], self.n_components, alloc[ci],
                    )
            return [fit(ci, w, int(alloc[ci])) for ci, w in enumerate(kept)]
        val = ({w: xv[val_groups[w]] for w in kept if w in val_groups}
               if self.allocation == "validation" else {})
        missing = [w for w in kept if w not in val]
        if self.allocation == "validation" and missing:
            log.info("ClassGMM: allocation='validation': %d classes have no validation "
                     "tracks and are sized by BIC on their training tracks: %s",
                     len(missing), ", ".join(str(w) for w in missing[:10]))
        self.allocation_source_ = {w: "validation" if w in val else "bic" for w in kept}
        n_future = float(np.mean([2 * (t - h) for h in hs]))

        def curve(ci, largest):
            w = kept[ci]
            fits = [fit(ci, w, k) for k in range(1, largest + 1)]
            if w not in val:
                return bic_curve(coarse[groups[w]], fits)
            return [(-2.0 * float(np.sum(predict(p, w, val[w]))) * n_future, p) for p in fits]

        n_classes = len(kept)
        total = (int(self.total_components) if self.total_components
                 else int(self.n_components) * n_classes)
        cap = int(self.max_components) if self.max_components else 2 * int(self.n_components)
        return allocate_components(curve, n_classes, cap, sizes, total)

    def _allocate(self, sizes: np.ndarray) -> np.ndarray:
        n_classes = len(sizes)
        k = int(self.n_components)
        total = int(self.total_components) if self.total_components else k * n_classes
        if total < n_classes and self.allocation != "fixed":
            raise ConfigError(
                f"total_components={total} is below the number of classes ({n_classes}): "
                "every class needs a component"
            )
        if self.allocation == "fixed":
            return np.minimum(k, sizes)
        raw = total * sizes / sizes.sum()
        alloc = np.maximum(1, np.floor(raw)).astype(int)
        rest = raw - np.floor(raw)
        while alloc.sum() < total:
            i = int(np.argmax(np.where(alloc < sizes, rest, -np.inf)))
            if alloc[i] >= sizes[i]:
                break
            alloc[i] += 1
            rest[i] = -1.0
            if (rest < 0).all():
                rest = raw - alloc
        while alloc.sum() > total:  # the floors of 1 overshot: take from the largest
            alloc[int(np.argmax(alloc))] -= 1
        return np.minimum(alloc, sizes)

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
    ) -> ClassGMM:
        """Fit one mixture per class of ``words`` on ``X`` (N, T, 2) metres.

        The arguments are :meth:`LowLevelExpert.fit`'s; ``class_probs_train`` and
        ``horizons_train`` are accepted and ignored (nothing here is scored on the
        training tracks' P(h | p)).

        Parameters
        ----------
        X : ndarray of shape (N, T, 2)
            Training trajectories.
        words : sequence of Word, length N
            Their full words (required: they are the classes); classes are the
            reduced words.
        X_val, words_val : ndarray of shape (M, T, 2) and M words, optional
            Validation tracks. Every choice is made by how well the candidate
            predicts them: the mean log-likelihood of their unobserved points
            given their first t at each of ``horizons_val``
            (:mod:`topotorch.selection`). With ``covariance="auto"``,
            each class's structure is the candidate (fitted on that class's
            training tracks) whose mixture predicts that class's validation
            tracks best; classes without validation tracks (or every class,
            without ``X_val``) fall back to a seeded holdout of their training
            tracks (logged once). ``allocation="validation"`` and
            ``pooling_kappa="auto"`` score each class's validation tracks under
            its own mixture too; the basis is scored under the whole model.
        valid : bool ndarray of shape (N, T), optional
            Accepted for the common interface and ignored: the mixture models
            the whole resampled trajectory, held-at-exit steps included.
        class_probs_val : ndarray of shape (M, H, C), optional
            P(h | p) of each validation track at each of ``horizons_val`` over
            ``candidates``, for the choices scored under the whole model (the
            basis); None: the training class frequencies.
        candidates : sequence of Word, optional
            The words ``class_probs_val`` is over.
        horizons_val : sequence of int, optional
            The observed counts the prediction score conditions on (default
            25, 50 and 75% of T).

        Returns
        -------
        self
            With ``covariance_`` (class -> structure), ``auto_scores_`` (class
            -> {structure: mean prediction score of the class's validation
            tracks, nats per coordinate}) and ``auto_source_`` (class ->
            ``"validation"``, ``"holdout"`` or ``"too_small"``, the data that
            chose it) when ``covariance="auto"``. Pooling: ``pooling_kappa_``
            (None for ``"none"``), ``pooling_scores_`` (kappa -> mean
            validation prediction score; empty unless chosen on validation),
            ``pooling_source_`` (``"validation"``, ``"given"``, ``"default"`` or
            ``"none"``), ``pooled_covariance_`` (2T, 2T) (S_pooled expanded to
            all steps, reg_covar included; None with ``pooling="none"`` when no
            class of one track takes it), ``pooling_basis_`` (what it is
            taken around: ``"components"`` unless no degrees of freedom are
            left; None with the pooled covariance), ``component_n_tracks_``
            (n_k) and ``pooling_weights_`` (w).
            ``basis_matrix_`` (T, n_basis): the basis functions at the T steps
            (None without a basis); ``residual_variance_``: class -> (2T,)
            per-coordinate mean squared residual off the basis reconstruction
            or time-stride interpolation, on the covariances' diagonal (None
            where there is none).
        """
        self._validate_params()
        X = self._check_X(X)
        if words is None:
            raise DataError("ClassGMM: fit needs the words of X (its classes), got None")
        if len(words) != len(X):
            raise DataError(f"{len(words)} words for {len(X)} trajectories")
        xv, wv, _ = check_fit_extras(X, X_val, words_val, valid, "ClassGMM")
        n, t, _ = X.shape
        hs = prediction_horizons(t) if horizons_val is None else sorted(horizons_val)
        if self.basis == "auto" or (self.basis != "none" and self.n_basis == "auto"):
            def score(model) -> float:
                """How well the whole fitted model predicts the validation tracks."""
                return float(np.mean(prediction_scores(model, xv, hs, class_probs_val,
                                                       candidates)))

            has_val = xv is not None and len(xv) > 0
            choose_basis(self, X, lambda m, b, nb: m._fit_basis(X, words, xv, wv, hs, b, nb),
                         score if has_val else None, len(xv) if has_val else 0)
            return self
        return self._fit_basis(X, words, xv, wv, hs, self.basis, self.n_basis)

    def _fit_basis(self, X, words, xv, wv, hs, basis: str, n_basis) -> ClassGMM:
        """The fit of :meth:`fit` (checked inputs) in the trajectory basis given."""
        n, t, _ = X.shape
        kept, groups = group_by_class(words, int(self.min_class_size), "ClassGMM")
        space = _coarse_space(t, self.time_stride, basis, n_basis)
        A2 = space.expand  # time-major (2T, D')
        flat = X.reshape(n, 2 * t)
        coarse = space.encode(X)
        # each class's residual off the expansion (None: exactly zero, nothing to add)
        resid_var = {w: space.residual_variance(flat[groups[w]], coarse[groups[w]])
                     if space.residual else None for w in kept}

        def predict(p: ComponentParams, w: Word, tracks: np.ndarray) -> np.ndarray:
            """Per-track prediction scores of ``tracks`` under class w's mixture ``p``."""
            return _expanded_prediction_scores(p, tracks, A2, resid_var[w],
                                               float(self.obs_noise), hs)

        sizes = np.array([len(groups[w]) for w in kept])
        seeds = np.random.SeedSequence(int(self.random_state)).generate_state(len(kept))
        fitted: dict[tuple[int, str, int], ComponentParams] = {}
        val_groups: dict[Word, list[int]] = {}
        for i, w in enumerate(wv or []):
            val_groups.setdefault(w, []).append(i)
        structures = self._structures(kept, groups, coarse, X, xv, sizes, seeds, val_groups,
                                      predict, fitted)
        fits = self._counts(kept, groups, coarse, xv, t, hs, sizes, seeds, val_groups,
                            structures, predict, fitted)
        means, covs = self._pool(kept, groups, coarse, fits, sizes, space, resid_var, xv,
                                 val_groups, hs)
        comp_class = [np.full(p.n_components, ci) for ci, p in enumerate(fits)]
        log_w = [np.log(p.weights) for p in fits]
        self.classes_ = list(kept)
        self.class_counts_ = {w: len(groups[w]) for w in kept}
        self.class_log_prior_ = np.log(sizes / sizes.sum())
        self.gmms_ = {w: p.gmm for w, p in zip(kept, fits, strict=True)}
        self.covariance_ = structures
        self.n_components_per_class_ = {w: p.n_components for w, p in zip(kept, fits, strict=True)}
        self.component_class_ = np.concatenate(comp_class)
        self.component_log_weights_ = np.concatenate(log_w)
        self.n_components_ = int(len(self.component_class_))
        self.n_fallbacks_ = 0
        # "auto" starts at 1 (joint) until the predictor chooses tau on validation
        self.tau_ = 1.0 if self.tau == "auto" else float(self.tau)
        _record_basis(self, basis, n_basis)
        self._set_components(np.concatenate(means), np.concatenate(covs))
        return self

    def _pool(self, kept, groups, coarse, fits, sizes, space, resid_var, xv, val_groups, hs):
        """Each class's (means, covariances) expanded to all T steps, the covariances
        pooled toward the within-component one at the given kappa, or (``"auto"``) at
        the kappa of :func:`~topotorch.selection.mixture.choose_kappa` by each class's
        validation tracks under its own mixture. The EM fits stay; only each component's
        covariance is shrunk, in the coarse space. Records the pooling state."""
        A2 = space.expand
        n_tracks = np.concatenate([p.weights * sizes[ci] for ci, p in enumerate(fits)])
        singles = [w for ci, w in enumerate(kept) if sizes[ci] < 2]
        if self.pooling == "none" and not singles:  # nothing would read it
            pooled, pool_basis = None, None
        else:
            pooled, pool_basis = pooled_within_covariance(
                [(coarse[groups[w]], p) for w, p in zip(kept, fits, strict=True)],
                float(self.reg_covar))
        if singles:
            log.info("ClassGMM: %d classes of one track: mean = the track, covariance = the "
                     "pooled one: %s", len(singles), ", ".join(str(w) for w in singles[:10]))

        def expand(weights_k):
            means, covs, start = [], [], 0
            for w, p in zip(kept, fits, strict=True):
                own = (p.covs if pooled is None else
                       shrink_covariances(p.covs, pooled, weights_k[start:start + p.n_components]))
                start += p.n_components
                means.append(p.means @ A2.T)
                covs.append(_expanded_covariances(own, A2, resid_var[w]))
            return means, covs

        val_rows = {ci: val_groups[w] for ci, w in enumerate(kept) if w in val_groups}

        def score(weights_k) -> float:
            """Each class's validation tracks predicted by its own shrunk mixture."""
            means, covs = expand(weights_k)
            sc = [mixture_prediction_scores(xv[rows], fits[ci].weights, means[ci], covs[ci],
                                            float(self.obs_noise), hs)
                  for ci, rows in val_rows.items()]
            return float(np.mean(np.concatenate(sc)))

        if self.pooling == "none":
            kappa, scores, source = None, {}, "none"
            weights_k = np.concatenate([np.full(p.n_components, 0.0 if sizes[ci] < 2 else 1.0)
                                        for ci, p in enumerate(fits)])
        else:
            kappa, scores, source = choose_kappa(
                "ClassGMM", self.pooling_kappa, n_tracks, score if val_rows else None,
                sum(len(r) for r in val_rows.values()),
            )
            weights_k = shrinkage_weights(n_tracks, kappa)
        means, covs = expand(weights_k)
        self._set_pooling_state(kappa, scores, source, pool_basis, weights_k, n_tracks,
                                None if pooled is None else A2 @ pooled @ A2.T, space.phi,
                                resid_var)
        return means, covs

    @classmethod
    def from_components(
        cls,
        means: np.ndarray,
        covs: np.ndarray,
        component_class: np.ndarray,
        classes: Sequence[Word],
        log_weights: np.ndarray | None = None,
        class_counts: Sequence[int] | None = None,
        **params,
    ) -> ClassGMM:
        """A fitted ClassGMM from given components (K, T, 2) or (K, 2T) means, (K, 2T, 2T) covs.

        ``log_weights`` are within each class (default uniform);
        ``class_counts`` give the class frequencies (default equal).
        """
        self = cls(**params)
        means = np.asarray(means, dtype=np.float64)
        k = len(means)
        means = means.reshape(k, -1)
        covs = np.asarray(covs, dtype=np.float64)
        if covs.shape != (k, means.shape[1], means.shape[1]):
            raise ValueError(f"covs must have shape {(k, means.shape[1], means.shape[1])}")
        comp = np.asarray(component_class, dtype=np.int64)
        classes = [tuple(w) for w in classes]
        if comp.shape != (k,) or comp.min() < 0 or comp.max() >= len(classes):
            raise ValueError(f"component_class must be (K={k},) ints in [0, {len(classes)})")
        if log_weights is None:
            sizes = np.bincount(comp, minlength=len(classes))
            log_weights = -np.log(sizes[comp])
        counts = np.ones(len(classes)) if class_counts is None else np.asarray(class_counts)
        self.classes_ = classes
        self.class_counts_ = {w: int(c) for w, c in zip(classes, counts, strict=True)}
        self.class_log_prior_ = np.log(counts / counts.sum())
        self.gmms_ = {}
        self.covariance_ = {w: "given" for w in classes}
        self.component_class_ = comp
        self.component_log_weights_ = np.asarray(log_weights, dtype=np.float64)
        self.n_components_ = k
        self.n_fallbacks_ = 0
        self._set_components(means, covs)
        return self

    # -- class probabilities --------------------------------------------------------

    def _component_log_prior(self, class_probs, candidates, shape) -> np.ndarray:
        """Map P(h | p) over candidates onto the modelled classes, then onto components."""
        cls = self.modelled_class_log_probs(class_probs, candidates, shape)
        return cls[..., self.component_class_] + self.component_log_weights_


class NaiveGMM(_ConditionedGaussianMixture):
    """The paper's baseline: one Gaussian mixture over all trajectories, no classes.

    Conditioning is the same as :class:`ClassGMM`'s; ``class_probs`` and
    ``words`` are accepted for the common interface and ignored. Components
    have ``component_class = -1`` and the mixture's ``classes`` is empty.

    ``pooling`` / ``pooling_kappa`` as in :class:`ClassGMM`, with its own
    pooled within-component covariance (every track around the means of the
    one mixture's components, over N - K degrees of freedom) and n_k = weight
    times N; ``"auto"`` chooses kappa from ``POOLING_GRID`` by the mean
    log-likelihood of all validation tracks under the whole mixture (noisy
    model), the baseline's own criterion on the same validation data.

    ``time_stride``, ``basis`` and ``n_basis`` as in :class:`ClassGMM` (the
    residual off the basis reconstruction of all tracks on the diagonal);
    :meth:`matching` copies them, so the baseline is fitted in the same space.

    The defaults are those of ``baseline=naive_gmm``
    (``conf/baseline/naive_gmm.yaml``): ``covariance``, ``basis`` and
    ``n_basis`` ``"auto"``, chosen by how well the baseline predicts the
    validation tracks given to :meth:`fit` (without them: the structure on a
    seeded holdout of the training tracks, and no basis).

    ``n_jobs`` (joblib's count: -1 every core, None one) fits the candidate
    structures of ``covariance="auto"`` in threads, each EM on one BLAS thread: the
    choice and the fit are the same whatever the count.
    """

    def __init__(
        self,
        n_components: int = 3,
        covariance: str = "auto",
        time_stride: int = 1,
        basis: str = "auto",
        n_basis: int | str = "auto",
        reg_covar: float = 1e-6,
        obs_noise: float = 0.1,
        max_iter: int = 100,
        n_init: int = 1,
        random_state: int = 0,
        n_factors: int = 5,
        pooling: str = "shrink",
        pooling_kappa: float | str | None = "auto",
        auto_candidates: Sequence[str] = AUTO_STRUCTURES,
        auto_holdout: float = 0.25,
        basis_candidates: Sequence[str] = AUTO_BASES,
        n_jobs: int | None = -1,
    ) -> None:
        self.n_components = n_components
        self.covariance = covariance
        self.time_stride = time_stride
        self.basis = basis
        self.n_basis = n_basis
        self.reg_covar = reg_covar
        self.obs_noise = obs_noise
        self.max_iter = max_iter
        self.n_init = n_init
        self.random_state = random_state
        self.n_factors = n_factors
        self.pooling = pooling
        self.pooling_kappa = pooling_kappa
        self.auto_candidates = auto_candidates
        self.auto_holdout = auto_holdout
        self.basis_candidates = basis_candidates
        self.n_jobs = n_jobs

    @classmethod
    def matching(cls, class_gmm: ClassGMM, **overrides) -> NaiveGMM:
        """A NaiveGMM with as many components as the fitted ``class_gmm`` and its settings.

        Choices are copied as *settings*: ``covariance``, ``basis``,
        ``n_basis``, ``pooling`` and ``pooling_kappa`` as given to
        ``class_gmm``, so with ``"auto"`` the baseline chooses its own
        structure, basis and kappa on the same validation tracks by its own
        likelihood (rather than inheriting choices tuned for the per-class
        model); a given setting is used by both.
        """
        class_gmm._check_fitted()
        params = dict(
            n_components=class_gmm.n_components_,
            # "auto" stays a setting: the baseline chooses its own structure and basis on
            # the same validation tracks by how well it predicts them
            covariance=class_gmm.covariance,
            time_stride=class_gmm.time_stride,
            basis=class_gmm.basis,
            n_basis=class_gmm.n_basis,
            basis_candidates=class_gmm.basis_candidates,
            auto_candidates=class_gmm.auto_candidates,
            auto_holdout=class_gmm.auto_holdout,
            reg_covar=class_gmm.reg_covar,
            obs_noise=class_gmm.obs_noise,
            max_iter=class_gmm.max_iter,
            n_init=class_gmm.n_init,
            random_state=class_gmm.random_state,
            n_factors=class_gmm.n_factors,
            pooling=class_gmm.pooling,
            pooling_kappa=class_gmm.pooling_kappa,
        )
        params.update(overrides)
        return cls(**params)

    _parameter_constraints: ClassVar[dict] = {**MIXTURE_CONSTRAINTS, "n_jobs": [Integral, None]}

    def _validate_params(self) -> None:
        super()._validate_params()
        check_basis(self.basis, self.n_basis, self.time_stride, "NaiveGMM",
                    self.basis_candidates)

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
    ) -> NaiveGMM:
        """Fit one mixture to all of ``X`` (N, T, 2).

        The arguments are :meth:`LowLevelExpert.fit`'s. ``words``, ``words_val``
        and ``valid`` are accepted and ignored (still checked for shape), and so
        are the class probabilities and their ``candidates`` and
        ``horizons_train`` (the mixture has no classes). ``X_val``
        chooses what is ``"auto"`` (structure, basis, ``pooling_kappa``) by the
        procedure of :meth:`ClassGMM.fit`: how well the mixture predicts the
        validation tracks' unobserved points from their first t, at each t of
        ``horizons_val`` (default 25, 50 and 75% of T).
        Records ``pooling_kappa_``, ``pooling_scores_``, ``pooling_source_``,
        ``pooled_covariance_``, ``pooling_basis_``, ``component_n_tracks_``,
        ``pooling_weights_`` and ``basis_matrix_`` as :meth:`ClassGMM.fit`
        does, and ``residual_variance_`` (2T,) (or None) of all tracks.
        """
        self._validate_params()
        X = self._check_X(X)
        xv, _, _ = check_fit_extras(X, X_val, words_val, valid, "NaiveGMM", need_words=False)
        has_val = xv is not None and len(xv) > 0
        n, t, _ = X.shape
        hs = prediction_horizons(t) if horizons_val is None else sorted(horizons_val)
        if self.basis == "auto" or (self.basis != "none" and self.n_basis == "auto"):
            def score_val(model) -> float:
                return float(np.mean(prediction_scores(model, xv, hs)))

            choose_basis(self, X, lambda m, b, nb: m._fit_basis(X, xv, hs, b, nb),
                         score_val if has_val else None, 0 if xv is None else len(xv))
            return self
        return self._fit_basis(X, xv, hs, self.basis, self.n_basis)

    def chosen_params(self) -> dict:
        """The settings this fit ran at, as ``set_params`` keywords: each ``"auto"``
        (covariance structure, trajectory basis and its size, pooling kappa) replaced by
        the value chosen. A clone with them set fits the same mixture on the same tracks
        without choosing (as ``LassoCV``'s ``alpha_`` refits a plain ``Lasso``)."""
        self._check_fitted()
        params = {"covariance": self.covariance_, "basis": self.basis_}
        if self.basis_ != "none":
            params["n_basis"] = int(self.n_basis_)
        if self.pooling != "none":
            params["pooling_kappa"] = float(self.pooling_kappa_)
        return params

    def _fit_basis(self, X, xv, hs, basis: str, n_basis) -> NaiveGMM:
        """The fit of :meth:`fit` (checked inputs) in the trajectory basis given."""
        has_val = xv is not None and len(xv) > 0
        n, t, _ = X.shape
        space = _coarse_space(t, self.time_stride, basis, n_basis)
        A2 = space.expand
        flat = X.reshape(n, 2 * t)
        coarse = space.encode(X)
        resid_var = space.residual_variance(flat, coarse) if space.residual else None
        k = int(self.n_components)

        def fit_one(structure, Xfit=coarse):
            return fit_structure(
                Xfit, k, structure,
                reg_covar=float(self.reg_covar),
                max_iter=int(self.max_iter),
                n_init=int(self.n_init),
                random_state=int(self.random_state),
                n_factors=int(self.n_factors),
            )

        def predict(p: ComponentParams, tracks: np.ndarray) -> np.ndarray:
            return _expanded_prediction_scores(p, tracks, A2, resid_var,
                                               float(self.obs_noise), hs)

        if self.covariance == "auto":
            cache: dict = {}
            structure, scores, source = choose_structure(
                self.auto_candidates,
                lambda st, rows: fit_one(st) if rows is None else fit_one(st, coarse[rows]),
                lambda p, rows: predict(p, xv if rows is None else X[rows]),
                has_val, n, float(self.auto_holdout), int(self.random_state), cache,
                min_train=k, n_jobs=self.n_jobs)
            log.info("NaiveGMM: covariance=%s chosen by prediction on %s (nats per "
                     "coordinate: %s)", structure, source,
                     ", ".join(f"{c}: {v:.4f}" for c, v in scores.items()) or "no scores")
            p = cache.get(structure) or fit_one(structure)
        else:
            structure, scores, source = self.covariance, {}, "given"
            p = fit_one(structure)
        self.covariance_, self.auto_scores_, self.auto_source_ = structure, scores, source
        covs = self._pool(p, coarse, space, resid_var, xv, hs)
        self.classes_ = []
        self.gmm_: GaussianMixture = p.gmm
        self.component_class_ = np.full(p.n_components, -1)
        self.component_log_weights_ = np.log(p.weights)
        self.n_components_ = int(p.n_components)
        _record_basis(self, basis, n_basis)
        self._set_components(p.means @ A2.T, covs)
        return self

    def _pool(self, p: ComponentParams, coarse, space, resid_var, xv, hs) -> np.ndarray:
        """The mixture's covariances expanded to all T steps, pooled toward its
        within-component one at the given kappa or (``"auto"``) at the kappa of
        :func:`~topotorch.selection.mixture.choose_kappa` by all validation tracks under
        the whole mixture. Records the pooling state."""
        A2, n = space.expand, len(coarse)
        pooled, pool_basis = pooled_within_covariance([(coarse, p)], float(self.reg_covar))
        n_tracks = p.weights * n

        def expand(weights_k):
            return _expanded_covariances(shrink_covariances(p.covs, pooled, weights_k), A2,
                                         resid_var)

        def score(weights_k) -> float:
            return float(np.mean(mixture_prediction_scores(
                xv, p.weights, p.means @ A2.T, expand(weights_k), float(self.obs_noise), hs)))

        if self.pooling == "none":
            kappa, scores, source = None, {}, "none"
            weights_k = np.full(p.n_components, 0.0 if n < 2 else 1.0)
        else:
            kappa, scores, source = choose_kappa(
                "NaiveGMM", self.pooling_kappa, n_tracks,
                score if xv is not None and len(xv) else None, 0 if xv is None else len(xv),
            )
            weights_k = shrinkage_weights(n_tracks, kappa)
        covs = expand(weights_k)
        self._set_pooling_state(kappa, scores, source, pool_basis, weights_k, n_tracks,
                                A2 @ pooled @ A2.T, space.phi, resid_var)
        return covs

    def _component_log_prior(self, class_probs, candidates, shape) -> np.ndarray:
        return np.broadcast_to(self.component_log_weights_, (*shape, self.n_components_))
