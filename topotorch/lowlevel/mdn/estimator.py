"""ConditionalMDN: p(future | observed prefix, h), a mixture density network (Bishop 1994).

The network (:class:`~topotorch.lowlevel.mdn.network.ConditionalMDNNetwork`) reads the
observed prefix in the agent's own frame (:mod:`~topotorch.lowlevel.mdn.features`) and
gives, for every homotopy class h, a class score and K Gaussian components over the
unobserved points: a smooth mean displacement from the last observed point and a
covariance that is low rank plus diagonal over the future basis, plus white noise.

The weight of component k of class h is

    P(h | p, prefix) pi_hk(prefix),   P(h | p, prefix) proportional to P(h | p) exp(score_h),

so P(h | p) from the high level enters both the training and the prediction
(``highlevel=prior`` against ``vomp`` stays the ablation). Training maximises the exact
log-likelihood of the future (``objective="marginal"``: under the whole mixture, a
proper score; ``"joint"``: of the future and its own class) over windows: every training
track cut at every horizon of ``train_step`` of T and at the validation horizons, with
Lightning's Trainer; early stopping and the checkpoint keep the epoch of the best
validation NLL. Whether the frame is rotated to the heading (``frame="auto"``) is chosen
by the same validation NLL, one-SE rule.

:class:`NaiveMDN` is its twin without topology: the same network with one class and as
many components in total, trained the same way.

A fitted expert hands back the library's :class:`~topotorch.distributions.TrajectoryMixture`:
the observed points with the observation noise, then each component's future, with its
covariance as a low-rank factor (smooth coherent samples).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any, ClassVar

import numpy as np
import torch
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from topotorch._params import SEED, ListOf, ordered
from topotorch.distributions import TrajectoryMixture
from topotorch.distributions.runtime import torch_threads
from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.io import load_component, save_component
from topotorch.lowlevel.base import LowLevelExpert, check_fit_extras, group_by_class
from topotorch.lowlevel.basis import future_basis
from topotorch.lowlevel.mdn.features import (
    n_features,
    prefix_features,
    to_frame,
    velocity_extrapolation,
)
from topotorch.lowlevel.mdn.network import (
    OBJECTIVES,
    ConditionalMDNNetwork,
    future_projection,
    window_log_likelihood,
)
from topotorch.selection import one_standard_error_choice, prediction_horizons
from topotorch.topology.words import Word, reduce

__all__ = ["FORMAT", "FORMAT_VERSION", "FRAMES", "ConditionalMDN", "NaiveMDN",
           "allocate_components"]

log = logging.getLogger("topotorch.lowlevel.mdn")

FORMAT = "topotorch.ConditionalMDN"
FORMAT_VERSION = 1
# heading: rotated to the last step's direction; world: only moved to the last point
FRAMES = ("auto", "heading", "world")
_AT_LEAST_ONE = Interval(Integral, 1, None, closed="left")
_POSITIVE = Interval(Real, 0, None, closed="neither")


class ConditionalMDN(LowLevelExpert):
    """A mixture density network over the future given the observed prefix and the class.

    Parameters
    ----------
    n_components : int
        K: the C classes share K C components (ours' naive twin has as many in one class).
    allocation : {"proportional", "fixed"}
        proportional: each class gets a share of the K C components in proportion to its
        training tracks (one at least, largest remainders); fixed: K each.
    n_basis : int
        J, smooth future basis functions per axis (>= 3).
    rank : int
        r, the low-rank part of each component's coefficient covariance.
    history : int
        Observed points the network reads (the last ones; >= 2).
    hidden_sizes : sequence of int
        Widths of the MLP trunk.
    frame : {"auto", "heading", "world"}
        The agent's frame: rotated to the heading or not; auto: chosen on validation.
    absolute : bool
        Also read the last observed point and the heading in world coordinates (for
        data whose training and test tracks share a scene).
    objective : {"marginal", "joint"}
        The training loss (the module docstring).
    train_step : float
        Training tracks are cut at every ``train_step`` of T (and at the validation
        horizons), each cut in [2, T - 1].
    learning_rate, weight_decay : float
        AdamW's.
    batch_size : int
        Windows per batch.
    windows_per_epoch : int or None
        Training windows drawn per epoch (None: all of them every epoch).
    max_epochs : int
        Epoch budget (``trainer.max_epochs`` overrides it).
    patience : int
        Early stopping: epochs without a better validation NLL.

    obs_noise : float
        sigma^2 (m^2) reported for the observed points.
    min_class_size : int
        Classes with fewer training tracks are left out (their mass goes to the others).
    random_state : int
        Seeds the network, the shuffling and Lightning.
    trainer : mapping or None
        The run's Lightning Trainer settings (:func:`topotorch._lightning.fit_system`).
    log_dir : str or None
        Where the training curves (validation NLL per epoch) and checkpoints go.
    enable_progress_bar : bool
        Lightning's progress bar.
    num_threads : int or None
        torch threads while fitting and predicting (None: as set).
    """

    _parameter_constraints: ClassVar[dict] = {
        "n_components": [_AT_LEAST_ONE],
        "allocation": [StrOptions({"proportional", "fixed"})],
        "n_basis": [Interval(Integral, 3, None, closed="left")],
        "rank": [Interval(Integral, 0, None, closed="left")],
        "history": [Interval(Integral, 2, None, closed="left")],
        "hidden_sizes": [ListOf(_AT_LEAST_ONE, min_length=0)],
        "frame": [StrOptions(ordered(FRAMES))],
        "absolute": ["boolean"],
        "objective": [StrOptions(ordered(OBJECTIVES))],
        "train_step": [Interval(Real, 0, 1, closed="right")],
        "learning_rate": [_POSITIVE],
        "weight_decay": [Interval(Real, 0, None, closed="left")],
        "batch_size": [_AT_LEAST_ONE],
        "windows_per_epoch": [_AT_LEAST_ONE, None],
        "max_epochs": [_AT_LEAST_ONE],
        "patience": [_AT_LEAST_ONE],
        "obs_noise": [_POSITIVE],
        "min_class_size": [_AT_LEAST_ONE],
        "random_state": [SEED],
        "trainer": [Mapping, None],
        "log_dir": [str, os.PathLike, None],
        "enable_progress_bar": ["boolean"],
        "num_threads": [_AT_LEAST_ONE, None],
    }
    _naive: ClassVar[bool] = False
    # it learns from P(h | p) of its training tracks: the predictor gives it each track's
    # from a high level that has not seen the track (TopologyInformedPredictor)
    reads_training_class_probs: ClassVar[bool] = True
    wants_held_out_class_probs: ClassVar[bool] = True

    def __init__(self, n_components: int = 3, allocation: str = "proportional",
                 n_basis: int = 8, rank: int = 2,
                 history: int = 8, hidden_sizes: Sequence[int] = (128, 128),
                 frame: str = "auto", absolute: bool = True, objective: str = "marginal",
                 train_step: float = 0.05, learning_rate: float = 0.003,
                 weight_decay: float = 1e-4, batch_size: int = 512,
                 windows_per_epoch: int | None = 20000, max_epochs: int = 150,
                 patience: int = 10, obs_noise: float = 0.1,
                 min_class_size: int = 1,
                 random_state: int = 0, trainer: Mapping | None = None,
                 log_dir: str | None = None, enable_progress_bar: bool = False,
                 num_threads: int | None = None) -> None:
        self.n_components = n_components
        self.allocation = allocation
        self.n_basis = n_basis
        self.rank = rank
        self.history = history
        self.hidden_sizes = hidden_sizes
        self.frame = frame
        self.absolute = absolute
        self.objective = objective
        self.train_step = train_step
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.batch_size = batch_size
        self.windows_per_epoch = windows_per_epoch
        self.max_epochs = max_epochs
        self.patience = patience
        self.obs_noise = obs_noise
        self.min_class_size = min_class_size
        self.random_state = random_state
        self.trainer = trainer
        self.log_dir = log_dir
        self.enable_progress_bar = enable_progress_bar
        self.num_threads = num_threads

    # ------------------------------------------------------------------ fitting
    def training_horizons(self, n_steps: int, horizons: Sequence[int] | None) -> list[int]:
        """The cuts of the training tracks: every ``train_step`` of T and ``horizons``
        (the validation's), each in [2, T - 1]."""
        t = int(n_steps)
        step = np.arange(1, int(math.floor(1.0 / float(self.train_step) + 1e-9)) + 1) \
            * float(self.train_step)
        cuts = {int(round(f * t)) for f in step} | {int(h) for h in (horizons or ())}
        out = sorted(h for h in cuts if 2 <= h <= t - 1)
        if not out:
            raise ConfigError(f"{type(self).__name__}: no training cut in [2, T-1] for "
                              f"T={t} (train_step={self.train_step}); T must be >= 3")
        return out

    def naive_twin(self, **changes) -> NaiveMDN:
        """The naive baseline beside this fitted MDN, unfitted: the same network with one
        class and as many components in all (:meth:`NaiveMDN.matching`)."""
        return NaiveMDN.matching(self, **changes)

    def fit(self, X: np.ndarray, words: Sequence[Word] | None = None, *,
            valid: np.ndarray | None = None, X_val: np.ndarray | None = None,
            words_val: Sequence[Word] | None = None,
            class_probs_val: np.ndarray | None = None,
            candidates: Sequence[Word] | None = None,
            horizons_val: Sequence[int] | None = None,
            class_probs_train: np.ndarray | None = None,
            horizons_train: Sequence[int] | None = None) -> ConditionalMDN:
        """Train on tracks ``X`` (N, T, 2) with their words; the epoch and the frame are
        chosen on ``X_val`` at ``horizons_val`` (P(h | p) in ``class_probs_val``
        (M, H, C) over ``candidates``). ``class_probs_train`` (N, H', C) is P(h | p) of
        the training tracks at ``horizons_train`` (default: the training class
        frequencies at every cut). ``valid`` is checked and ignored (the network reads
        the resampled tracks whole). The arguments are :meth:`LowLevelExpert.fit`'s."""
        self._validate_params()
        X = self._check_X(X)
        n, t_all = X.shape[:2]
        owner = type(self).__name__
        words = [()] * n if self._naive or words is None else [reduce(w) for w in words]
        if len(words) != n:
            raise DataError(f"{owner}: {len(words)} words for {n} trajectories")
        xv, wv, _ = check_fit_extras(X, X_val, words_val, valid, owner, need_words=False)
        if self._naive:
            self.classes_, index = [], {(): 0}
            self.class_log_prior_ = np.zeros(1)
            sizes = np.ones(1)
        else:
            kept, groups = group_by_class(words, int(self.min_class_size), owner)
            self.classes_ = list(kept)
            sizes = np.array([len(groups[w]) for w in kept], dtype=np.float64)
            self.class_log_prior_ = np.log(sizes / sizes.sum())
            index = {w: i for i, w in enumerate(kept)}
        self.n_steps_ = int(t_all)
        counts = allocate_components(sizes, int(self.n_components), self.allocation)
        self.component_class_ = np.repeat(np.arange(len(counts)), counts)
        self.n_components_ = int(counts.sum())
        hs_val = sorted({int(h) for h in (horizons_val or prediction_horizons(t_all))})
        cuts = self.training_horizons(t_all, hs_val)
        if horizons_train is not None and class_probs_train is not None:
            given = [int(h) for h in horizons_train]
            if sorted(set(given)) != list(given) or not set(cuts) <= set(given):
                raise DataError(f"{owner}: horizons_train {given} must hold every cut {cuts}")
            cols = [given.index(h) for h in cuts]
            prior_train = self._class_log_probs(np.asarray(class_probs_train)[:, cols],
                                                candidates, (n, len(cuts)))
        else:
            prior_train = self._class_log_probs(None, None, (n, len(cuts)))
        if self.objective == "joint":  # a track's own class must keep some weight
            prior_train = np.maximum(prior_train, math.log(1e-8))
        keep = np.array([w in index for w in words])
        labels = np.array([index.get(w, 0) for w in words])
        self._set_scales(X[keep], cuts)
        val = None
        if xv is not None and len(xv):
            probs = None if class_probs_val is None else np.asarray(class_probs_val)
            val = (xv, hs_val, self._class_log_probs(probs, candidates, (len(xv), len(hs_val))),
                   np.array([index.get(w, 0) for w in (wv or [()] * len(xv))]))
        self.validation_source_ = "validation" if val is not None else "none"
        frames = ["heading", "world"] if self.frame == "auto" else [self.frame]
        train = (X[keep], cuts, prior_train[keep], labels[keep], val)
        budget = int((self.trainer or {}).get("max_epochs") or self.max_epochs)
        if len(frames) > 1 and val is None:
            frames = frames[:1]  # nothing to choose on: the heading frame
        fits = {f: self._train(f, *train, max_epochs=budget) for f in frames}
        self.frame_scores_ = {f: float(np.mean(r["val_scores"])) for f, r in fits.items()
                              if r["val_scores"] is not None}
        chosen = frames[0]
        if len(fits) > 1:
            chosen, _ = one_standard_error_choice(
                {f: r["val_scores"] for f, r in fits.items()},
                prefer=lambda f: -frames.index(f))
        fit = fits[chosen]
        self._adopt(chosen, fit)
        log.info("%s: frame %s (validation NLL per coordinate, nats: %s), epoch %d of %d; "
                 "validation NLL %.4f at the start, %.4f at the chosen epoch", owner,
                 chosen, ", ".join(f"{f} {-s:.4f}" for f, s in self.frame_scores_.items())
                 or "no validation", self.best_epoch_, self.n_epochs_,
                 self.initial_val_nll_, self.best_val_nll_)
        if val is not None and self.best_epoch_ == 0:
            log.warning("%s: validation chose epoch 0 (the first epoch's weights): "
                        "training did not improve on it", owner)
        return self

    def _n_classes(self) -> int:
        return 1 if self._naive else len(self.classes_)

    def _class_log_probs(self, class_probs, candidates, shape) -> np.ndarray:
        if self._naive:
            return np.zeros((*shape, 1))
        return np.asarray(self.modelled_class_log_probs(class_probs, candidates, shape))

    def _set_scales(self, X: np.ndarray, cuts: Sequence[int]) -> None:
        """The length scale of the futures: the RMS per coordinate of their departure from
        constant velocity (what the network predicts)."""
        sq, count = 0.0, 0
        for t in cuts:
            d = X[:, t:] - X[:, t - 1:t] - velocity_extrapolation(X, t, None, X.shape[1] - t)
            sq += float(np.sum(d * d))
            count += d.size
        self.scale_ = float(max(math.sqrt(sq / max(count, 1)), 1e-6))

    def _projection(self, n_future: int) -> tuple[np.ndarray, int]:
        """(Phi_t (Tu, J), q) of ``n_future`` steps: the orthogonalised future basis
        (:func:`~topotorch.lowlevel.mdn.network.future_projection`), cached."""
        cache = self.__dict__.setdefault("_projections", {})
        if n_future not in cache:
            cache[n_future] = future_projection(future_basis(n_future, int(self.n_basis)))
        return cache[n_future]

    def _windows(self, X: np.ndarray, cuts: Sequence[int], class_log_prior: np.ndarray,
                 labels: np.ndarray, rotate: bool,
                 fit_features: bool = False) -> dict[str, torch.Tensor]:
        """Every track of ``X`` cut at every horizon of ``cuts``, as window tensors; the
        features standardised by ``feature_mean_`` and ``feature_scale_``, which
        ``fit_features`` sets from these windows first."""
        parts: dict[str, list] = {k: [] for k in ("features", "coef", "mask", "n_future",
                                                  "perp2", "class_log_prior", "label")}
        j2 = 2 * int(self.n_basis)
        t_all = X.shape[1]
        for j, t in enumerate(cuts):
            feats, origin, rot = prefix_features(X, t, t_all, int(self.history), rotate,
                                                 bool(self.absolute))
            tu = t_all - t
            future = (to_frame(X[:, t:], origin, rot)
                      - velocity_extrapolation(X, t, rot, tu)) / self.scale_  # (N, Tu, 2)
            phi, q = self._projection(tu)
            coef = np.einsum("ij,bia->bja", phi, future).reshape(len(X), -1) / tu
            mask = np.zeros(j2)
            mask[:2 * q] = 1.0
            parts["features"].append(feats)
            parts["coef"].append(coef)
            parts["mask"].append(np.broadcast_to(mask, (len(X), j2)))
            parts["n_future"].append(np.full(len(X), float(tu)))
            parts["perp2"].append(np.maximum(np.sum(future ** 2, axis=(1, 2))
                                             - tu * np.sum(coef ** 2, axis=1), 0.0))
            parts["class_log_prior"].append(class_log_prior[:, j])
            parts["label"].append(labels)
        out = {k: np.concatenate(v) for k, v in parts.items()}
        if fit_features:  # a training set: its features' own mean and spread
            self.feature_mean_ = out["features"].mean(axis=0)
            self.feature_scale_ = np.maximum(out["features"].std(axis=0), 1e-6)
        out["features"] = (out["features"] - self.feature_mean_) / self.feature_scale_
        # a -inf prior (a class P(h | p) rules out) stays -inf: torch's softmax keeps it 0
        tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in out.items()
                   if k != "label"}
        tensors["label"] = torch.as_tensor(out["label"], dtype=torch.long)
        return tensors

    def _network(self, n_feat: int) -> ConditionalMDNNetwork:
        return ConditionalMDNNetwork(n_feat, self.component_class_.tolist(), int(self.n_basis),
                                     int(self.rank), [int(h) for h in self.hidden_sizes])

    def _train(self, frame: str, X, cuts, prior, labels, val, max_epochs: int) -> dict:
        """A network trained in ``frame`` for up to ``max_epochs``: its weights, epochs,
        curve and validation scores."""
        # Lightning takes seconds to import: only a fit that trains imports it (the config
        # schema reads this module's constraints in every run)
        import lightning as L
        from lightning.pytorch.callbacks import EarlyStopping

        from topotorch._lightning import LogScore, fit_system, isolate_rng
        from topotorch.lowlevel.mdn.data import MDNDataModule
        from topotorch.lowlevel.mdn.system import ConditionalMDNSystem

        rotate = frame == "heading"
        train = self._windows(X, cuts, prior, labels, rotate, fit_features=True)
        val_windows = None if val is None else self._windows(val[0], val[1], val[2], val[3],
                                                              rotate)
        offset = math.log(self.scale_)
        with torch_threads(self.num_threads), isolate_rng():
            L.seed_everything(int(self.random_state), workers=True, verbose=False)
            network = self._network(len(self.feature_mean_))
            system = ConditionalMDNSystem(network, float(self.learning_rate),
                                          float(self.weight_decay), self.objective, offset)
            initial = None
            if val_windows is not None:
                with torch.no_grad():
                    initial = -float(window_log_likelihood(network, val_windows).mean()) \
                        + offset
            data = MDNDataModule(train, val_windows, int(self.batch_size),
                                 int(self.random_state), self.windows_per_epoch)
            monitor = "val_nll" if val_windows is not None else None
            callbacks = [] if monitor is None else [
                LogScore(monitor),  # each epoch's validation NLL, for the record
                EarlyStopping(monitor=monitor, mode="min", patience=int(self.patience))]
            fitted = fit_system(system, data, max_epochs=int(max_epochs),
                                monitor=monitor, trainer=self.trainer, log_dir=self.log_dir,
                                name=f"{type(self).__name__}-{frame}", callbacks=callbacks,
                                enable_progress_bar=bool(self.enable_progress_bar))
        network = system.network.cpu().float()
        if fitted.best_state is not None:
            network.load_state_dict(fitted.best_state)
        network.eval()
        scores = None
        if val_windows is not None:
            with torch.no_grad():
                ll = window_log_likelihood(network, val_windows).double().numpy() - offset
            m = len(val[0])
            scores = ll.reshape(len(val[1]), m).mean(axis=0)  # per validation track
        return {"network": network, "n_epochs": int(fitted.n_epochs),
                "best_epoch": fitted.best_epoch, "history": dict(fitted.history),
                "val_scores": scores, "initial": initial,
                "feature_mean": self.feature_mean_, "feature_scale": self.feature_scale_}

    def _adopt(self, frame: str, fit: dict) -> None:
        self.frame_ = frame
        self.network_ = fit["network"]
        self.feature_mean_, self.feature_scale_ = fit["feature_mean"], fit["feature_scale"]
        self.n_epochs_ = int(fit["n_epochs"])
        self.best_epoch_ = -1 if fit["best_epoch"] is None else int(fit["best_epoch"])
        self.val_nll_history_ = dict(fit["history"])
        self.initial_val_nll_ = math.nan if fit["initial"] is None else float(fit["initial"])
        self.best_val_nll_ = (-float(np.mean(fit["val_scores"]))
                              if fit["val_scores"] is not None else math.nan)

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        check_is_fitted(self, "network_", msg="%(name)s is not fitted: call fit first")

    @staticmethod
    def _check_X(X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2 or len(X) == 0:
            raise DataError(f"X must have shape (N >= 1, T, 2), got {X.shape}")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"X has non-finite points in trajectories {bad[:10].tolist()}")
        return X

    def _outputs(self, Y: np.ndarray, t: int, class_log_prior: np.ndarray):
        """The network's components for prefixes ``Y[:, :t]``, float64: (log weights
        (B, C K), coefficient means (B, C K, J, 2), factors (B, C K, 2J, r + 2J), white
        noise (B, C K), origins, rotations)."""
        feats, origin, rot = prefix_features(Y, t, self.n_steps_, int(self.history),
                                             self.frame_ == "heading", bool(self.absolute))
        feats = (feats - self.feature_mean_) / self.feature_scale_
        with torch_threads(self.num_threads), torch.no_grad():
            out = self.network_(torch.as_tensor(feats, dtype=torch.float32))
            # a copy: the prior may be a read-only broadcast view, which torch warns of
            prior = torch.tensor(np.asarray(class_log_prior), dtype=torch.float32)
            logits = prior + out.class_scores
            log_w = (torch.log_softmax(logits.double(), -1)[:, out.component_class]
                     + out.log_pi.double())
            log_w = log_w - log_w.logsumexp(-1, keepdim=True)  # float64's normalisation
            mean = out.coef_mean.double()  # (B, M, J, 2)
            factor = torch.cat([out.coef_factor.double(),
                                torch.diag_embed(out.coef_diag.double().sqrt())], dim=-1)
            noise = out.noise_var.double()
        return log_w.numpy(), mean.numpy(), factor.numpy(), noise.numpy(), origin, rot

    def _check_query(self, Y, t_obs) -> tuple[np.ndarray, int]:
        self._check_fitted()
        if isinstance(t_obs, bool) or not isinstance(t_obs, (Integral, np.integer)):
            raise DataError(f"t_obs must be an int, got {t_obs!r}")
        t = int(t_obs)
        if not 1 <= t <= self.n_steps_:
            raise DataError(f"{type(self).__name__}: t_obs must be in [1, T={self.n_steps_}] "
                            f"(the network reads the observed points), got {t_obs}")
        Y = np.asarray(Y, dtype=np.float64)
        if Y.ndim == 2:
            Y = Y[None]
        if Y.ndim != 3 or Y.shape[-1] != 2 or Y.shape[1] < t or len(Y) == 0:
            raise DataError(f"Y must have shape (B, >= t_obs={t}, 2), got {Y.shape}")
        bad = np.flatnonzero(~np.isfinite(Y[:, :t]).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"Y has non-finite observed points in queries {bad[:10].tolist()}")
        return Y, t

    def posterior(self, Y: np.ndarray, t_obs: int, class_probs: np.ndarray | None = None,
                  candidates: Sequence[Word] | None = None) -> TrajectoryMixture:
        """The mixture over whole trajectories given the first ``t_obs`` (>= 1) points.

        Observed steps are the observed points with covariance ``obs_noise`` I; each
        component's future is its mean displacement in the world, with per-step blocks
        in ``covs`` and the whole future's covariance as a low-rank factor
        (``future_cov_factor``, ``future_cov_diag``) for coherent samples.
        """
        Y, t = self._check_query(Y, t_obs)
        b, t_all, kk = len(Y), self.n_steps_, self.n_components_
        prior = self._class_log_probs(class_probs, candidates, (b,))
        log_w, mean, factor, noise, origin, rot = self._outputs(Y, t, prior)
        means = np.empty((b, kk, t_all, 2))
        means[:, :, :t] = Y[:, None, :t]
        covs = np.empty((b, kk, t_all, 2, 2))
        covs[:, :, :t] = float(self.obs_noise) * np.eye(2)
        fut_factor = fut_diag = None
        if t < t_all:
            tu, s = t_all - t, self.scale_
            phi = self._projection(tu)[0]  # (Tu, J), orthogonalised
            j, r = phi.shape[1], factor.shape[-1]
            # into the world on the J coefficients first (Tu is larger), then over time
            turn = rot[:, None, None]  # (B, 1, 1, 2, 2)
            mean_w = (turn @ mean[..., None])[..., 0]  # (B, K, J, 2)
            fac_w = turn @ factor.reshape(b, kk, j, 2, r)  # (B, K, J, 2, r)
            ahead = velocity_extrapolation(Y, t, None, tu)  # in the world
            means[:, :, t:] = (Y[:, t - 1][:, None, None, :] + ahead[:, None]
                               + s * (phi @ mean_w))
            f = (phi @ fac_w.reshape(b, kk, j, 2 * r)).reshape(b, kk, tu, 2, r) * s
            v = noise * s * s
            xx = np.einsum("...r,...r->...", f[..., 0, :], f[..., 0, :]) + v[..., None]
            xy = np.einsum("...r,...r->...", f[..., 0, :], f[..., 1, :])
            yy = np.einsum("...r,...r->...", f[..., 1, :], f[..., 1, :]) + v[..., None]
            covs[:, :, t:] = np.stack([np.stack([xx, xy], -1), np.stack([xy, yy], -1)], -2)
            fut_factor, fut_diag = f.reshape(b, kk, 2 * tu, r), v
        cls = np.full(kk, -1) if self._naive else self.component_class_.copy()
        return TrajectoryMixture(log_weights=log_w, means=means, covs=covs,
                                 component_class=cls, classes=list(self.classes_), t_obs=t,
                                 future_cov_factor=fut_factor, future_cov_diag=fut_diag)

    def future_log_likelihood(self, X: np.ndarray, horizons: Sequence[int],
                              class_probs: np.ndarray | None = None,
                              candidates: Sequence[Word] | None = None) -> np.ndarray:
        """(M, H) log p(x_{t+1..T} | x_{1..t}) of tracks ``X`` at each horizon t (nats,
        metres): the exact density of the mixture :meth:`posterior` gives."""
        self._check_fitted()
        X = self._check_X(X)
        hs = [int(h) for h in horizons]
        if not hs or min(hs) < 1 or max(hs) >= self.n_steps_:
            raise DataError(f"horizons must lie in [1, T-1={self.n_steps_ - 1}], got {hs}")
        m = len(X)
        prior = self._class_log_probs(class_probs, candidates, (m, len(hs)))
        windows = self._windows(X, hs, prior, np.zeros(m, dtype=np.int64),
                                self.frame_ == "heading")
        with torch_threads(self.num_threads), torch.no_grad():
            ll = window_log_likelihood(self.network_, windows).double().numpy()
        n_dims = 2.0 * windows["n_future"].double().numpy()
        ll = (ll - math.log(self.scale_)) * n_dims
        return ll.reshape(len(hs), m).T

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """Tensors and plain types only, loadable with ``torch.load(weights_only=True)``."""
        self._check_fitted()
        params = self.get_params()
        params["hidden_sizes"] = [int(h) for h in params["hidden_sizes"]]
        params["log_dir"] = None if params["log_dir"] is None else str(params["log_dir"])
        return {
            "format": FORMAT, "version": FORMAT_VERSION, "naive": self._naive,
            "params": params,
            "classes": [list(w) for w in self.classes_],
            "class_log_prior": torch.as_tensor(self.class_log_prior_, dtype=torch.float64),
            "component_class": torch.as_tensor(self.component_class_, dtype=torch.long),
            "n_steps": int(self.n_steps_),
            "scale": float(self.scale_),
            "frame": str(self.frame_),
            "feature_mean": torch.as_tensor(self.feature_mean_, dtype=torch.float64),
            "feature_scale": torch.as_tensor(self.feature_scale_, dtype=torch.float64),
            "n_epochs": int(self.n_epochs_), "best_epoch": int(self.best_epoch_),
            "initial_val_nll": float(self.initial_val_nll_),
            "best_val_nll": float(self.best_val_nll_),
            "val_nll_history": [[int(k), float(v)] for k, v in self.val_nll_history_.items()],
            "frame_scores": [[str(k), float(v)] for k, v in self.frame_scores_.items()],
            "validation_source": str(self.validation_source_),
            "state_dict": {k: v.detach().cpu().clone()
                           for k, v in self.network_.state_dict().items()},
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "model dict") -> ConditionalMDN:
        """Inverse of :meth:`to_dict`, checked: a bad entry is a ModelFileError naming it."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(f"{source}: not a {FORMAT} model (found format {found!r})")
        if data.get("version") != FORMAT_VERSION or data.get("naive") is not cls._naive:
            raise ModelFileError(f"{source}: {FORMAT} version {data.get('version')!r} "
                                 f"(naive={data.get('naive')!r}); this topotorch reads "
                                 f"version {FORMAT_VERSION} of a {cls.__name__}")
        try:
            params = dict(data["params"])
            unknown = set(params) - set(cls._get_param_names())
            if unknown:
                raise ModelFileError(f"{source}: unknown hyperparameters {sorted(unknown)}")
            params["hidden_sizes"] = tuple(params["hidden_sizes"])
            model = cls(**params)
            model._validate_params()
            model.classes_ = [tuple(int(a) for a in w) for w in data["classes"]]
            model.class_log_prior_ = data["class_log_prior"].double().numpy().copy()
            model.n_steps_ = int(data["n_steps"])
            model.component_class_ = data["component_class"].long().numpy().copy()
            model.n_components_ = len(model.component_class_)
            model.scale_ = float(data["scale"])
            model.frame_ = str(data["frame"])
            model.feature_mean_ = data["feature_mean"].double().numpy().copy()
            model.feature_scale_ = data["feature_scale"].double().numpy().copy()
            model.n_epochs_, model.best_epoch_ = int(data["n_epochs"]), int(data["best_epoch"])
            model.initial_val_nll_ = float(data["initial_val_nll"])
            model.best_val_nll_ = float(data["best_val_nll"])
            model.val_nll_history_ = {int(k): float(v) for k, v in data["val_nll_history"]}
            model.frame_scores_ = {str(k): float(v) for k, v in data["frame_scores"]}
            model.validation_source_ = str(data["validation_source"])
            checks = {
                "class_log_prior": model.class_log_prior_.shape == (model._n_classes(),)
                and np.isclose(np.logaddexp.reduce(model.class_log_prior_), 0.0),
                "component_class": model.component_class_.ndim == 1 and sorted(
                    set(model.component_class_.tolist())) == list(range(model._n_classes())),
                "n_steps": model.n_steps_ >= 2,
                "scale": math.isfinite(model.scale_) and model.scale_ > 0,
                "frame": model.frame_ in FRAMES[1:],
                "feature_mean": model.feature_mean_.shape == (
                    n_features(int(model.history), bool(model.absolute)),)
                and np.isfinite(model.feature_mean_).all(),
                "feature_scale": model.feature_scale_.shape == model.feature_mean_.shape
                and bool((model.feature_scale_ > 0).all())
                and np.isfinite(model.feature_scale_).all(),
            }
            bad = [k for k, ok in checks.items() if not ok]
            if bad:
                raise ModelFileError(f"{source}: {FORMAT}: bad {bad[0]}")
            network = model._network(len(model.feature_mean_))
            network.load_state_dict(data["state_dict"])
            if not all(bool(torch.isfinite(v).all()) for v in network.state_dict().values()):
                raise ModelFileError(f"{source}: {FORMAT}: non-finite network weights")
            model.network_ = network.eval()
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
            raise ModelFileError(f"{source}: malformed {FORMAT} model: {err}") from None
        return model

    def save(self, path: str | os.PathLike) -> None:
        """Write the fitted model to one model file (:func:`topotorch.io.save_component`)."""
        self._check_fitted()
        save_component(path, self)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ConditionalMDN:
        """Read a file written by :meth:`save`; a bad file raises ModelFileError naming it."""
        return load_component(path, cls)


def allocate_components(sizes: np.ndarray, per_class: int, allocation: str) -> np.ndarray:
    """(C,) components per class: ``per_class`` each (fixed), or ``per_class * C`` shared in
    proportion to the class sizes, one at least, by largest remainders (proportional)."""
    sizes = np.asarray(sizes, dtype=np.float64)
    c = len(sizes)
    if allocation == "fixed" or c == 1:
        return np.full(c, int(per_class))
    total = int(per_class) * c
    share = (total - c) * sizes / sizes.sum()  # beyond the one every class gets
    counts = 1 + np.floor(share).astype(int)
    left = total - int(counts.sum())
    order = np.argsort(-(share - np.floor(share)), kind="stable")
    counts[order[:left]] += 1
    return counts


class NaiveMDN(ConditionalMDN):
    """The conditional MDN without topology: one class, ``n_components`` in all, trained
    and scored as :class:`ConditionalMDN` is (its naive twin, as the naive GMM is the
    GMM's). Words and class probabilities are accepted and ignored."""

    _naive: ClassVar[bool] = True

    @classmethod
    def matching(cls, expert: ConditionalMDN, **changes) -> NaiveMDN:
        """The twin of a fitted ``expert``: its settings, its total number of components."""
        check_is_fitted(expert, "n_components_")
        params = {**expert.get_params(deep=False), "n_components": int(expert.n_components_)}
        return cls(**{**params, **changes})
