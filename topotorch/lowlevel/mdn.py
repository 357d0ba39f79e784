"""A class-conditioned mixture density network over whole trajectories.

For a homotopy class h (an embedding of its index) and an observed prefix
(zero-padded to T points, with a mask channel and the horizon fraction t/T),
the network outputs K Gaussian components over the whole trajectory: log
weights pi_k(h, Y_obs), mean trajectories and per-step 2x2 (or diagonal)
covariances, steps independent within a component. It is trained with
Lightning on the NLL of the whole true trajectory under its true class, over
horizons drawn at random per sample (t = 0 .. T).

A query's posterior weights are, in log space,

    log w(h, k) = log P(h | p) + log P(Y_obs | h) + log pi_k(h, Y_obs) + const,

where P(Y_obs | h) is the likelihood of the observed points under the class's
unconditioned (t = 0) prediction with the observation noise sigma^2 I added to
each step, so that the observed points also inform the class (as the GMM's
marginal likelihood does). ``prefix_evidence=False`` drops that term.
"""

from __future__ import annotations

import copy
import inspect
import logging
import math
import os
import tempfile
import warnings
from collections.abc import Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, EarlyStopping
from sklearn.exceptions import NotFittedError
from torch import nn
from torch.distributions import (
    Categorical,
    Independent,
    MixtureSameFamily,
    MultivariateNormal,
    Normal,
)

from topotorch.errors import ModelFileError
from topotorch.lowlevel._mdn_data import MDNDataModule
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.lowlevel.mixture import TrajectoryMixture
from topotorch.topology.words import Word, reduce

__all__ = ["ClassConditionedMDN", "MDNNetwork", "MDNSystem", "ModelFileError"]

log = logging.getLogger(__name__)

FORMAT = "topotorch.ClassConditionedMDN"
FORMAT_VERSION = 1
# |correlation| of a full 2x2 block stays below this, so that its smallest
# eigenvalue is at least (1 - MAX_CORR) * min_scale^2.
MAX_CORR = 0.95


# ----------------------------------------------------------------------------- network


class MDNNetwork(nn.Module):
    """Class embedding + MLP over the masked prefix -> K components over T steps.

    Inputs, all in normalised coordinates: ``prefix`` (B, T, 2), zero beyond
    the horizon; ``mask`` (B, T), 1 on observed steps; ``frac`` (B,), t/T;
    ``labels`` (B,) class indices. Outputs ``log_weights`` (B, K), ``means``
    (B, K, T, 2), ``scales`` (B, K, T, 2) >= ``min_scale`` and ``corr``
    (B, K, T), zero for diagonal covariances.
    """

    def __init__(
        self,
        n_classes: int,
        n_steps: int,
        n_components: int = 3,
        hidden_sizes: Sequence[int] = (256, 256),
        embedding_dim: int = 16,
        covariance: str = "full2x2",
        min_scale: float = 1e-3,
    ) -> None:
        super().__init__()
        if covariance not in ("diag", "full2x2"):
            raise ValueError(f"covariance must be 'diag' or 'full2x2', got {covariance!r}")
        self.n_steps = int(n_steps)
        self.n_components = int(n_components)
        self.full = covariance == "full2x2"
        self.min_scale = float(min_scale)
        self.embedding = nn.Embedding(n_classes, embedding_dim)
        layers: list[nn.Module] = []
        width = 3 * self.n_steps + 1 + embedding_dim
        for h in hidden_sizes:
            layers += [nn.Linear(width, int(h)), nn.SiLU()]
            width = int(h)
        self.trunk = nn.Sequential(*layers)
        self.per_step = 5 if self.full else 4  # mean x, y; scale x, y; (correlation)
        self.head_logits = nn.Linear(width, self.n_components)
        self.head_steps = nn.Linear(width, self.n_components * self.n_steps * self.per_step)

    def forward(
        self, prefix: torch.Tensor, mask: torch.Tensor, frac: torch.Tensor, labels: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        b = prefix.shape[0]
        feats = torch.cat(
            [
                (prefix * mask[..., None]).reshape(b, -1),
                mask,
                frac[:, None],
                self.embedding(labels),
            ],
            dim=1,
        )
        z = self.trunk(feats)
        log_weights = torch.log_softmax(self.head_logits(z), dim=-1)
        out = self.head_steps(z).reshape(b, self.n_components, self.n_steps, self.per_step)
        means = out[..., 0:2]
        scales = nn.functional.softplus(out[..., 2:4]) + self.min_scale
        if self.full:
            corr = MAX_CORR * torch.tanh(out[..., 4])
        else:
            corr = torch.zeros_like(out[..., 0])
        return log_weights, means, scales, corr


def scale_tril(scales: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
    """(..., 2, 2) Cholesky factor of [[sx^2, r sx sy], [r sx sy, sy^2]]."""
    sx, sy = scales[..., 0], scales[..., 1]
    zero = torch.zeros_like(sx)
    row0 = torch.stack([sx, zero], dim=-1)
    row1 = torch.stack([corr * sy, sy * torch.sqrt(1.0 - corr * corr)], dim=-1)
    return torch.stack([row0, row1], dim=-2)


def mixture_distribution(
    log_weights: torch.Tensor,
    means: torch.Tensor,
    scales: torch.Tensor,
    corr: torch.Tensor,
    full: bool,
    validate_args: bool | None = None,
) -> MixtureSameFamily:
    """Batch (B,) of mixtures over (T, 2) trajectories, steps independent per component."""
    if full:
        comp = Independent(
            MultivariateNormal(
                means, scale_tril=scale_tril(scales, corr), validate_args=validate_args
            ),
            1,
        )
    else:
        comp = Independent(Normal(means, scales, validate_args=validate_args), 2)
    return MixtureSameFamily(
        Categorical(logits=log_weights, validate_args=validate_args), comp, validate_args=False
    )


def trajectory_log_prob(
    log_weights: torch.Tensor,
    means: torch.Tensor,
    scales: torch.Tensor,
    corr: torch.Tensor,
    x: torch.Tensor,
) -> torch.Tensor:
    """(B,) log-density of trajectories ``x`` (B, T, 2) under the network's mixtures.

    The same density as :func:`mixture_distribution`, with each correlated 2x2
    step written as N(x) N(y | x): two elementwise Normals are several times
    cheaper in training than batched 2x2 triangular solves.
    """
    x = x[:, None]  # (B, 1, T, 2) against (B, K, T, 2)
    sx, sy = scales[..., 0], scales[..., 1]
    dx = x[..., 0] - means[..., 0]
    log_x = Normal(means[..., 0], sx, validate_args=False).log_prob(x[..., 0])
    cond_mean = means[..., 1] + corr * sy * dx / sx
    cond_scale = sy * torch.sqrt(1.0 - corr * corr)
    log_y = Normal(cond_mean, cond_scale, validate_args=False).log_prob(x[..., 1])
    return torch.logsumexp(log_weights + (log_x + log_y).sum(dim=-1), dim=-1)


def horizon_inputs(
    x: torch.Tensor, horizons: torch.Tensor, noise_std: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Masked (optionally noisy) prefix, mask and horizon fraction for each row of ``x``."""
    n_steps = x.shape[1]
    steps = torch.arange(n_steps, device=x.device)
    mask = (steps[None, :] < horizons[:, None]).to(x.dtype)
    prefix = x
    if noise_std > 0:
        prefix = x + noise_std * torch.randn_like(x)
    return prefix * mask[..., None], mask, horizons.to(x.dtype) / n_steps


# ----------------------------------------------------------------------------- Lightning


class MDNSystem(L.LightningModule):
    """Training and validation steps: NLL per step of the whole true trajectory.

    ``noise_std`` (normalised units) perturbs the observed prefix during
    training, so the network learns to condition on observations with the same
    noise the posterior assumes.
    """

    def __init__(self, network: MDNNetwork, lr: float = 1e-3, noise_std: float = 0.0) -> None:
        super().__init__()
        self.network = network
        self.lr = float(lr)
        self.noise_std = float(noise_std)

    def nll(self, x: torch.Tensor, labels: torch.Tensor, horizons: torch.Tensor) -> torch.Tensor:
        """(B,) NLL of ``x`` under its class's prediction, per step (divided by T)."""
        prefix, mask, frac = horizon_inputs(x, horizons, self.noise_std if self.training else 0.0)
        out = self.network(prefix, mask, frac, labels)
        return -trajectory_log_prob(*out, x) / x.shape[1]

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        x, labels = batch
        horizons = torch.randint(0, x.shape[1] + 1, (x.shape[0],), device=x.device)
        loss = self.nll(x, labels, horizons).mean()
        self.log("train_nll", loss, on_step=False, on_epoch=True, batch_size=x.shape[0])
        return loss

    def validation_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        x, labels, horizons = batch
        loss = self.nll(x, labels, horizons).mean()
        self.log("val_nll", loss, on_step=False, on_epoch=True, batch_size=x.shape[0])
        return loss

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.parameters(), lr=self.lr)


class _KeepBest(Callback):
    """Keeps the weights of the epoch with the lowest validation NLL (in memory)."""

    def __init__(self) -> None:
        self.best = math.inf
        self.state: dict[str, torch.Tensor] | None = None
        self.epoch = -1

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        value = trainer.callback_metrics.get("val_nll")
        if value is None:
            return
        value = float(value)
        if value < self.best:
            self.best, self.epoch = value, trainer.current_epoch
            self.state = copy.deepcopy(
                {k: v.detach().cpu() for k, v in pl_module.network.state_dict().items()}
            )


# ----------------------------------------------------------------------------- expert


class ClassConditionedMDN(LowLevelExpert):
    """Mixture density network with K components per homotopy class.

    Args:
        n_components: K, components per class.
        hidden_sizes: widths of the MLP trunk.
        embedding_dim: size of the class embedding.
        min_scale: floor on every per-step standard deviation, in metres.
        covariance: ``"full2x2"`` (correlated x, y per step) or ``"diag"``.
        obs_noise: sigma^2 in m^2, the variance of the observation noise: added
            to the prefix inputs in training and to each step's covariance when
            scoring the prefix.
        prefix_evidence: multiply the weights by P(Y_obs | h) (see module doc).
        max_epochs, batch_size, lr, patience: training; early stopping watches
            the validation NLL with ``patience`` epochs, and the best epoch's
            weights are kept.
        val_fraction: share of the training trajectories held out for
            validation (0: no validation, train for ``max_epochs``).
        seed: seeds the split, the initialisation, the batches and the horizons.
        accelerator, devices, enable_progress_bar: passed to Lightning's Trainer.
        min_class_size: classes with fewer trajectories get no model (warning).

    Learned attributes: ``classes_``, ``class_counts_``, ``n_components_``
    (K x number of classes), ``n_steps_``, ``center_`` (2,) and ``scale_``
    (the normaliser, metres), ``network_``, ``n_epochs_``, ``best_epoch_``,
    ``best_val_nll_`` (per step, normalised units), ``n_fallbacks_``
    (queries whose candidates had no modelled mass left, so the training class
    frequencies were used).
    """

    def __init__(
        self,
        n_components: int = 3,
        hidden_sizes: Sequence[int] = (256, 256),
        embedding_dim: int = 16,
        min_scale: float = 0.01,
        covariance: str = "full2x2",
        obs_noise: float = 0.1,
        prefix_evidence: bool = True,
        max_epochs: int = 300,
        batch_size: int = 128,
        lr: float = 2e-3,
        patience: int = 20,
        val_fraction: float = 0.2,
        seed: int = 0,
        accelerator: str = "auto",
        devices: int | str = 1,
        enable_progress_bar: bool = False,
        min_class_size: int = 2,
    ) -> None:
        self.n_components = n_components
        self.hidden_sizes = hidden_sizes
        self.embedding_dim = embedding_dim
        self.min_scale = min_scale
        self.covariance = covariance
        self.obs_noise = obs_noise
        self.prefix_evidence = prefix_evidence
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.lr = lr
        self.patience = patience
        self.val_fraction = val_fraction
        self.seed = seed
        self.accelerator = accelerator
        self.devices = devices
        self.enable_progress_bar = enable_progress_bar
        self.min_class_size = min_class_size

    # -- parameters -----------------------------------------------------------------

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Hyperparameters as given to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def _check_params(self) -> None:
        if int(self.n_components) < 1:
            raise ValueError(f"n_components must be >= 1, got {self.n_components}")
        if self.covariance not in ("diag", "full2x2"):
            raise ValueError(f"covariance must be 'diag' or 'full2x2', got {self.covariance!r}")
        if not (math.isfinite(self.min_scale) and self.min_scale > 0):
            raise ValueError(f"min_scale must be a positive number of metres, got {self.min_scale}")
        if not (math.isfinite(self.obs_noise) and self.obs_noise >= 0):
            raise ValueError(f"obs_noise must be a variance >= 0 in m^2, got {self.obs_noise}")
        if int(self.max_epochs) < 0:
            raise ValueError(f"max_epochs must be >= 0, got {self.max_epochs}")
        if int(self.patience) < 1:
            raise ValueError(f"patience must be >= 1, got {self.patience}")
        if any(int(h) < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive, got {self.hidden_sizes}")

    # -- fitting --------------------------------------------------------------------

    def fit(self, X: np.ndarray, words: Sequence[Word]) -> ClassConditionedMDN:
        """Fit on trajectories ``X`` (N, T, 2) in metres with their full words."""
        self._check_params()
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 2 or X.shape[1] < 1:
            raise ValueError(f"X must have shape (N, T, 2), got {X.shape}")
        if len(words) != len(X):
            raise ValueError(f"{len(words)} words for {len(X)} trajectories in X")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=(1, 2)))
        if bad.size:
            raise ValueError(f"X has non-finite values in trajectories {bad[:10].tolist()}")
        words = [reduce(w) for w in words]
        counts: dict[Word, int] = {}
        for w in words:
            counts[w] = counts.get(w, 0) + 1
        kept = {w: c for w, c in counts.items() if c >= self.min_class_size}
        skipped = [w for w in counts if w not in kept]
        if skipped:
            log.warning(
                "ClassConditionedMDN: skipping %d classes with fewer than %d trajectories: %s",
                len(skipped),
                self.min_class_size,
                ", ".join(f"{w} ({counts[w]})" for w in skipped[:10]),
            )
        if not kept:
            raise ValueError(
                f"no class has at least min_class_size={self.min_class_size} trajectories"
            )
        classes = sorted(kept, key=lambda w: (-kept[w], len(w), w))
        index = {w: i for i, w in enumerate(classes)}
        rows = np.array([i for i, w in enumerate(words) if w in index], dtype=int)
        labels = np.array([index[words[i]] for i in rows], dtype=np.int64)
        Xk = X[rows]

        self.classes_ = classes
        self.class_counts_ = {w: kept[w] for w in classes}
        self.n_steps_ = X.shape[1]
        self.n_components_ = len(classes) * int(self.n_components)
        self.center_ = Xk.reshape(-1, 2).mean(axis=0)
        spread = float(np.sqrt(((Xk.reshape(-1, 2) - self.center_) ** 2).mean()))
        self.scale_ = spread if spread > 0 else 1.0
        self.n_fallbacks_ = 0

        L.seed_everything(int(self.seed), workers=True, verbose=False)
        network = self._build_network()
        system = MDNSystem(network, lr=self.lr, noise_std=math.sqrt(self.obs_noise) / self.scale_)
        data = MDNDataModule(
            ((Xk - self.center_) / self.scale_).astype(np.float32),
            labels,
            batch_size=self.batch_size,
            val_fraction=self.val_fraction,
            seed=self.seed,
        )
        keep = _KeepBest()
        callbacks: list[Callback] = [keep]
        if data.has_validation:
            callbacks.append(EarlyStopping(monitor="val_nll", patience=int(self.patience)))
        self.n_epochs_ = 0
        if int(self.max_epochs) > 0:
            self.n_epochs_ = self._train(system, data, callbacks)
        if keep.state is not None:
            network.load_state_dict(keep.state)
        self.best_epoch_ = keep.epoch
        self.best_val_nll_ = keep.best if keep.state is not None else float("nan")
        self.network_ = network.cpu().eval()
        return self

    def _build_network(self) -> MDNNetwork:
        return MDNNetwork(
            n_classes=len(self.classes_),
            n_steps=self.n_steps_,
            n_components=int(self.n_components),
            hidden_sizes=tuple(int(h) for h in self.hidden_sizes),
            embedding_dim=int(self.embedding_dim),
            covariance=self.covariance,
            min_scale=float(self.min_scale) / self.scale_,
        )

    def _train(self, system: MDNSystem, data: MDNDataModule, callbacks: list[Callback]) -> int:
        was_deterministic = torch.are_deterministic_algorithms_enabled()
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            # Small in-memory tensors: worker processes would cost more than they save.
            warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
            warnings.filterwarnings("ignore", message=r".*smaller than the logging interval.*")
            trainer = L.Trainer(
                max_epochs=int(self.max_epochs),
                accelerator=self.accelerator,
                devices=self.devices,
                deterministic=True,
                logger=False,
                enable_checkpointing=False,
                enable_progress_bar=bool(self.enable_progress_bar),
                enable_model_summary=False,
                num_sanity_val_steps=0,
                default_root_dir=tmp,
                callbacks=callbacks,
            )
            try:
                trainer.fit(system, datamodule=data)
            finally:
                # Lightning switches deterministic algorithms on for the whole process.
                torch.use_deterministic_algorithms(was_deterministic)
        return int(trainer.current_epoch)

    def _check_fitted(self) -> None:
        if not hasattr(self, "network_"):
            raise NotFittedError("ClassConditionedMDN is not fitted: call fit(X, words) first")

    # -- prediction -----------------------------------------------------------------

    @torch.no_grad()
    def _predict(
        self, Y: np.ndarray | None, t_obs: int, n_queries: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every class's prediction for every query, in metres, float64.

        Returns log weights (B, C, K), means (B, C, K, T, 2) and covariance
        blocks (B, C, K, T, 2, 2).
        """
        n_classes, n_steps = len(self.classes_), self.n_steps_
        x = torch.zeros((n_queries, n_steps, 2), dtype=torch.float32)
        if t_obs > 0 and Y is not None:
            x[:, :t_obs] = torch.as_tensor((Y[:, :t_obs] - self.center_) / self.scale_)
        # Every query against every class in one network call.
        xb = x.repeat_interleave(n_classes, dim=0)
        labels = torch.arange(n_classes).repeat(n_queries)
        horizons = torch.full((n_queries * n_classes,), t_obs, dtype=torch.long)
        prefix, mask, frac = horizon_inputs(xb, horizons)
        log_w, means, scales, corr = self.network_(prefix, mask, frac, labels)
        k = int(self.n_components)
        log_w = log_w.double().reshape(n_queries, n_classes, k)
        means = means.double() * self.scale_ + torch.as_tensor(self.center_)
        means = means.reshape(n_queries, n_classes, k, n_steps, 2)
        tril = scale_tril(scales.double() * self.scale_, corr.double())
        covs = (tril @ tril.transpose(-1, -2)).reshape(n_queries, n_classes, k, n_steps, 2, 2)
        return log_w, means, covs

    def _prefix_log_evidence(self, Y: np.ndarray, t_obs: int) -> torch.Tensor:
        """(B, C) log P(Y_obs | h) under each class's t=0 prediction, noise sigma^2 I added."""
        n_queries, n_classes = Y.shape[0], len(self.classes_)
        if t_obs == 0 or not self.prefix_evidence:
            return torch.zeros((n_queries, n_classes), dtype=torch.float64)
        log_w0, mu0, cov0 = (a[0] for a in self._predict(None, 0, 1))  # (C, K, ...)
        cov = cov0[:, :, :t_obs] + float(self.obs_noise) * torch.eye(2, dtype=torch.float64)
        step = MultivariateNormal(mu0[:, :, :t_obs], covariance_matrix=cov)
        y = torch.as_tensor(Y[:, None, None, :t_obs], dtype=torch.float64)  # (B, 1, 1, t, 2)
        per_comp = step.log_prob(y).sum(dim=-1) + log_w0  # (B, C, K)
        return torch.logsumexp(per_comp, dim=-1)

    def _class_log_probs(
        self, class_probs: np.ndarray | None, candidates: Sequence[Word] | None, n_queries: int
    ) -> np.ndarray:
        """(B, C) log P(h | p) over ``classes_``: unmodelled mass dropped, rows renormalised."""
        n_classes = len(self.classes_)
        counts = np.array([self.class_counts_[w] for w in self.classes_], dtype=np.float64)
        freq = counts / counts.sum()
        if class_probs is None:
            return np.broadcast_to(np.log(freq), (n_queries, n_classes)).copy()
        probs = np.asarray(class_probs, dtype=np.float64)
        cands = self.classes_ if candidates is None else [reduce(w) for w in candidates]
        if probs.shape != (n_queries, len(cands)):
            raise ValueError(
                f"class_probs must have shape (B, C) = ({n_queries}, {len(cands)}) "
                f"for {n_queries} queries and {len(cands)} candidates, got {probs.shape}"
            )
        bad = np.flatnonzero(~(np.isfinite(probs) & (probs >= 0)).all(axis=1))
        if bad.size:
            raise ValueError(
                f"class_probs must be finite and >= 0; rows {bad[:10].tolist()} are not"
            )
        index = {w: i for i, w in enumerate(self.classes_)}
        mapped = np.zeros((n_queries, n_classes))
        for j, w in enumerate(cands):
            i = index.get(w)
            if i is not None:
                mapped[:, i] += probs[:, j]
        total = mapped.sum(axis=1, keepdims=True)
        empty = total[:, 0] <= 0
        if empty.any():
            self.n_fallbacks_ += int(empty.sum())
            log.info(
                "ClassConditionedMDN: %d queries put no probability on a modelled class; "
                "using the training class frequencies",
                int(empty.sum()),
            )
            mapped[empty] = freq
            total[empty] = 1.0
        with np.errstate(divide="ignore"):
            return np.log(mapped / total)

    def posterior(
        self,
        Y: np.ndarray,
        t_obs: int,
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> TrajectoryMixture:
        """Mixture over whole trajectories given the first ``t_obs`` points of ``Y``.

        Components are ordered class by class (``classes_`` order), K each;
        a class with P(h | p) = 0 keeps its components with weight exactly 0.
        """
        self._check_fitted()
        Y = np.asarray(Y, dtype=np.float64)
        t_obs = int(t_obs)
        if not 0 <= t_obs <= self.n_steps_:
            raise ValueError(f"t_obs must be in [0, {self.n_steps_}], got {t_obs}")
        if Y.ndim != 3 or Y.shape[-1] != 2 or Y.shape[1] < t_obs:
            raise ValueError(f"Y must have shape (B, >= t_obs={t_obs}, 2), got {Y.shape}")
        n_queries = Y.shape[0]
        bad = np.flatnonzero(~np.isfinite(Y[:, :t_obs]).all(axis=(1, 2)))
        if bad.size:
            raise ValueError(f"Y has non-finite observed points in queries {bad[:10].tolist()}")
        log_prior = torch.as_tensor(self._class_log_probs(class_probs, candidates, n_queries))
        log_pi, means, covs = self._predict(Y, t_obs, n_queries)
        log_class = log_prior + self._prefix_log_evidence(Y, t_obs)  # (B, C)
        log_w = (log_class[:, :, None] + log_pi).reshape(n_queries, -1)
        log_w = log_w - torch.logsumexp(log_w, dim=1, keepdim=True)
        k = int(self.n_components)
        n_classes = len(self.classes_)
        return TrajectoryMixture(
            log_weights=log_w.numpy(),
            means=means.reshape(n_queries, n_classes * k, self.n_steps_, 2).numpy(),
            covs=covs.reshape(n_queries, n_classes * k, self.n_steps_, 2, 2).numpy(),
            component_class=np.repeat(np.arange(n_classes), k),
            classes=list(self.classes_),
        )

    @torch.no_grad()
    def nll(self, X: np.ndarray, words: Sequence[Word], t_obs: int = 0) -> np.ndarray:
        """(N,) per-step NLL (nats, metres) of each trajectory under its own class's prediction.

        Trajectories of classes without a model get ``inf``.
        """
        self._check_fitted()
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[1:] != (self.n_steps_, 2):
            raise ValueError(f"X must have shape (N, {self.n_steps_}, 2), got {X.shape}")
        if len(words) != len(X):
            raise ValueError(f"{len(words)} words for {len(X)} trajectories in X")
        if not 0 <= int(t_obs) <= self.n_steps_:
            raise ValueError(f"t_obs must be in [0, {self.n_steps_}], got {t_obs}")
        index = {w: i for i, w in enumerate(self.classes_)}
        labels = np.array([index.get(reduce(w), -1) for w in words], dtype=np.int64)
        out = np.full(len(X), np.inf)
        ok = labels >= 0
        if ok.any():
            xs = torch.as_tensor((X[ok] - self.center_) / self.scale_)  # float64
            horizons = torch.full((len(xs),), int(t_obs), dtype=torch.long)
            prefix, mask, frac = horizon_inputs(xs.float(), horizons)
            outs = self.network_(prefix, mask, frac, torch.as_tensor(labels[ok]))
            dist = mixture_distribution(*(o.double() for o in outs), full=self.network_.full)
            per_step = -dist.log_prob(xs).numpy() / self.n_steps_
            # Back from normalised units to metres: the density scales by 1/scale per dim.
            out[ok] = per_step + 2.0 * math.log(self.scale_)
        return out

    # -- persistence ----------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Tensors and plain types only, loadable with ``torch.load(weights_only=True)``."""
        self._check_fitted()
        params = self.get_params()
        params["hidden_sizes"] = [int(h) for h in params["hidden_sizes"]]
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
            model.n_fallbacks_ = 0
            network = model._build_network()
            network.load_state_dict(data["state_dict"])
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
            raise ModelFileError(f"{source}: malformed {FORMAT} model: {err}") from err
        model.network_ = network.eval()
        return model

    def save(self, path: str | os.PathLike) -> None:
        """Write the fitted model to one file (``torch.save`` of :meth:`to_dict`)."""
        torch.save(self.to_dict(), path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ClassConditionedMDN:
        """Read a file written by :meth:`save`; a corrupt or foreign file raises ModelFileError."""
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as err:  # torch raises many types for a bad file; all mean the same
            raise ModelFileError(f"{path}: cannot read as a {FORMAT} model file: {err}") from err
        return cls.from_dict(data, source=str(path))
