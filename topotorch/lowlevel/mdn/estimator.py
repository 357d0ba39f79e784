"""ClassConditionedMDN: one network, a class embedding, K structured Gaussians per class.

Each class has K Gaussian components over the whole flattened trajectory
(:class:`~topotorch.lowlevel.mdn.network.MDNNetwork`): a mean trajectory and
a within-class weight per component (a per-class table), and a covariance
W W^T + diag(d) whose loadings W live in a smooth temporal basis
(:func:`topotorch.lowlevel.basis.basis_matrix`; by default ``rank = 2 n_basis``,
a full Gaussian over the basis weights) and come, with d, from one network
over class embeddings that every class shares.

Fitting starts from the data: each class's training tracks are split by
k-means into K clusters, and each component starts at its cluster's share,
mean and residual principal directions in basis coordinates (the hard-EM
solution of this structure). Lightning then trains the network on the exact
log-likelihood of whole training trajectories under their class's mixture
(``objective="joint"``; ``noise_in_fit`` adds sigma^2 I) or on the exact
predictive density of the future given a noisy prefix
(``objective="conditional"``). The validation split chooses the epoch:
by default (``monitor="ade"``) the one whose posterior gives the validation
tracks the lowest ADE over horizons at 10..90% of T, the start included, so
training is kept only where it predicts better than the start
(``monitor="nll"``: the training loss on validation).

A query is then conditioned on its observed points *exactly*, as the
per-class GMM is: with observations y_o = x_o + e, e ~ N(0, sigma^2 I), each
component's future follows

    E[x_u | y_o] = mu_u + Sigma_uo (Sigma_oo + sigma^2 I)^-1 (y_o - mu_o),

its observed steps report the posterior of the noise-free positions (which
reproduces the observations up to the noise), and the component weights
combine P(h | p), the within-class weights and the exact marginal likelihood
N(y_o | mu_o, Sigma_oo + sigma^2 I) by the expert's ``class_weighting``
(:mod:`topotorch.lowlevel.weighting`, shared with ClassGMM). The
conditioning is ClassGMM's all-horizon engine, in float64 through Cholesky
factors: after training, the network's components (means and dense
covariances W W^T + diag(d), float64, metres) become a
:meth:`ClassGMM.from_components <topotorch.lowlevel.gmm.ClassGMM.from_components>`
that every prediction goes through. So the MDN supports everything the
evaluation and the online predictor call (``posterior``, ``posterior_grid``,
``iter_posterior_grid``, ``future_scale_tril`` for coherent samples,
``future_log_likelihood`` for tempering); its ``tracker()`` is the default one,
which asks ``posterior`` on the whole prefix.

The prefix is not a network input: the components are a prior over whole
trajectories, and the observed points enter by conditioning. (A prior that
already depended on the prefix would count it twice, and its marginal
likelihood would no longer be evidence for the class.)
"""

from __future__ import annotations

import copy
import functools
import inspect
import logging
import math
import os
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, EarlyStopping
from sklearn.cluster import KMeans
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from topotorch._lightning import FitResult, LogScore, fit_system, isolate_rng, torch_threads
from topotorch._params import SEED, ListOf, ordered
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.io import load_component, save_component
from topotorch.lowlevel.base import LowLevelExpert, check_fit_extras, group_by_class
from topotorch.lowlevel.basis import MIN_BASIS, basis_matrix
from topotorch.lowlevel.gmm import WEIGHTING_CONSTRAINTS, ClassGMM
from topotorch.lowlevel.mdn.data import MDNDataModule
from topotorch.lowlevel.mdn.network import MDNNetwork, lowrank_log_prob
from topotorch.lowlevel.mdn.system import OBJECTIVES, MDNSystem
from topotorch.lowlevel.mixture import GridPosterior, TrajectoryMixture
from topotorch.topology.words import Word, reduce

__all__ = ["FORMAT", "FORMAT_VERSION", "ClassConditionedMDN"]

log = logging.getLogger("topotorch.lowlevel.mdn")

FORMAT = "topotorch.ClassConditionedMDN"
# 2: structured whole-trajectory components conditioned exactly (1: per-step MDN)
FORMAT_VERSION = 2
# horizons drawn per validation track by the conditional objective
VAL_HORIZONS = 4
# fractions of T at which monitor="ade" scores the validation tracks
VAL_FRACTIONS = (0.1, 0.25, 0.5, 0.75, 0.9)
MONITORS = ("ade", "nll")

_AT_LEAST_ONE = Interval(Integral, 1, None, closed="left")
_POSITIVE = Interval(Real, 0, None, closed="neither")


class ClassConditionedMDN(LowLevelExpert):
    """Mixture density network with K structured Gaussian components per homotopy class.

    Parameters
    ----------
    n_components : int
        K, components per class.
    rank : int or None
        r, correlated modes per component (the low-rank part of its
        covariance, capped at 2 ``n_basis``); None: 2 ``n_basis``, a full
        covariance over the weights of the basis (each component a Gaussian
        over ProMP-style basis weights plus a per-entry residual).
    basis : {"bspline", "dct"}
        Temporal basis of the loadings (:func:`topotorch.lowlevel.basis.basis_matrix`).
    n_basis : int
        Functions per axis (capped at T; bspline >= 4, dct >= 2).
    hidden_sizes : sequence of int
        Widths of the MLP trunk over the class embedding.
    embedding_dim : int
        Size of the class embedding.
    min_scale : float
        Floor on the standard deviation of the diagonal part, metres.
    obs_noise : float
        sigma^2 (m^2, > 0) of the observation noise, in the conditioning and
        the class evidence (as ClassGMM's).
    noise_in_fit : bool
        Also add sigma^2 I to the training likelihood (the components then
        model the noise-free trajectories). Default False, as ClassGMM, whose
        EM fits the recorded trajectories.
    objective : {"joint", "conditional"}
        The training loss (:class:`~topotorch.lowlevel.mdn.system.MDNSystem`):
        the exact NLL of whole trajectories under their class's mixture, or
        of the unobserved steps given the first t noisy ones (t uniform over
        0 .. T-1), the predictive density the posterior gives.
    learn_location : bool
        Also train the per-class mean trajectories and within-class weights
        (default False: they stay at the k-means clusters of each class's
        training tracks, the start of every fit, and training shapes the
        covariances only).
    monitor : {"ade", "nll"}
        What the validation split chooses the epoch by (the start, epoch -1,
        is a candidate): ``ade``, the mean over horizons at 10, 25, 50, 75
        and 90% of T of the log median ADE of the validation tracks under
        their posterior (training class frequencies: the class must come
        from the points); ``nll``, the training loss on them.
    class_weighting : {"joint", "paper", "tempered"}
        How P(h | p) and the observed points combine into class weights.
    tau : float or "auto"
        Exponent of ``tempered``; ``"auto"``: chosen by the predictor on the
        validation split (``tau_`` is the value in use).
    max_epochs : int
        Upper bound on the training epochs (0: keep the k-means start).
    batch_size : int
        Training batch size.
    learning_rate : float
        AdamW's learning rate.
    weight_decay : float
        AdamW's (decoupled) weight decay.
    patience : int
        Early stopping on ``monitor`` after this many epochs without
        improvement; the best epoch's weights are kept.
    lr_patience : int
        > 0: halve the learning rate after this many epochs without a better
        validation NLL (0: a constant rate).
    val_fraction : float
        Without validation tracks given to ``fit``: the seeded share of the
        training tracks held out for early stopping (0: none, train for
        ``max_epochs``).
    random_state : int
        Seeds the split, the k-means start, the initialisation and the batches.
        The fit leaves the global generators as it found them (Lightning's
        ``isolate_rng``).
    trainer : dict or None
        Lightning ``Trainer`` keywords (the run's ``trainer`` config node:
        ``accelerator``, ``devices``, ``precision``, ``max_epochs``, ``logger``, ...; see
        :func:`topotorch._lightning.fit_system`); None: one device of the best
        accelerator there is.
    log_dir : str or None
        Where the training curve (``CSVLogger``) and the best checkpoint go:
        ``<log_dir>/mdn/version_<n>/``; None writes nothing.
    enable_progress_bar : bool
        Show Lightning's progress bar while training.
    min_class_size : int
        Classes with fewer training trajectories get no model (warning).
    num_threads : int or None
        torch intra-op threads while training (restored after; None: leave).

    Attributes
    ----------
    classes_ : list of Word
        The modelled classes, in component order.
    class_counts_ : dict of Word to int
        Training trajectories per class.
    n_components_ : int
        Components over all classes (K per class).
    n_steps_ : int
        T, the steps of a trajectory.
    center_ : ndarray of shape (2,)
        The normaliser's origin (metres).
    scale_ : float
        The normaliser (metres) of the network's units.
    network_ : MDNNetwork
        The kept weights, on the CPU, in eval mode.
    engine_ : ClassGMM
        The network's components as a ClassGMM (what conditioning runs on).
    component_class_ : ndarray of shape (n_components_,)
        The class index of each component.
    n_epochs_ : int
        Epochs trained.
    best_epoch_ : int
        0-based epoch of the kept weights (-1: the k-means start).
    best_val_score_ : float
        The kept weights' ``monitor`` value (NaN without validation).
    best_val_nll_ : float
        Their validation loss (per step, normalised units; NaN without validation).
    validation_source_ : {"validation", "holdout", "none"}
        What chose the epoch.
    tau_ : float
        The exponent of ``tempered`` in use.
    n_fallbacks_ : int
        Queries whose candidates had no modelled mass (training frequencies used).
    """

    _parameter_constraints: ClassVar[dict] = {
        **WEIGHTING_CONSTRAINTS,
        "n_components": [_AT_LEAST_ONE],
        "rank": [Interval(Integral, 0, None, closed="left"), None],
        "basis": [StrOptions(ordered(MIN_BASIS))],
        "n_basis": [Interval(Integral, min(MIN_BASIS.values()), None, closed="left")],
        "hidden_sizes": [ListOf(_AT_LEAST_ONE, min_length=0)],
        "embedding_dim": [_AT_LEAST_ONE],
        "min_scale": [_POSITIVE],  # metres
        "obs_noise": [_POSITIVE],  # sigma^2, m^2
        "noise_in_fit": ["boolean"],
        "objective": [StrOptions(ordered(OBJECTIVES))],
        "learn_location": ["boolean"],
        "monitor": [StrOptions(ordered(MONITORS))],
        "max_epochs": [Interval(Integral, 0, None, closed="left")],
        "batch_size": [_AT_LEAST_ONE],
        "learning_rate": [_POSITIVE],
        "weight_decay": [Interval(Real, 0, None, closed="left")],
        "patience": [_AT_LEAST_ONE],
        "lr_patience": [Interval(Integral, 0, None, closed="left")],
        "val_fraction": [Interval(Real, 0, 1, closed="left")],
        "random_state": [SEED],
        "trainer": [Mapping, None],
        "log_dir": [str, os.PathLike, None],
        "enable_progress_bar": ["boolean"],
        "min_class_size": [_AT_LEAST_ONE],
        "num_threads": [_AT_LEAST_ONE, None],
    }

    def __init__(
        self,
        n_components: int = 3,
        rank: int | None = None,
        basis: str = "bspline",
        n_basis: int = 20,
        hidden_sizes: Sequence[int] = (128,),
        embedding_dim: int = 16,
        min_scale: float = 0.01,
        obs_noise: float = 0.1,
        noise_in_fit: bool = False,
        objective: str = "joint",
        learn_location: bool = False,
        monitor: str = "ade",
        class_weighting: str = "joint",
        tau: float | str = "auto",
        max_epochs: int = 500,
        batch_size: int = 128,
        learning_rate: float = 1e-4,
        weight_decay: float = 0.0,
        patience: int = 30,
        lr_patience: int = 0,
        val_fraction: float = 0.2,
        random_state: int = 0,
        trainer: dict | None = None,
        log_dir: str | None = None,
        enable_progress_bar: bool = False,
        min_class_size: int = 2,
        num_threads: int | None = 1,
    ) -> None:
        self.n_components = n_components
        self.rank = rank
        self.basis = basis
        self.n_basis = n_basis
        self.hidden_sizes = hidden_sizes
        self.embedding_dim = embedding_dim
        self.min_scale = min_scale
        self.obs_noise = obs_noise
        self.noise_in_fit = noise_in_fit
        self.objective = objective
        self.learn_location = learn_location
        self.monitor = monitor
        self.class_weighting = class_weighting
        self.tau = tau
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.patience = patience
        self.lr_patience = lr_patience
        self.val_fraction = val_fraction
        self.random_state = random_state
        self.trainer = trainer
        self.log_dir = log_dir
        self.enable_progress_bar = enable_progress_bar
        self.min_class_size = min_class_size
        self.num_threads = num_threads

    # -- scikit-learn conventions -----------------------------------------------------

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Hyperparameters as given to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> ClassConditionedMDN:
        """Set hyperparameters (they take effect at the next ``fit``)."""
        unknown = set(params) - set(self._param_names())
        if unknown:
            raise ConfigError(f"ClassConditionedMDN has no parameters {sorted(unknown)}")
        for name, value in params.items():
            setattr(self, name, value)
        return self

    def _validate_params(self) -> None:
        super()._validate_params()
        if int(self.n_basis) < MIN_BASIS[self.basis]:
            raise ConfigError(f"ClassConditionedMDN: n_basis must be >= {MIN_BASIS[self.basis]} "
                              f"for basis={self.basis!r}, got {self.n_basis}")

    # -- fitting ----------------------------------------------------------------------

    def fit(
        self,
        X: np.ndarray,
        words: Sequence[Word],
        *,
        X_val: np.ndarray | None = None,
        words_val: Sequence[Word] | None = None,
        valid: np.ndarray | None = None,
    ) -> ClassConditionedMDN:
        """Fit on trajectories ``X`` (N, T, 2) in metres with their full words.

        Parameters
        ----------
        X : ndarray of shape (N, T, 2)
            Training trajectories.
        words : sequence of Word, length N
            Their full words.
        X_val, words_val : ndarray of shape (M, T, 2) and M words, optional
            Validation tracks: early stopping, the learning-rate schedule and
            the kept epoch watch their ``monitor`` (ADE of their posterior, or
            NLL), and every training track trains.
            Tracks of classes without a model are left out (logged); without
            any left (or without ``X_val``) a seeded ``val_fraction`` of the
            training tracks validates instead.
        valid : bool ndarray of shape (N, T), optional
            Accepted for the common interface and ignored (checked for shape):
            the network models the whole resampled trajectory.

        Returns
        -------
        self
        """
        self._validate_params()
        if int(self.max_epochs) == 0:
            log.warning("ClassConditionedMDN: max_epochs=0 trains nothing: the network stays "
                        "at its k-means start (set lowlevel.max_epochs >= 1 to train it)")
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2 or X.shape[1] < 2:
            raise DataError(f"X must have shape (N, T >= 2, 2), got {X.shape}")
        if len(words) != len(X):
            raise DataError(f"{len(words)} words for {len(X)} trajectories in X")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"X has non-finite values in trajectories {bad[:10].tolist()}")
        words = [reduce(w) for w in words]
        xv, wv, _ = check_fit_extras(X, X_val, words_val, valid, "ClassConditionedMDN")
        classes, groups = group_by_class(words, int(self.min_class_size), "ClassConditionedMDN")
        index = {w: i for i, w in enumerate(classes)}
        rows = np.array([i for i, w in enumerate(words) if w in index], dtype=int)
        labels = np.array([index[words[i]] for i in rows], dtype=np.int64)
        Xk = X[rows]

        self.classes_ = classes
        self.class_counts_ = {w: len(groups[w]) for w in classes}
        self.n_steps_ = X.shape[1]
        self.n_components_ = len(classes) * int(self.n_components)
        self.center_ = Xk.reshape(-1, 2).mean(axis=0)
        spread = float(np.sqrt(((Xk.reshape(-1, 2) - self.center_) ** 2).mean()))
        self.scale_ = spread if spread > 0 else 1.0

        x_val = labels_val = None
        if xv is not None:
            val_rows = np.array([i for i, w in enumerate(wv) if w in index], dtype=int)
            if len(val_rows) < len(xv):
                log.info("ClassConditionedMDN: %d of %d validation tracks are of classes "
                         "without a model and do not validate", len(xv) - len(val_rows), len(xv))
            if len(val_rows):
                x_val = self._normalise(xv[val_rows]).astype(np.float32)
                labels_val = np.array([index[wv[i]] for i in val_rows], dtype=np.int64)
            else:
                log.info("ClassConditionedMDN: no usable validation tracks; holding out "
                         "val_fraction=%s of the training tracks instead", self.val_fraction)

        # seeded for the fit and everything after it; the caller's generators come back after
        with isolate_rng():
            L.seed_everything(int(self.random_state), workers=True, verbose=False)
            network, system, data, fitted, start = self._train(Xk, labels, x_val, labels_val)
            self.validation_source_ = data.validation_source
            # the data-driven start is a candidate too: training keeps it unless it does better
            if fitted.best_state is not None and fitted.best_score < start[0]:
                network.load_state_dict(fitted.best_state)
                self.best_epoch_, self.best_val_score_ = int(fitted.best_epoch), fitted.best_score
            elif start[1] is not None:
                network.load_state_dict(start[1])
                self.best_epoch_, self.best_val_score_ = -1, float(start[0])
            else:
                self.best_epoch_, self.best_val_score_ = -1, float("nan")
            self.n_epochs_ = fitted.n_epochs
            self.training_log_ = fitted.log_dir
            self.best_val_nll_ = (system.validation_nll(data) if data.has_validation
                                  else float("nan"))
            self.network_ = network.cpu().eval()
            self._build_engine(1.0 if self.tau == "auto" else float(self.tau))
        return self

    def _train(self, Xk, labels, x_val, labels_val):
        """Build the network, its start and its system, and train; inside the seeded block.

        Returns the network, the system, the data, the :class:`~topotorch._lightning.FitResult`
        and the start as (its validation criterion, a copy of its weights) (``inf``, None
        without validation).
        """
        data = MDNDataModule(
            self._normalise(Xk).astype(np.float32), labels, batch_size=int(self.batch_size),
            val_fraction=float(self.val_fraction), seed=int(self.random_state),
            X_val=x_val, labels_val=labels_val,
            val_horizons=VAL_HORIZONS if self.objective == "conditional" else 0,
        )
        network = self._build_network()
        # the start is computed from the tracks that train (not an internal holdout)
        x_fit, y_fit = (t.numpy() for t in data.train_set.tensors)
        network.set_outputs(*self._initial_outputs(x_fit.astype(np.float64), y_fit,
                                                   network.basis.double()))
        system = MDNSystem(
            network, learning_rate=float(self.learning_rate),
            weight_decay=float(self.weight_decay),
            noise_var=self._fit_noise_var(),
            lr_patience=int(self.lr_patience) if data.has_validation else 0,
            objective=self.objective, obs_var=float(self.obs_noise) / self.scale_**2,
        )
        key, score = "val_nll", None
        if data.has_validation and self.monitor == "ade":
            # the validation tracks in metres, as the posterior sees them
            xv_m = data.val_tracks.double().numpy()
            xv_m = xv_m.reshape(len(xv_m), -1, 2) * self.scale_ + self.center_
            key, score = "val_ade", functools.partial(self._validation_ade, xv_m)
        callbacks: list[Callback] = []
        start: tuple[float, dict | None] = (math.inf, None)
        if data.has_validation:
            value = score(network) if score is not None else system.validation_nll(data)
            if math.isfinite(value):
                start = (value, {k: v.detach().cpu().clone()
                                 for k, v in network.state_dict().items()})
            callbacks += [LogScore(key, score),
                          EarlyStopping(monitor=key, patience=int(self.patience))]
        fitted = FitResult(n_epochs=0)
        if int(self.max_epochs) > 0:
            with torch_threads(self.num_threads):
                fitted = fit_system(
                    system, data, max_epochs=int(self.max_epochs),
                    monitor=key if data.has_validation else None, trainer=self.trainer,
                    log_dir=self.log_dir, name="mdn", callbacks=callbacks,
                    enable_progress_bar=bool(self.enable_progress_bar),
                )
        return network, system, data, fitted, start

    def _initial_outputs(self, flat: np.ndarray, labels: np.ndarray, basis: torch.Tensor):
        """Per-class starting components: k-means clusters and their residual PCA.

        Each class's tracks (flattened, normalised) are split by k-means into K
        clusters (seeded); a component starts at its cluster's share and mean,
        the top-r principal directions of its residuals in basis coordinates,
        and the per-entry residual variance those leave. A component with
        fewer than two tracks (a class smaller than K) starts from the pooled
        residuals of every component instead. Without a data-driven start, K
        components that start alike are not all used: the first to fit a
        track takes its class and the others die. (EM over the basis weights
        as the start was measured worse: toy ADE at 50% +6%, Grand Central
        at 10% +32%.)
        """
        k, r, n_cls = int(self.n_components), self._rank(), len(self.classes_)
        dim = flat.shape[1]
        full = torch.kron(basis, torch.eye(2, dtype=basis.dtype)).numpy()  # (2T, 2 n_basis)
        pinv = np.linalg.pinv(full)
        floor = 2.0 * self._min_var()

        def shape(res: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """(2 n_basis, r) loadings and (2T,) diagonal of residuals (n, 2T)."""
            var = (res**2).mean(0)
            loads = np.zeros((full.shape[1], r))
            if r:
                coef = res @ pinv.T  # basis coordinates of the residuals
                vals, vecs = np.linalg.eigh(coef.T @ coef / len(res))
                a = vecs[:, ::-1][:, :r] * np.sqrt(np.clip(vals[::-1][:r], 0.0, None))
                loads[:, : a.shape[1]] = a
                var = var - ((full @ a) ** 2).sum(1)
            return loads, np.maximum(var, floor)

        log_w = np.zeros((n_cls, k))
        means = np.zeros((n_cls, k, dim))
        members: dict[tuple[int, int], np.ndarray] = {}
        for c in range(n_cls):
            xc = flat[labels == c]
            if len(xc) >= k:
                km = KMeans(n_clusters=k, n_init=3, random_state=int(self.random_state)).fit(xc)
                groups = [xc[km.labels_ == j] for j in range(k)]
            else:  # fewer tracks than components: one track each, repeated
                groups = [xc[[j % len(xc)]] for j in range(k)]
            for j, m in enumerate(groups):
                if len(m) == 0:  # k-means found fewer distinct tracks than K
                    m = xc[[j % len(xc)]]
                log_w[c, j] = math.log(len(m))
                means[c, j] = m.mean(0)
                members[c, j] = m - means[c, j]
        own = {key: len(res) >= 2 for key, res in members.items()}
        pooled_res = [res for key, res in members.items() if own[key]]
        if pooled_res:
            pooled = shape(np.concatenate(pooled_res))
        else:  # every class a single track: the spread of all tracks
            pooled = shape(flat - flat.mean(0))
        loads = np.zeros((n_cls, k, full.shape[1], r))
        diag = np.zeros((n_cls, k, dim))
        for (c, j), res in members.items():
            loads[c, j], diag[c, j] = shape(res) if own[c, j] else pooled
        log_w -= np.logaddexp.reduce(log_w, axis=1, keepdims=True)
        return tuple(torch.as_tensor(a) for a in (log_w, means, loads, diag))

    def _normalise(self, X: np.ndarray) -> np.ndarray:
        return (np.asarray(X, dtype=np.float64) - self.center_) / self.scale_

    def _min_var(self) -> float:
        return (float(self.min_scale) / self.scale_) ** 2

    def _fit_noise_var(self) -> float:
        return float(self.obs_noise) / self.scale_**2 if bool(self.noise_in_fit) else 0.0

    def _n_basis(self) -> int:
        return min(self.n_steps_, int(self.n_basis))

    def _rank(self) -> int:
        full = 2 * self._n_basis()
        return full if self.rank is None else min(int(self.rank), full)

    def _build_network(self) -> MDNNetwork:
        return MDNNetwork(
            n_classes=len(self.classes_),
            basis=basis_matrix(self.basis, self.n_steps_, self._n_basis()),
            n_components=int(self.n_components),
            rank=self._rank(),
            hidden_sizes=tuple(int(h) for h in self.hidden_sizes),
            embedding_dim=int(self.embedding_dim),
            min_var=self._min_var(),
            learn_location=bool(self.learn_location),
        )

    @torch.no_grad()
    def components(self) -> dict[str, np.ndarray]:
        """Every class's components in metres, float64, components class by class.

        Returns a dict with ``log_weights`` (K_tot,) within each class,
        ``means`` (K_tot, 2T) time-major, ``factor`` (K_tot, 2T, r) and
        ``diag`` (K_tot, 2T): each covariance is factor factor^T + diag(diag).
        """
        self._check_fitted()
        return self._components(self.network_)

    @torch.no_grad()
    def _components(self, network: MDNNetwork) -> dict[str, np.ndarray]:
        net = copy.deepcopy(network).cpu().double()
        log_w, means, factor, diag = net.per_class()
        k_tot, dim = self.n_components_, 2 * self.n_steps_
        center = np.tile(self.center_, self.n_steps_)
        return {
            "log_weights": log_w.reshape(k_tot).numpy(),
            "means": means.reshape(k_tot, dim).numpy() * self.scale_ + center,
            "factor": factor.reshape(k_tot, dim, -1).numpy() * self.scale_,
            "diag": diag.reshape(k_tot, dim).numpy() * self.scale_**2,
        }

    def _validation_ade(self, X_val: np.ndarray, network: MDNNetwork) -> float:
        """Mean over horizons of the log median ADE of validation tracks (what ``ade`` watches).

        Horizons at ``VAL_FRACTIONS`` of T; each track is conditioned on its
        first t points with the training class frequencies (the class must
        come from the points too), and scored by the top component's mean
        over all T steps (the paper protocol's ADE). The log makes every
        horizon count alike whatever its scale.
        """
        was_training = network.training
        engine = self._engine_from(network.eval(), 1.0)
        network.train(was_training)
        n_steps = self.n_steps_
        hs = sorted({min(n_steps, max(1, int(round(f * n_steps)))) for f in VAL_FRACTIONS})
        grid = engine.posterior_grid(X_val, hs)
        top = np.argmax(grid.log_weights, axis=-1)  # (B, H)
        b, h = top.shape
        best = grid.means[np.arange(b)[:, None], np.arange(h)[None, :], top]  # (B, H, T, 2)
        ade = np.linalg.norm(best - X_val[:, None], axis=-1).mean(-1)
        return float(np.mean(np.log(np.median(ade, axis=0) + 1e-12)))

    def _engine_from(self, network: MDNNetwork, tau: float) -> ClassGMM:
        """The components of ``network`` as a fitted ClassGMM (float64, metres)."""
        comp = self._components(network)
        f = comp["factor"]
        covs = f @ np.swapaxes(f, 1, 2)
        idx = np.arange(covs.shape[1])
        covs[:, idx, idx] += comp["diag"]
        counts = [self.class_counts_[w] for w in self.classes_]
        engine = ClassGMM.from_components(
            comp["means"], covs, np.repeat(np.arange(len(self.classes_)), int(self.n_components)),
            self.classes_, log_weights=comp["log_weights"], class_counts=counts,
            obs_noise=float(self.obs_noise), class_weighting=self.class_weighting,
        )
        engine.tau_ = float(tau)
        return engine

    def _build_engine(self, tau: float) -> None:
        self.engine_ = self._engine_from(self.network_, tau)

    def _check_fitted(self) -> None:
        check_is_fitted(self, "network_", msg="%(name)s is not fitted: call fit(X, words) first")

    def _engine(self) -> ClassGMM:
        self._check_fitted()
        engine = self.__dict__["engine_"]
        engine.class_weighting = self.class_weighting  # a changed weighting takes effect
        return engine

    # -- learned attributes kept by the engine -------------------------------------------

    @property
    def tau_(self) -> float:
        if "engine_" not in self.__dict__:
            raise AttributeError("tau_")
        return float(self.engine_.tau_)

    @tau_.setter
    def tau_(self, value: float) -> None:
        self._engine().tau_ = float(value)

    @property
    def n_fallbacks_(self) -> int:
        if "engine_" not in self.__dict__:
            raise AttributeError("n_fallbacks_")
        return int(self.engine_.n_fallbacks_)

    @property
    def component_class_(self) -> np.ndarray:
        if "engine_" not in self.__dict__:
            raise AttributeError("component_class_")
        return self.engine_.component_class_

    @property
    def component_log_weights_(self) -> np.ndarray:
        if "engine_" not in self.__dict__:
            raise AttributeError("component_log_weights_")
        return self.engine_.component_log_weights_

    # -- prediction: exact conditioning (ClassGMM's engine) --------------------------------

    def posterior(
        self,
        Y: np.ndarray,
        t_obs: int,
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> TrajectoryMixture:
        """Mixture over whole trajectories given the first ``t_obs`` points of ``Y``.

        Each component is conditioned exactly on the noisy observed points;
        its observed steps report the posterior of the noise-free positions
        (the observations up to the noise). Components are ordered class by
        class (``classes_`` order), K each; a class with P(h | p) = 0 keeps its
        components with weight exactly 0. ``future_scale_tril`` is set, so
        samples are coherent futures.
        """
        return self._engine().posterior(Y, t_obs, class_probs, candidates)

    def posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> GridPosterior:
        """Posteriors of every query at every horizon (see ``ClassGMM.posterior_grid``);
        ``class_probs`` is (B, H, C) or None."""
        return self._engine().posterior_grid(Y, horizons, class_probs, candidates)

    def iter_posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        full_class_probs: np.ndarray | None = None,
    ):
        """All horizons at once, memory-bounded: ``(log_w, log_w_full, per_horizon)``.

        As ``ClassGMM.iter_posterior_grid``: ``log_w`` (B, H, K), ``log_w_full`` (B, K)
        given all T points under ``full_class_probs``, and ``per_horizon`` yields
        ``(j, means (B, K, T, 2), covs (K, T, 2, 2))`` in increasing horizon order.
        """
        return self._engine().iter_posterior_grid(Y, horizons, class_probs, candidates,
                                                  full_class_probs)

    def future_scale_tril(self, t_obs: int) -> np.ndarray:
        """(K, Du, Du) lower Cholesky factors of each component's Cov(X_u | Y_o)."""
        return self._engine().future_scale_tril(t_obs)

    def future_log_likelihood(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> np.ndarray:
        """(B, H) log p(y_{t+1..T} | y_{1..t}) under the mixture conditioned on the prefix."""
        return self._engine().future_log_likelihood(Y, horizons, class_probs, candidates)

    def combine_log_weights(self, log_prior: np.ndarray, loglik: np.ndarray) -> np.ndarray:
        """Normalised log weights by the expert's ``class_weighting`` (the online path)."""
        return self._engine().combine_log_weights(log_prior, loglik)

    def component_log_prior(
        self, class_probs: np.ndarray | None = None, candidates: Sequence[Word] | None = None
    ) -> np.ndarray:
        """(B, K) log prior weight of each component given P(h | p) (B, C)."""
        return self._engine().component_log_prior(class_probs, candidates)

    def score_samples(self, X: np.ndarray, words: Sequence[Word] | None = None) -> np.ndarray:
        """(N,) log density of whole trajectories under the noisy model (Sigma + sigma^2 I)."""
        return self._engine().score_samples(X, words)

    @torch.no_grad()
    def nll(self, X: np.ndarray, words: Sequence[Word]) -> np.ndarray:
        """(N,) NLL per step (nats, metres) of each trajectory under its own class's mixture.

        The density the network was trained on (sigma^2 I included only with
        ``noise_in_fit``), in float64. Trajectories of classes without a
        model get ``inf``.
        """
        self._check_fitted()
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[1:] != (self.n_steps_, 2):
            raise DataError(f"X must have shape (N, {self.n_steps_}, 2), got {X.shape}")
        if len(words) != len(X):
            raise DataError(f"{len(words)} words for {len(X)} trajectories in X")
        index = {w: i for i, w in enumerate(self.classes_)}
        labels = np.array([index.get(reduce(w), -1) for w in words], dtype=np.int64)
        out = np.full(len(X), np.inf)
        ok = labels >= 0
        if ok.any():
            net = copy.deepcopy(self.network_).double()
            log_w, means, factor, diag = net(torch.as_tensor(labels[ok]))
            x = torch.as_tensor(self._normalise(X[ok]).reshape(int(ok.sum()), -1))
            comp = lowrank_log_prob(x[:, None], means, factor, diag, self._fit_noise_var())
            ll = torch.logsumexp(log_w + comp, dim=-1).numpy()
            # normalised units to metres: the density scales by 1/scale per coordinate
            out[ok] = -ll / self.n_steps_ + 2.0 * math.log(self.scale_)
        return out

    # -- persistence ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Tensors and plain types only, loadable with ``torch.load(weights_only=True)``."""
        self._check_fitted()
        params = self.get_params()
        params["hidden_sizes"] = [int(h) for h in params["hidden_sizes"]]
        scores = getattr(self, "tau_scores_", None) or {}
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "params": params,
            "classes": [list(w) for w in self.classes_],
            "class_counts": [int(self.class_counts_[w]) for w in self.classes_],
            "n_steps": int(self.n_steps_),
            "center": torch.as_tensor(self.center_, dtype=torch.float64),
            "scale": float(self.scale_),
            "n_epochs": int(self.n_epochs_),
            "best_epoch": int(self.best_epoch_),
            "best_val_nll": float(self.best_val_nll_),
            "best_val_score": float(self.best_val_score_),
            "validation_source": str(self.validation_source_),
            "tau": float(self.tau_),
            "tau_source": getattr(self, "tau_source_", None),
            "tau_scores": [[float(k), float(v)] for k, v in scores.items()],
            "state_dict": {
                k: v.detach().cpu().clone() for k, v in self.network_.state_dict().items()
            },
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "model dict") -> ClassConditionedMDN:
        """Inverse of :meth:`to_dict`; ``source`` names where ``data`` came from in errors."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(f"{source}: not a {FORMAT} model (found format {found!r})")
        if data.get("version") != FORMAT_VERSION:
            raise ModelFileError(
                f"{source}: {FORMAT} version {data.get('version')!r}, "
                f"this topotorch reads version {FORMAT_VERSION}"
            )
        try:
            params = dict(data["params"])
            unknown = set(params) - set(cls._param_names())
            if unknown:
                raise ModelFileError(f"{source}: unknown hyperparameters {sorted(unknown)}")
            params["hidden_sizes"] = tuple(params["hidden_sizes"])
            model = cls(**params)
            model._validate_params()
            model.classes_ = [tuple(int(a) for a in w) for w in data["classes"]]
            counts = [int(c) for c in data["class_counts"]]
            if len(counts) != len(model.classes_):
                raise ValueError(f"{len(counts)} class counts for {len(model.classes_)} classes")
            model.class_counts_ = dict(zip(model.classes_, counts, strict=True))
            model.n_steps_ = int(data["n_steps"])
            model.n_components_ = len(model.classes_) * int(model.n_components)
            model.center_ = data["center"].double().numpy().copy()
            model.scale_ = float(data["scale"])
            model.n_epochs_ = int(data["n_epochs"])
            model.best_epoch_ = int(data["best_epoch"])
            model.best_val_nll_ = float(data["best_val_nll"])
            model.best_val_score_ = float(data["best_val_score"])
            model.validation_source_ = str(data["validation_source"])
            network = model._build_network()
            network.load_state_dict(data["state_dict"])
            model.network_ = network.eval()
            model._build_engine(float(data["tau"]))
            if data.get("tau_source") is not None:
                model.tau_source_ = str(data["tau_source"])
            if data.get("tau_scores"):
                model.tau_scores_ = {float(k): float(v) for k, v in data["tau_scores"]}
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
            raise ModelFileError(f"{source}: malformed {FORMAT} model: {err}") from err
        return model

    def save(self, path: str | os.PathLike) -> None:
        """Write the fitted model to one model file (:func:`topotorch.io.save_component`)."""
        self._check_fitted()
        save_component(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ClassConditionedMDN:
        """Read a file written by :meth:`save`; a corrupt or foreign file raises
        ModelFileError naming it."""
        return load_component(path, cls)
