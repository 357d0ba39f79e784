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

so that the observed points also inform the class, as the GMM's marginal
likelihood does. By default (``prefix_evidence="sequential"``) P(Y_obs | h) is
the chain rule prod_s p(y_s | y_1..y_{s-1}, h), each factor the network's own
prediction of step s at horizon s, with the observation noise sigma^2 I added
to its covariance. ``"unconditioned"`` scores the prefix under the t = 0
prediction instead; with steps independent within a component it counts
strongly correlated steps as independent evidence and is overconfident.
``"none"`` drops the term.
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

from topotorch.errors import ConfigError, DataError, ModelFileError
from topotorch.lowlevel._mdn_data import MDNDataModule
from topotorch.lowlevel.base import LowLevelExpert, check_fit_extras, group_by_class
from topotorch.lowlevel.mixture import TrajectoryMixture, torch_threads
from topotorch.topology.words import Word, reduce

__all__ = [
    "EVIDENCE",
    "ClassConditionedMDN",
    "MDNNetwork",
    "MDNSystem",
    "ModelFileError",
    "horizon_inputs",
    "mixture_distribution",
    "trajectory_log_prob",
]

log = logging.getLogger(__name__)

FORMAT = "topotorch.ClassConditionedMDN"
FORMAT_VERSION = 1
# |correlation| of a full 2x2 block stays below this, so that its smallest
# eigenvalue is at least (1 - MAX_CORR) * min_scale^2.
MAX_CORR = 0.95
EVIDENCE = ("sequential", "unconditioned", "none")
# Rows per network call at prediction time (bounds memory for many queries x classes x steps).
CHUNK_ROWS = 8192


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
        hidden_sizes: Sequence[int] = (128, 128),
        embedding_dim: int = 16,
        covariance: str = "full2x2",
        min_scale: float = 1e-3,
    ) -> None:
        super().__init__()
        if covariance not in ("diag", "full2x2"):
            raise ConfigError(f"covariance must be 'diag' or 'full2x2', got {covariance!r}")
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

    def __init__(
        self,
        network: MDNNetwork,
        lr: float = 1e-3,
        noise_std: float = 0.0,
        lr_patience: int = 0,
    ) -> None:
        super().__init__()
        self.network = network
        self.lr = float(lr)
        self.noise_std = float(noise_std)
        self.lr_patience = int(lr_patience)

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

    def configure_optimizers(self) -> Any:
        optimizer = torch.optim.Adam(self.parameters(), lr=self.lr)
        if self.lr_patience <= 0:
            return optimizer
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, factor=0.5, patience=self.lr_patience
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "monitor": "val_nll", "interval": "epoch"},
        }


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
        prefix_evidence: how P(Y_obs | h) enters the weights: ``"sequential"``,
            ``"unconditioned"`` or ``"none"`` (see the module doc).
        max_epochs, batch_size, lr, patience: training; early stopping watches
            the validation NLL with ``patience`` epochs, and the best epoch's
            weights are kept.
        lr_patience: halve the learning rate after this many epochs without a
            better validation NLL (0: constant rate; needs validation).
        val_fraction: without validation tracks given to ``fit``, the share
            of the training trajectories held out for early stopping (0: no
            validation, train for ``max_epochs``). Ignored when ``fit`` gets
            ``X_val``.
        seed: seeds the split, the initialisation, the batches and the horizons.
        accelerator, devices, enable_progress_bar: passed to Lightning's Trainer.
        min_class_size: classes with fewer trajectories get no model (warning).
        num_threads: torch intra-op threads while training and predicting,
            restored afterwards (None: leave torch's setting). The network is
            small; a second thread gains little and, on a busy machine, makes
            every step wait for a free core (measured 10x slower).

    Learned attributes: ``classes_``, ``class_counts_``, ``n_components_``
    (K x number of classes), ``n_steps_``, ``center_`` (2,) and ``scale_``
    (the normaliser, metres), ``network_``, ``n_epochs_``, ``best_epoch_``,
    ``best_val_nll_`` (per step, normalised units), ``validation_source_``
    (``"validation"``: the given validation tracks chose the epoch;
    ``"holdout"``: the internal ``val_fraction`` split; ``"none"``), ``n_fallbacks_``
    (queries whose candidates had no modelled mass left, so the training class
    frequencies were used).
    """

    def __init__(
        self,
        n_components: int = 3,
        hidden_sizes: Sequence[int] = (128, 128),
        embedding_dim: int = 16,
        min_scale: float = 0.01,
        covariance: str = "full2x2",
        obs_noise: float = 0.1,
        prefix_evidence: str = "sequential",
        max_epochs: int = 300,
        batch_size: int = 128,
        lr: float = 2e-3,
        patience: int = 20,
        lr_patience: int = 0,
        val_fraction: float = 0.2,
        seed: int = 0,
        accelerator: str = "auto",
        devices: int | str = 1,
        enable_progress_bar: bool = False,
        min_class_size: int = 2,
        num_threads: int | None = 1,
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
        self.lr_patience = lr_patience
        self.val_fraction = val_fraction
        self.seed = seed
        self.accelerator = accelerator
        self.devices = devices
        self.enable_progress_bar = enable_progress_bar
        self.min_class_size = min_class_size
        self.num_threads = num_threads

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
            raise ConfigError(f"n_components must be >= 1, got {self.n_components}")
        if self.covariance not in ("diag", "full2x2"):
            raise ConfigError(f"covariance must be 'diag' or 'full2x2', got {self.covariance!r}")
        if not (math.isfinite(self.min_scale) and self.min_scale > 0):
            raise ConfigError(f"min_scale must be a positive length (m), got {self.min_scale}")
        if not (math.isfinite(self.obs_noise) and self.obs_noise >= 0):
            raise ConfigError(f"obs_noise must be a variance >= 0 in m^2, got {self.obs_noise}")
        if self.prefix_evidence not in EVIDENCE:
            raise ConfigError(
                f"prefix_evidence must be one of {EVIDENCE}, got {self.prefix_evidence!r}"
            )
        if int(self.max_epochs) < 0:
            raise ConfigError(f"max_epochs must be >= 0, got {self.max_epochs}")
        if int(self.patience) < 1:
            raise ConfigError(f"patience must be >= 1, got {self.patience}")
        if any(int(h) < 1 for h in self.hidden_sizes):
            raise ConfigError(f"hidden_sizes must be positive, got {self.hidden_sizes}")

    # -- fitting --------------------------------------------------------------------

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
            the kept epoch watch their NLL, and every training track trains.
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
        xv, wv, _ = check_fit_extras(X, X_val, words_val, valid, "ClassConditionedMDN")
        classes, groups = group_by_class(words, int(self.min_class_size), "ClassConditionedMDN")
        kept = {w: len(groups[w]) for w in classes}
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

        x_val = labels_val = None
        if xv is not None:
            val_rows = np.array([i for i, w in enumerate(wv) if w in index], dtype=int)
            if len(val_rows) < len(xv):
                log.info(
                    "ClassConditionedMDN: %d of %d validation tracks are of classes without "
                    "a model and do not validate",
                    len(xv) - len(val_rows),
                    len(xv),
                )
            if len(val_rows):
                x_val = ((xv[val_rows] - self.center_) / self.scale_).astype(np.float32)
                labels_val = np.array([index[wv[i]] for i in val_rows], dtype=np.int64)
            else:
                log.info(
                    "ClassConditionedMDN: no usable validation tracks; holding out "
                    "val_fraction=%s of the training tracks instead",
                    self.val_fraction,
                )

        L.seed_everything(int(self.seed), workers=True, verbose=False)
        network = self._build_network()
        data = MDNDataModule(
            ((Xk - self.center_) / self.scale_).astype(np.float32),
            labels,
            batch_size=self.batch_size,
            val_fraction=self.val_fraction,
            seed=self.seed,
            X_val=x_val,
            labels_val=labels_val,
        )
        self.validation_source_ = data.validation_source
        system = MDNSystem(
            network,
            lr=self.lr,
            noise_std=math.sqrt(self.obs_noise) / self.scale_,
            lr_patience=int(self.lr_patience) if data.has_validation else 0,
        )
        keep = _KeepBest()
        callbacks: list[Callback] = [keep]
        if data.has_validation:
            callbacks.append(EarlyStopping(monitor="val_nll", patience=int(self.patience)))
        self.n_epochs_ = 0
        if int(self.max_epochs) > 0:
            with self._threads():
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
        # Lightning's banner lines ("GPU available", tips) are noise inside a pipeline
        chatty = [logging.getLogger(n) for n in ("lightning.pytorch", "lightning.fabric")]
        levels = [lg.level for lg in chatty]
        for lg in chatty:
            lg.setLevel(logging.WARNING)
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            # Small in-memory tensors: worker processes would cost more than they save.
            warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
            warnings.filterwarnings("ignore", message=r".*smaller than the logging interval.*")
            warnings.filterwarnings("ignore", message=r".*treespec.*")  # Lightning vs torch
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
                for lg, level in zip(chatty, levels, strict=True):
                    lg.setLevel(level)
        return int(trainer.current_epoch)

    def _threads(self):
        return torch_threads(self.num_threads)

    def _check_fitted(self) -> None:
        if not hasattr(self, "network_"):
            raise NotFittedError("ClassConditionedMDN is not fitted: call fit(X, words) first")

    # -- prediction -----------------------------------------------------------------

    @torch.no_grad()
    def _network_rows(
        self, x: torch.Tensor, horizons: torch.Tensor, labels: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The network on rows of normalised trajectories, in chunks to bound memory."""
        outs = []
        for i in range(0, len(x), CHUNK_ROWS):
            sl = slice(i, i + CHUNK_ROWS)
            prefix, mask, frac = horizon_inputs(x[sl], horizons[sl])
            outs.append(self.network_(prefix, mask, frac, labels[sl]))
        return tuple(torch.cat(parts) for parts in zip(*outs, strict=True))  # type: ignore[return-value]

    def _normalised(self, Y: np.ndarray, t_max: int) -> torch.Tensor:
        """(B, T, 2) float32 network input: the first ``t_max`` points of Y, zeros after."""
        x = torch.zeros((Y.shape[0], self.n_steps_, 2), dtype=torch.float32)
        if t_max > 0:
            x[:, :t_max] = torch.as_tensor((Y[:, :t_max] - self.center_) / self.scale_)
        return x

    def _to_metres(
        self, means: torch.Tensor, scales: torch.Tensor, corr: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Means and 2x2 covariance blocks in metres, float64."""
        means = means.double() * self.scale_ + torch.as_tensor(self.center_)
        tril = scale_tril(scales.double() * self.scale_, corr.double())
        return means, tril @ tril.transpose(-1, -2)

    def _predict(
        self, x: torch.Tensor, t_obs: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every class's prediction for every query at horizon ``t_obs``, metres, float64.

        ``x`` is the normalised input (B, T, 2). Returns log weights (B, C, K),
        means (B, C, K, T, 2) and covariance blocks (B, C, K, T, 2, 2).
        """
        n_queries, n_classes, n_steps = x.shape[0], len(self.classes_), self.n_steps_
        k = int(self.n_components)
        rows = n_queries * n_classes
        log_w, means, scales, corr = self._network_rows(
            x.repeat_interleave(n_classes, dim=0),
            torch.full((rows,), t_obs, dtype=torch.long),
            torch.arange(n_classes).repeat(n_queries),
        )
        means, covs = self._to_metres(means, scales, corr)
        return (
            log_w.double().reshape(n_queries, n_classes, k),
            means.reshape(n_queries, n_classes, k, n_steps, 2),
            covs.reshape(n_queries, n_classes, k, n_steps, 2, 2),
        )

    def _log_evidence(self, Y: np.ndarray, x: torch.Tensor, t_max: int) -> torch.Tensor:
        """(B, C, t_max + 1): log P(Y_1..t | h) for every t up to ``t_max`` (0 at t = 0).

        ``"sequential"``: the chain rule, prod_s p(y_s | y_<s, h), each factor
        the network's prediction of step s at horizon s with sigma^2 I added.
        ``"unconditioned"``: the t = 0 prediction, steps independent within a
        component. ``"none"``: zero.
        """
        n_queries, n_classes = Y.shape[0], len(self.classes_)
        out = torch.zeros((n_queries, n_classes, t_max + 1), dtype=torch.float64)
        if t_max == 0 or self.prefix_evidence == "none":
            return out
        noise = float(self.obs_noise) * torch.eye(2, dtype=torch.float64)
        y = torch.as_tensor(Y[:, :t_max], dtype=torch.float64)  # (B, t, 2)
        if self.prefix_evidence == "unconditioned":
            log_w0, mu0, cov0 = (a[0] for a in self._predict(x[:1], 0))  # (C, K, ...)
            step = MultivariateNormal(
                mu0[:, :, :t_max], covariance_matrix=cov0[:, :, :t_max] + noise
            )
            per_step = step.log_prob(y[:, None, None])  # (B, C, K, t)
            cum = torch.cumsum(per_step, dim=-1) + log_w0[None, :, :, None]
            out[:, :, 1:] = torch.logsumexp(cum, dim=2)
            return out
        # Rows (query, class, step s): predict step s from the s points before it.
        b, c, s = torch.meshgrid(
            torch.arange(n_queries), torch.arange(n_classes), torch.arange(t_max), indexing="ij"
        )
        b, c, s = b.reshape(-1), c.reshape(-1), s.reshape(-1)
        per_row = torch.empty(len(b), dtype=torch.float64)
        for i in range(0, len(b), CHUNK_ROWS):
            sl = slice(i, i + CHUNK_ROWS)
            bi, ci, si = b[sl], c[sl], s[sl]
            log_w, means, scales, corr = self._network_rows(x[bi], si, ci)
            rows = torch.arange(len(bi))
            mu, cov = self._to_metres(
                means[rows, :, si], scales[rows, :, si], corr[rows, :, si]
            )  # (R, K, 2), (R, K, 2, 2)
            dist = MultivariateNormal(mu, covariance_matrix=cov + noise)
            per_row[sl] = torch.logsumexp(log_w.double() + dist.log_prob(y[bi, si][:, None]), -1)
        out[:, :, 1:] = torch.cumsum(per_row.reshape(n_queries, n_classes, t_max), dim=-1)
        return out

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
            raise DataError(
                f"class_probs must have shape (B, C) = ({n_queries}, {len(cands)}) "
                f"for {n_queries} queries and {len(cands)} candidates, got {probs.shape}"
            )
        bad = np.flatnonzero(~(np.isfinite(probs) & (probs >= 0)).all(axis=1))
        if bad.size:
            raise DataError(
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

    def _check_queries(self, Y: np.ndarray, t_max: int) -> np.ndarray:
        self._check_fitted()
        if self.prefix_evidence not in EVIDENCE:
            raise ConfigError(
                f"prefix_evidence must be one of {EVIDENCE}, got {self.prefix_evidence!r}"
            )
        Y = np.asarray(Y, dtype=np.float64)
        if not 0 <= t_max <= self.n_steps_:
            raise DataError(f"t_obs must be in [0, {self.n_steps_}], got {t_max}")
        if Y.ndim != 3 or Y.shape[-1] != 2 or Y.shape[1] < t_max:
            raise DataError(f"Y must have shape (B, >= t_obs={t_max}, 2), got {Y.shape}")
        bad = np.flatnonzero(~np.isfinite(Y[:, :t_max]).all(axis=(1, 2)))
        if bad.size:
            raise DataError(f"Y has non-finite observed points in queries {bad[:10].tolist()}")
        return Y

    @torch.no_grad()
    def _mixture(self, x: torch.Tensor, t_obs: int, log_class: torch.Tensor) -> TrajectoryMixture:
        """The posterior at ``t_obs`` given (B, C) unnormalised class log weights."""
        log_pi, means, covs = self._predict(x, t_obs)
        n_queries, n_classes, k = log_pi.shape
        log_w = (log_class[:, :, None] + log_pi).reshape(n_queries, -1)
        # shift by the row maximum first: with a huge evidence the log-sum's log(K) would
        # be lost to rounding
        top = log_w.max(dim=1, keepdim=True).values
        log_w = log_w - torch.where(torch.isfinite(top), top, torch.zeros_like(top))
        log_w = log_w - torch.logsumexp(log_w, dim=1, keepdim=True)
        bad = ~(
            ~torch.isnan(log_w).any(1)
            & torch.isfinite(means.reshape(n_queries, -1)).all(1)
            & torch.isfinite(covs.reshape(n_queries, -1)).all(1)
        )
        if bad.any():
            # points far outside the training data overflow the network or the evidence
            rows = torch.nonzero(bad)[:, 0][:10].tolist()
            raise DataError(
                f"Y: observed points of queries {rows} are too far from the training data "
                f"to condition on (largest |coordinate| {float(x[bad].abs().max()):.3g} "
                "training scales from its centre)"
            )
        # t_obs set, no future factor: components keep no cross-step correlation, so
        # samples draw each unobserved step from its own 2x2 block
        return TrajectoryMixture(
            log_weights=log_w.numpy(),
            means=means.reshape(n_queries, n_classes * k, self.n_steps_, 2).numpy(),
            covs=covs.reshape(n_queries, n_classes * k, self.n_steps_, 2, 2).numpy(),
            component_class=np.repeat(np.arange(n_classes), k),
            classes=list(self.classes_),
            t_obs=int(t_obs),
        )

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
        t_obs = int(t_obs)
        Y = self._check_queries(Y, t_obs)
        log_prior = torch.as_tensor(self._class_log_probs(class_probs, candidates, len(Y)))
        with self._threads():
            x = self._normalised(Y, t_obs)
            evidence = self._log_evidence(Y, x, t_obs)[:, :, t_obs]
            return self._mixture(x, t_obs, log_prior + evidence)

    def _iter_mixtures(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None,
        candidates: Sequence[Word] | None,
    ):
        """Yield ``(j, TrajectoryMixture)`` per horizon; the prefix evidence is computed once."""
        horizons = [int(t) for t in horizons]
        if not horizons:
            return
        if min(horizons) < 0:
            raise DataError(f"t_obs must be in [0, {self.n_steps_}], got {min(horizons)}")
        t_max = max(horizons)
        Y = self._check_queries(Y, t_max)
        if class_probs is not None:
            class_probs = np.asarray(class_probs, dtype=np.float64)
            if class_probs.ndim != 3 or class_probs.shape[:2] != (len(Y), len(horizons)):
                raise DataError(
                    f"class_probs must have shape (B, H, C) = ({len(Y)}, {len(horizons)}, C), "
                    f"got {class_probs.shape}"
                )
        x_full = self._normalised(Y, t_max)
        evidence = self._log_evidence(Y, x_full, t_max)
        for j, t in enumerate(horizons):
            probs = None if class_probs is None else class_probs[:, j, :]
            log_prior = torch.as_tensor(self._class_log_probs(probs, candidates, len(Y)))
            # The network masks steps >= t, so the full input serves every horizon.
            yield j, self._mixture(x_full, t, log_prior + evidence[:, :, t])

    def posterior_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
    ) -> list[TrajectoryMixture]:
        """One posterior per horizon; ``class_probs`` is (B, H, C) or None."""
        with self._threads():
            return [mix for _, mix in self._iter_mixtures(Y, horizons, class_probs, candidates)]

    def stream_grid(
        self,
        Y: np.ndarray,
        horizons: Sequence[int],
        class_probs: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        full_class_probs: np.ndarray | None = None,
    ):
        """All horizons at once: ``(log_w (B, H, K), log_w_full (B, K), per_horizon)``.

        The form :func:`topotorch.metrics.horizon_metrics` uses (as
        ``ClassGMM.stream_grid``). ``log_w_full`` are the weights given all T
        points of Y under ``full_class_probs`` (B, C) (None: training
        frequencies); ``per_horizon`` yields ``(j, means (B, K, T, 2), covs
        (B, K, T, 2, 2))`` in increasing horizon order, ``j`` indexing
        ``horizons``. The prefix evidence is computed once for all horizons.
        """
        hs = [int(t) for t in horizons]
        if not hs or min(hs) < 0:
            raise DataError(f"horizons must be non-empty ints in [0, {self.n_steps_}], got {hs}")
        n_steps = self.n_steps_
        Y = self._check_queries(Y, n_steps)
        if class_probs is not None:
            class_probs = np.asarray(class_probs, dtype=np.float64)
            if class_probs.ndim != 3 or class_probs.shape[:2] != (len(Y), len(hs)):
                raise DataError(
                    f"class_probs must have shape (B, H, C) = ({len(Y)}, {len(hs)}, C), "
                    f"got {class_probs.shape}"
                )
        for t in hs:
            if t > n_steps:
                raise DataError(f"t_obs must be in [0, {n_steps}], got {t}")
        with self._threads():
            x = self._normalised(Y, n_steps)
            evidence = self._log_evidence(Y, x, n_steps)
            log_class = []
            for j, t in enumerate(hs):
                probs = None if class_probs is None else class_probs[:, j, :]
                prior = self._class_log_probs(probs, candidates, len(Y))
                log_class.append(torch.as_tensor(prior) + evidence[:, :, t])
            log_w = np.stack(
                [self._mixture(x, t, lc).log_weights for t, lc in zip(hs, log_class, strict=True)],
                axis=1,
            )
            prior_full = self._class_log_probs(full_class_probs, candidates, len(Y))
            full = self._mixture(x, n_steps, torch.as_tensor(prior_full) + evidence[:, :, -1])

        def per_horizon():
            # Means and covariances are recomputed here so memory stays one horizon's worth.
            for j in np.argsort(hs, kind="stable"):
                with self._threads():
                    mix = self._mixture(x, hs[j], log_class[j])
                yield int(j), mix.means, mix.covs

        return log_w, full.log_weights, per_horizon()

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
            with self._threads():
                out[ok] = self._nll_rows(X[ok], labels[ok], int(t_obs))
        return out

    @torch.no_grad()
    def _nll_rows(self, X: np.ndarray, labels: np.ndarray, t_obs: int) -> np.ndarray:
        xs = torch.as_tensor((X - self.center_) / self.scale_)  # float64
        horizons = torch.full((len(xs),), t_obs, dtype=torch.long)
        prefix, mask, frac = horizon_inputs(xs.float(), horizons)
        outs = self.network_(prefix, mask, frac, torch.as_tensor(labels))
        dist = mixture_distribution(*(o.double() for o in outs), full=self.network_.full)
        per_step = -dist.log_prob(xs).numpy() / self.n_steps_
        # Back from normalised units to metres: the density scales by 1/scale per dimension.
        return per_step + 2.0 * math.log(self.scale_)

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
            "validation_source": str(getattr(self, "validation_source_", "unknown")),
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
            # absent from files written before validation splits: unknown
            model.validation_source_ = str(data.get("validation_source", "unknown"))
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
            raise ModelFileError(f"model file {path} does not exist") from None
        except Exception as err:  # torch raises many types for a bad file; all mean the same
            raise ModelFileError(f"{path}: cannot read as a {FORMAT} model file: {err}") from err
        return cls.from_dict(data, source=str(path))
