"""Per-class mixtures MAP-adapted from one shared fit (a GMM-UBM, Reynolds et al. 2000).

One Gaussian mixture of K components is fitted to every training track, whatever
its class (the *shared* fit: a :class:`~topotorch.lowlevel.gmm.NaiveGMM`). Each
class h then gets its own K components, adapted from the shared ones by one or
more MAP steps with a relevance factor r (in tracks):

- the responsibilities gamma_ik of the class's tracks under the (current) class
  mixture give n_k = sum_i gamma_ik and E_k = sum_i gamma_ik x_i / n_k;
- with alpha_k = n_k / (n_k + r), the class's mean is alpha_k E_k + (1 - alpha_k) mu_k
  (a normal prior of r tracks around the shared mean), and its weights are
  (n_k + r w_k) / (N_h + r) (a Dirichlet prior of r tracks around the shared weights);
- covariances stay the shared fit's, which every track helped estimate.

The limits are exact: r = inf gives every class the shared components and
weights, so the mixture over classes is the shared fit itself (the naive GMM,
whatever P(h | p)); r = 0 with enough steps is EM of each class's means and
weights (the shared covariances held) started from the shared fit. In between,
a class moves the components toward its own tracks as far as it has tracks to
move them with: the class changes the components themselves, not only their
weights, without splitting the data that the covariances are estimated from.

Components are only copied where a class has tracks: class h gets its own copy
of component k when it holds at least ``min_tracks`` of h's tracks; every other
component stays in one *pool* shared by all classes, whose prior weight given
P(h | p) is sum_h P(h | p) w_hk. The mixture is the same as with every class
holding all K components (its pooled ones are unmoved by the data, up to
``min_tracks``), at a cost that grows with the data, not with classes times K.
With r = inf nothing is copied: the pool is the shared fit, exactly.

r is chosen by how well the expert predicts: the mean log-likelihood of the
unobserved points given the observed ones
(:func:`~topotorch.selection.prediction_scores`), with the class
probabilities the caller gives (the predictor passes its high level's
P(h | p) at each horizon). The validation tracks are scored, and every
training track too, held out of one of ``relevance_folds`` refits of the
shared fit; r and the covariance relevance are chosen by coordinate ascent.
A class's covariance is estimated in the shared fit's own space (its
trajectory basis), as the shared covariance is.
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Sequence
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
from joblib import Parallel, delayed
from scipy.linalg import solve_triangular
from scipy.special import logsumexp
from sklearn.base import clone
from sklearn.model_selection import KFold
from sklearn.utils._param_validation import Interval, StrOptions

from topotorch._params import ListOf
from topotorch.distributions import blas_threads
from topotorch.distributions.conditioning import noisy_cholesky
from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel._gaussian_mixture import _ConditionedGaussianMixture
from topotorch.lowlevel.base import check_fit_extras, group_by_class
from topotorch.lowlevel.gmm import NaiveGMM, _coarse_space
from topotorch.selection import prediction_horizons
from topotorch.selection.relevance import choose_relevances
from topotorch.topology.words import Word, reduce

__all__ = ["RELEVANCE_GRID", "AdaptedGMM"]

log = logging.getLogger(__name__)

# relevance factors (tracks) ``relevance="auto"`` chooses from: inf is the shared fit
RELEVANCE_GRID = (0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, math.inf)
# adapted weights are floored here so that no log weight is -inf
_WEIGHT_FLOOR = 1e-12
# a component with less of a class's tracks than this has no data of it: it stays shared
_MIN_MASS = 1e-8

# a relevance factor: a number of tracks >= 0, inf (the shared fit) included
_RELEVANCE = Interval(Real, 0, None, closed="both")


class AdaptedGMM(_ConditionedGaussianMixture):
    """Per-class mixtures MAP-adapted from one shared Gaussian mixture.

    The library's GMM expert, ``lowlevel=gmm`` (``conf/lowlevel/gmm.yaml``; its
    former name ``lowlevel=adapted`` is an alias): a family that runs from each
    class's own adaptation (relevance 0) to the shared fit, the naive GMM
    (relevance inf), the relevances chosen on validation.

    Parameters
    ----------
    shared : NaiveGMM or None, default None
        The shared fit, unfitted (None: ``NaiveGMM()``): its structure, trajectory
        basis, pooling, noise and seed, chosen or given as the naive GMM's are, so
        that the shared fit is the library's naive GMM and ours differs from it
        only by what the classes adapt. Its ``n_components`` is replaced by K
        (below); ``obs_noise``, ``reg_covar`` and ``random_state`` are the whole
        expert's. In a config it is the nested node ``lowlevel.shared``, and the
        naive baseline beside this expert is that node (:meth:`naive_twin`).
    n_components : int, default 3
        Components per class of the paper's budget: the shared fit has
        ``n_components`` times the number of classes (the paper's naive GMM),
        at most one per ``tracks_per_component`` tracks, unless
        ``shared_components`` is given.
    shared_components : int or None, default None
        K, the shared fit's components (every class has K adapted ones).
    relevance : float or "auto", default "auto"
        r in tracks (``inf``: the shared fit; 0: the class's own EM).
        ``"auto"``: chosen from ``relevance_grid`` by the validation tracks'
        prediction score; without validation tracks, 10.
    covariance_relevance : float or "auto", default "auto"
        r for the covariances: each class's scatter around its adapted means,
        shrunk toward the shared covariance by n_k / (n_k + r) (``inf``: the
        shared covariances). ``"auto"``: chosen after ``relevance``, by the
        same score; without validation tracks, inf.
    relevance_grid : sequence of float
        The candidates of both ``"auto"`` relevances.
    n_adapt_iter : int, default 1
        MAP steps (the classic GMM-UBM takes one).
    relevance_folds : int, default 5
        The ``"auto"`` relevances are scored on the validation tracks and on
        every training track too, each held out of one of this many folds
        (the shared fit refitted without the fold at its chosen settings, and
        adapted from the rest): a few dozen validation tracks cannot tell a
        relevance that pays from noise. Below 2: the validation tracks only.
    min_class_size : int, default 1
        Smaller classes are skipped (their tracks still shape the shared fit).
    tracks_per_component : int, default 10
        The shared fit has at most one component per this many training tracks
        (the paper's budget of 3 per class is more than the data can hold in
        a scene of many classes and few tracks).
    min_tracks : float, default 0.5
        A class gets its own copy of a component holding at least this many
        of its tracks; the rest stay in the pool.
    n_jobs : int or None, default -1
        Threads for the held-out refits of the shared fit (joblib's count: -1 every
        core, None one; never more than one a fold). Each refit's EM runs on one BLAS
        thread, so the result is the same whatever the count.

    Attributes
    ----------
    shared_ : NaiveGMM
        The shared fit.
    relevance_ : float
        r in use. ``relevance_scores_`` maps each candidate to its validation
        score and ``relevance_source_`` says what chose it.
    relevance_folds_ : int
        The folds the relevances were scored on (0: the validation tracks only).
    class_n_tracks_ : ndarray of shape (C, K)
        n_k of each class's last MAP step.

    Notes
    -----
    The class weights are ``joint`` (P(h | p) P(Y | h), :mod:`topotorch.lowlevel.weighting`):
    the pooled components belong to no one class.
    """

    def __init__(
        self,
        shared: NaiveGMM | None = None,
        n_components: int = 3,
        shared_components: int | None = None,
        relevance: float | str = "auto",
        covariance_relevance: float | str = "auto",
        relevance_grid: Sequence[float] = RELEVANCE_GRID,
        n_adapt_iter: int = 1,
        relevance_folds: int = 5,
        min_class_size: int = 1,
        tracks_per_component: int = 10,
        min_tracks: float = 0.5,
        n_jobs: int | None = -1,
    ) -> None:
        self.shared = shared
        self.n_components = n_components
        self.shared_components = shared_components
        self.relevance = relevance
        self.covariance_relevance = covariance_relevance
        self.relevance_grid = relevance_grid
        self.n_adapt_iter = n_adapt_iter
        self.relevance_folds = relevance_folds
        self.min_class_size = min_class_size
        self.tracks_per_component = tracks_per_component
        self.min_tracks = min_tracks
        self.n_jobs = n_jobs

    # the relevance folds score held-out training tracks under their own P(h | p)
    reads_training_class_probs: ClassVar[bool] = True

    # ------------------------------------------------------------------ settings
    _parameter_constraints: ClassVar[dict] = {
        "shared": [NaiveGMM, None],
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "shared_components": [Interval(Integral, 1, None, closed="left"), None],
        "relevance": [StrOptions({"auto"}), _RELEVANCE],
        "covariance_relevance": [StrOptions({"auto"}), _RELEVANCE],
        "relevance_grid": [ListOf(_RELEVANCE)],
        "n_adapt_iter": [Interval(Integral, 1, None, closed="left")],
        "relevance_folds": [Interval(Integral, 0, None, closed="left")],
        "min_class_size": [Interval(Integral, 1, None, closed="left")],
        "tracks_per_component": [Interval(Integral, 1, None, closed="left")],
        "min_tracks": [Interval(Real, 0, None, closed="neither")],
        "n_jobs": [Integral, None],
    }

    def _validate_params(self) -> None:
        super()._validate_params()
        self._shared_settings()._validate_params()

    def _shared_settings(self) -> NaiveGMM:
        """The shared fit's estimator as given (not a copy: read, never fitted)."""
        return NaiveGMM() if self.shared is None else self.shared

    @property
    def obs_noise(self) -> float:
        """sigma^2 (m^2) of the observations: the shared fit's, in every conditioning."""
        return self._shared_settings().obs_noise

    def shared_model(self, n_components: int | None = None, **overrides) -> NaiveGMM:
        """The shared fit's NaiveGMM (unfitted): a clone of ``shared`` with
        ``n_components`` (default: the fitted K) and ``overrides`` set."""
        k = n_components if n_components is not None else getattr(self, "shared_components_",
                                                                   None)
        if k is None:
            raise ConfigError("AdaptedGMM.shared_model: give n_components or fit first")
        return clone(self._shared_settings()).set_params(n_components=int(k), **overrides)

    def naive_twin(self, **overrides) -> NaiveGMM:
        """The naive baseline beside this fitted expert: its shared fit, which
        ``relevance=inf`` reproduces. That very fit (a copy of ``shared_``) when
        ``overrides`` leave its settings as they are, since the baseline would be fitted
        on the same tracks with the same settings and seed; else unfitted."""
        twin = self.shared_model(**overrides)
        fitted = getattr(self, "shared_", None)
        if fitted is not None and fitted.get_params() == twin.get_params():
            return copy.deepcopy(fitted)
        return twin

    def chosen_params(self) -> dict:
        """The settings this fit ran at, as ``set_params`` keywords: the relevances
        chosen, K, and the shared fit's node with its own choices given
        (:meth:`NaiveGMM.chosen_params`). A clone with them set fits the same expert on
        the same tracks without choosing anything (no search, no held-out refits)."""
        self._check_fitted()
        shared = clone(self._shared_settings()).set_params(**self.shared_.chosen_params())
        return {"shared": shared, "shared_components": self.shared_components_,
                "relevance": self.relevance_, "covariance_relevance": self.covariance_relevance_}

    # ------------------------------------------------------------------ fitting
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
    ) -> AdaptedGMM:
        """Fit the shared mixture on all of ``X`` (N, T, 2), adapt it to each class.

        The arguments are :meth:`LowLevelExpert.fit`'s.

        Parameters
        ----------
        X, words
            Training tracks and their full words (required: they are the classes).
        X_val, words_val
            Validation tracks: the shared fit's own choices use them, and
            ``relevance="auto"`` is chosen by their prediction score.
        valid
            Accepted for the common interface and ignored.
        class_probs_val : ndarray of shape (M, H, C), optional
            P(h | p) of each validation track at each of ``horizons_val``
            over ``candidates`` (the predictor passes its high level's);
            None: the training class frequencies.
        candidates : sequence of Word, optional
            The words ``class_probs_val`` is over.
        horizons_val : sequence of int, optional
            The observed counts the prediction score conditions on (default
            25, 50 and 75% of T).
        class_probs_train : ndarray of shape (N, H, C), optional
            P(h | p) of each training track at each of ``horizons_val`` over
            ``candidates``, for the folds of ``relevance_folds``; None: the
            training class frequencies.
        horizons_train : sequence of int, optional
            The horizons of ``class_probs_train``: those of ``horizons_val``
            (:meth:`~LowLevelExpert.training_horizons`), else a DataError.

        Returns
        -------
        self
        """
        self._validate_params()
        X = self._check_X(X)
        if words is None:
            raise DataError("AdaptedGMM: fit needs the words of X (its classes), got None")
        if len(words) != len(X):
            raise DataError(f"AdaptedGMM: {len(words)} words for {len(X)} trajectories")
        xv, _, _ = check_fit_extras(X, X_val, words_val, valid, "AdaptedGMM", need_words=False)
        n, t, _ = X.shape
        kept, groups = group_by_class(words, int(self.min_class_size), "AdaptedGMM")
        if self.shared_components:
            k = int(self.shared_components)
        else:
            k = min(int(self.n_components) * len(kept), n // int(self.tracks_per_component))
        k = max(1, min(k, n))
        shared = self.shared_model(k).fit(X, X_val=X_val, horizons_val=horizons_val)
        self.classes_ = list(kept)
        self.class_counts_ = {w: len(groups[w]) for w in kept}
        adapt = self._start_adaptation(shared, X, [np.asarray(groups[w]) for w in kept])

        hs = prediction_horizons(t) if horizons_val is None else list(horizons_val)
        if horizons_train is not None and [int(h) for h in horizons_train] != hs:
            raise DataError(f"AdaptedGMM: horizons_train {list(horizons_train)} must be the "
                            f"validation horizons {hs}, where it reads class_probs_train")
        autos = [key for key in ("relevance", "covariance_relevance")
                 if getattr(self, key) == "auto"]
        folds = self._held_out_folds(X, groups, class_probs_train, hs) if autos else []
        self.relevance_folds_ = len(folds)
        r, r_cov = choose_relevances(self, autos, adapt, folds, xv, hs, class_probs_val,
                                     candidates)
        adapt(r, r_cov)
        del self._shared_factors  # fit-time only: never written to a model file
        return self

    def _start_adaptation(self, shared: NaiveGMM, X: np.ndarray, rows: list[np.ndarray]):
        """Take on ``shared`` (fitted) as the shared fit and the class tracks ``rows``
        (indices into ``X``, in ``classes_`` order; a class may have none). Returns
        ``adapt(r, r_cov)``, which puts the expert in the adapted state of those
        relevances (the class scatters kept while r stays)."""
        n, t, _ = X.shape
        self.shared_, self.shared_components_ = shared, int(shared.n_components_)
        self._shared_factors = None
        flat = X.reshape(n, 2 * t)
        sizes = np.array([len(r) for r in rows], dtype=np.float64)
        with np.errstate(divide="ignore"):  # a class without tracks (a fold's) has no prior mass
            self.class_log_prior_ = np.log(sizes / sizes.sum())
        self.n_fallbacks_ = 0
        k = self.shared_components_
        # the responsibilities of the first step are the shared fit's, whatever r is
        first = self._class_statistics(flat, rows, shared.means_[None].repeat(len(rows), 0),
                                       np.broadcast_to(shared.component_log_weights_,
                                                       (len(rows), k)))
        state, within = {}, {}

        def adapt(r: float, r_cov: float) -> None:
            if state.get("r") != float(r):
                means, log_w, stats = self._adapt(float(r), flat, rows, first)
                state.clear()
                state.update(r=float(r), means=means, log_w=log_w, nk=stats[0], stats=stats)
            covs = None
            if not math.isinf(r_cov):
                if "scatters" not in state:  # one scatter per class around its adapted means
                    if within.get("stats") is not state["stats"]:
                        # with one MAP step the statistics are the first step's for every r
                        within.clear()
                        within.update(self._within_scatters(flat, rows, state["stats"]),
                                      stats=state["stats"])
                    state["scatters"] = self._scatters_around(within, state["means"])
                covs = self._adapted_covariances(float(r_cov), state["scatters"], state["nk"])
            self.relevance_, self.class_n_tracks_ = float(r), state["nk"]
            self.covariance_relevance_ = float(r_cov)
            self._set_adapted(state["means"], state["log_w"], covs, state["nk"])

        return adapt

    def _held_out_folds(self, X: np.ndarray, groups: dict, class_probs: np.ndarray | None,
                        horizons: Sequence[int]) -> list[tuple]:
        """The cross-validation folds of the relevance choice: per fold,
        ``(expert, X_out, class_probs_out, adapt)``, the expert adapted from a shared
        fit refitted without the fold's tracks ``X_out`` (the shared fit's chosen basis,
        structure, components and pooling held), so that every training track scores
        the relevances as a validation track does. Empty when ``relevance_folds`` is
        below 2 or there are too few tracks for it."""
        n_folds, n = int(self.relevance_folds), len(X)
        if n_folds < 2 or n < 2 * n_folds or n // n_folds < self.shared_components_:
            return []
        if class_probs is not None and np.shape(class_probs)[:2] != (n, len(horizons)):
            raise DataError(f"AdaptedGMM: class_probs_train must have shape (N={n}, "
                            f"H={len(horizons)}, C), got {np.shape(class_probs)}")
        fixed = self.shared_.chosen_params()
        label = np.full(n, -1)
        for ci, w in enumerate(self.classes_):
            label[np.asarray(groups[w])] = ci
        folds = []
        split = KFold(n_folds, shuffle=True, random_state=int(self._shared_settings().random_state))
        parts = list(split.split(np.arange(n)))
        # the refits are independent EMs of seconds each: threads, each EM on one BLAS
        # thread (set here, around them all, so that no thread's exit restores more)
        with blas_threads(1):
            refits = Parallel(n_jobs=self.n_jobs, prefer="threads")(
                delayed(self.shared_model(self.shared_components_, **fixed).fit)(X[fit_idx])
                for fit_idx, _ in parts)
        for (fit_idx, out_idx), shared in zip(parts, refits, strict=True):
            fold = clone(self)
            fold.classes_ = list(self.classes_)
            lab = label[fit_idx]
            adapt = fold._start_adaptation(
                shared, X[fit_idx], [np.flatnonzero(lab == ci) for ci in range(len(self.classes_))])
            probs = None if class_probs is None else np.asarray(class_probs)[out_idx]
            folds.append((fold, X[out_idx], probs, adapt))
        log.info("AdaptedGMM: the relevances are also scored on %d training tracks, each held "
                 "out of one of %d shared fits refitted without it", n, n_folds)
        return folds

    def _class_statistics(self, flat, rows, means, log_w):
        """Per class (C, K) n_k, (C, K, D) sums of responsibility-weighted tracks and the
        responsibilities themselves (a list of (N_c, K)), under each class's mixture
        (``means`` (C, K, D), ``log_w`` (C, K)) with the shared covariances."""
        chol = self.shared_.chol_
        c, k, d = means.shape
        nk = np.zeros((c, k))
        sx = np.zeros((c, k, d))
        resps = []
        for ci, idx in enumerate(rows):
            x = flat[idx]
            ll = np.empty((len(idx), k))
            for j in range(k):
                z = solve_triangular(chol[j], (x - means[ci, j]).T, lower=True,
                                     check_finite=False)
                ll[:, j] = -0.5 * (z**2).sum(0) - self.shared_._logdet_cum[j, -1]
            a = ll + log_w[ci][None]
            resp = np.exp(a - logsumexp(a, axis=1, keepdims=True))
            nk[ci] = resp.sum(0)
            sx[ci] = resp.T @ x
            resps.append(resp)
        return nk, sx, resps

    def _adapt(self, r: float, flat, rows, first):
        """(means (C, K, D), log weights (C, K), statistics) after ``n_adapt_iter`` MAP
        steps with relevance ``r``, the first from the shared responsibilities ``first``;
        the statistics (:meth:`_class_statistics`) are those of the last step, ``first``
        itself after one."""
        mu0 = self.shared_.means_
        w0 = np.exp(self.shared_.component_log_weights_)
        stats = first
        means = log_w = None  # set by the first step, read by the next ones
        for step in range(int(self.n_adapt_iter)):
            if step:
                stats = self._class_statistics(flat, rows, means, log_w)
            nk, sx, _ = stats
            has = nk > _MIN_MASS
            with np.errstate(invalid="ignore", divide="ignore"):
                alpha = np.where(has, nk / (nk + r), 0.0) if math.isfinite(r) else \
                    np.zeros_like(nk)
                mean_k = np.where(has[..., None], sx / np.maximum(nk, _MIN_MASS)[..., None],
                                  mu0[None])
            means = alpha[..., None] * mean_k + (1.0 - alpha[..., None]) * mu0[None]
            # the weights' MAP under a Dirichlet prior of strength r w_k: (n_k + r w_k) / (N + r)
            size = nk.sum(1, keepdims=True)
            some = size > _MIN_MASS  # a class without tracks (a fold's) keeps the shared weights
            with np.errstate(invalid="ignore", divide="ignore"):
                a_w = np.where(some, size / (size + r), 0.0) if math.isfinite(r) else \
                    np.zeros_like(size)
                own_w = np.where(some, nk / np.where(some, size, 1.0), 0.0)
            w = a_w * own_w + (1.0 - a_w) * w0[None]
            w = np.maximum(w / w.sum(1, keepdims=True), _WEIGHT_FLOOR)
            log_w = np.log(w / w.sum(1, keepdims=True))
        return means, log_w, stats

    def _own_copies(self, nk: np.ndarray) -> np.ndarray:
        """(C, K) bool: where a class holds its own copy of a component (at least
        ``min_tracks`` of its tracks)."""
        return nk >= float(self.min_tracks)

    def _within_scatters(self, flat, rows, stats) -> dict:
        """What every r's class scatters share, from a MAP step's ``stats``: each
        copy's scatter around its own responsibility-weighted mean E, and E. The copies
        are the (class, component) pairs of :meth:`_own_copies`, in class-major order.
        Scatters are taken in the shared fit's own space (its trajectory basis or time
        stride) and expanded to all T steps as its covariances are, with its residual
        variance off that space (reg_covar on the coarse diagonal): a class's few dozen
        tracks then estimate the covariance of a few basis weights, not of every
        coordinate of every step."""
        nk, sx, resps = stats
        shared = self.shared_
        t = flat.shape[1] // 2
        space = _coarse_space(t, shared.time_stride, shared.basis_, shared.n_basis_ or 10)
        cls, comp = np.nonzero(self._own_copies(nk))
        own_means = sx[cls, comp] / nk[cls, comp][:, None]
        coarse_means = space.encode(own_means.reshape(-1, t, 2))
        coarse = space.encode(flat.reshape(-1, t, 2))
        reg = float(shared.reg_covar) * np.eye(coarse.shape[1])
        resid = shared.residual_variance_
        base = np.empty((len(cls), flat.shape[1], flat.shape[1]))
        for p, (ci, j) in enumerate(zip(cls, comp, strict=True)):
            diff = coarse[rows[ci]] - coarse_means[p]
            base[p] = space.expand @ ((resps[ci][:, j, None] * diff).T @ diff / nk[ci, j]
                                      + reg) @ space.expand.T
            if resid is not None:
                base[p] += np.diag(resid)
        return {"base": base, "coarse_means": coarse_means, "space": space,
                "copies": (cls, comp)}

    @staticmethod
    def _scatters_around(within: dict, means: np.ndarray) -> np.ndarray:
        """(P, D, D) each copy's scatter around its adapted mean m: the scatter around
        its own weighted mean E plus (E - m)(E - m)^T, in the shared fit's space."""
        cls, comp = within["copies"]
        space, t = within["space"], means.shape[-1] // 2
        d = within["coarse_means"] - space.encode(means[cls, comp].reshape(-1, t, 2))
        u = d @ space.expand.T  # (P, D)
        return within["base"] + u[:, :, None] * u[:, None, :]

    def _adapted_covariances(self, r_cov: float, scatters: np.ndarray, nk: np.ndarray
                             ) -> np.ndarray | None:
        """(P, D, D): the copies' ``scatters`` shrunk toward the shared covariance by
        n_k / (n_k + r_cov); None for ``r_cov = inf`` (the shared covariances)."""
        if math.isinf(r_cov):
            return None
        cls, comp = np.nonzero(self._own_copies(nk))
        n = nk[cls, comp]
        a = (n / (n + r_cov) if r_cov > 0 else np.ones_like(n))[:, None, None]
        return a * scatters + (1.0 - a) * self.shared_.covariances_[comp]

    def _set_adapted(self, means: np.ndarray, log_w: np.ndarray, covs: np.ndarray | None,
                     nk: np.ndarray) -> None:
        """The engine's arrays: the classes' own copies (where ``nk`` (C, K) holds at least
        ``min_tracks``, in class order), then the pool of the shared components the
        classes did not copy. ``covs`` (P, D, D) of the copies (:meth:`_within_scatters`'
        order), or None for the shared ones."""
        c, k, d = means.shape
        own = self._own_copies(nk)
        if math.isinf(self.relevance_) and (covs is None):
            own[:] = False  # nothing moves: the pool is the shared fit
        cls, comp = np.nonzero(own)  # class-major order
        pool = np.flatnonzero(~own.all(0))
        shared = self.shared_
        if getattr(self, "_shared_factors", None) is None:
            chol = noisy_cholesky(shared.covariances_, float(self.obs_noise))
            # a copy with the shared covariance whitens with its shared component's factor
            groups = np.zeros(len(chol), dtype=np.int64)
            for g, rows in enumerate(shared._shared_factor_rows()):
                groups[rows] = g
            self._shared_factors = (chol, groups)
        chol_s, shared_groups = self._shared_factors
        all_means = np.concatenate([means[cls, comp], shared.means_[pool]])
        own_groups = (shared_groups[comp] if covs is None
                      else len(chol_s) + np.arange(len(cls)))
        groups = np.concatenate([own_groups, shared_groups[pool]])
        if covs is None:
            all_covs = np.concatenate([shared.covariances_[comp], shared.covariances_[pool]])
            chol = np.concatenate([chol_s[comp], chol_s[pool]])
        else:
            chol_o = noisy_cholesky(covs, float(self.obs_noise)) if len(cls) else covs
            all_covs = np.concatenate([covs, shared.covariances_[pool]])
            chol = np.concatenate([chol_o, chol_s[pool]])
        self.component_class_ = np.concatenate([cls, np.full(len(pool), -1)]).astype(np.int64)
        self.component_log_weights_ = np.concatenate([log_w[cls, comp], np.zeros(len(pool))])
        # log w_hk of each pooled component in each class (-inf where the class has its copy)
        self.pool_log_weights_ = np.where(own[:, pool], -np.inf, log_w[:, pool])
        self.pool_components_ = pool
        self.n_components_ = int(len(all_means))
        self.n_components_per_class_ = {w: int(own[i].sum() + (~own[i, pool]).sum())
                                        for i, w in enumerate(self.classes_)}
        self._set_components(all_means, np.ascontiguousarray(all_covs), chol, groups)

    # ------------------------------------------------------------------ classes
    def _component_log_prior(self, class_probs, candidates, shape) -> np.ndarray:
        cls = self.modelled_class_log_probs(class_probs, candidates, shape)  # (..., C)
        own = self.component_class_ >= 0
        out = np.empty((*cls.shape[:-1], len(self.component_class_)))
        out[..., own] = cls[..., self.component_class_[own]] + self.component_log_weights_[own]
        if (~own).any():  # a pooled component: sum_h P(h | p) w_hk
            out[..., ~own] = logsumexp(cls[..., :, None] + self.pool_log_weights_, axis=-2)
        return out

    def score_samples(self, X: np.ndarray, words: Sequence[Word] | None = None) -> np.ndarray:
        """(N,) log density of whole trajectories; with ``words``, each under its own class's
        mixture (its copies and the pool, with its weights)."""
        if words is None:
            return super().score_samples(X)
        index = {w: i for i, w in enumerate(self.classes_)}
        rows = np.array([index.get(reduce(w), -1) for w in words])
        probs = np.zeros((len(rows), len(self.classes_)))
        probs[np.flatnonzero(rows >= 0), rows[rows >= 0]] = 1.0
        X = self._check_X(X)
        loglik = self.prefix_log_likelihoods(X, [self.n_steps_])
        with np.errstate(divide="ignore"):
            a = self._component_log_prior(probs[:, None], None, (len(rows), 1)) + loglik
        out = logsumexp(a[:, 0], axis=-1)
        return np.where(rows >= 0, out, -np.inf)
