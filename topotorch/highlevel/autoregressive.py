"""A tiny GRU language model over letters with start and end tokens, trained with Lightning.

Tokens: the letters of ``alphabet_`` (0..|A|-1), end ``$`` (|A|), start ``^``
(|A|+1, input only) and padding (|A|+2, input only). P(h) is the product of the
network's next-token probabilities over h1..hm and ``$``; P(h | p) is exact: every
candidate is scored once after training (one batched forward pass) and the
common machinery of :class:`HighLevelPredictor` conditions on p.
"""

from __future__ import annotations

import contextlib
import logging
import random
import tempfile
import warnings
from collections.abc import Iterator

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.utilities.warnings import PossibleUserWarning
from lightning.pytorch.callbacks import EarlyStopping
from torch import nn
from torch.nn import functional as F

from topotorch._lightning import make_trainer
from topotorch.errors import ConfigError, ModelFileError
from topotorch.highlevel._datamodule import IGNORE, WordDataModule, pad_batch
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.topology.words import Word

__all__ = ["AutoregressiveSignatureModel", "SignatureGRU", "SignatureLMSystem"]

log = logging.getLogger(__name__)

VALIDATION_SOURCES = ("validation", "holdout")

_CHUNK = 8192  # candidates scored per forward pass; bounds memory only


class SignatureGRU(nn.Module):
    """Embedding -> GRU -> linear logits over the letters and the end token."""

    def __init__(self, n_letters: int, embedding_dim: int = 16, hidden_size: int = 32,
                 num_layers: int = 1):
        super().__init__()
        self.n_letters = n_letters
        self.embed = nn.Embedding(n_letters + 3, embedding_dim, padding_idx=n_letters + 2)
        self.gru = nn.GRU(embedding_dim, hidden_size, num_layers=num_layers, batch_first=True)
        self.out = nn.Linear(hidden_size, n_letters + 1)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, T) input tokens -> (B, T, |A| + 1) logits of the next token."""
        h, _ = self.gru(self.embed(tokens))
        return self.out(h)


def _nll_sum(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return F.cross_entropy(
        logits.reshape(-1, logits.shape[-1]), targets.reshape(-1), ignore_index=IGNORE,
        reduction="sum",
    )


class SignatureLMSystem(pl.LightningModule):
    """Training system: per-token cross-entropy; held-out log-loss per word as ``val_logloss``.

    Keeps a copy of the weights with the best held-out log-loss (``best_state``) and
    the (0-based) epoch they come from (``best_epoch``).
    """

    def __init__(self, network: SignatureGRU, learning_rate: float = 0.01,
                 weight_decay: float = 0.0):
        super().__init__()
        self.network = network
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.best_val = float("inf")
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_epoch = -1
        self._val_sum = 0.0
        self._val_words = 0

    def training_step(self, batch, batch_idx):
        inputs, targets = batch
        n_tokens = (targets != IGNORE).sum().clamp(min=1)
        loss = _nll_sum(self.network(inputs), targets) / n_tokens
        self.log("train_loss", loss, on_step=False, on_epoch=True, batch_size=len(inputs))
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_sum, self._val_words = 0.0, 0

    def validation_step(self, batch, batch_idx):
        inputs, targets = batch
        self._val_sum += float(_nll_sum(self.network(inputs), targets))
        self._val_words += len(inputs)

    def on_validation_epoch_end(self) -> None:
        value = self._val_sum / max(self._val_words, 1)
        self.log("val_logloss", value)
        if value < self.best_val:
            self.best_val = value
            self.best_epoch = int(self.current_epoch)
            self.best_state = {k: v.detach().cpu().clone()
                               for k, v in self.network.state_dict().items()}

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.learning_rate,
                                weight_decay=self.weight_decay)


@contextlib.contextmanager
def _threads(n: int | None) -> Iterator[None]:
    """Run with ``n`` torch intra-op threads (None: leave the setting), restoring it after."""
    before = torch.get_num_threads()
    if n is not None and n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@contextlib.contextmanager
def _quiet_and_isolated() -> Iterator[None]:
    """Silence Lightning's chatter; restore global RNG and determinism flags afterwards."""
    loggers = [logging.getLogger(n) for n in ("lightning.pytorch", "lightning.fabric",
                                              "lightning")]
    levels = [lg.level for lg in loggers]
    # seed_everything reseeds the global generators; give callers theirs back.
    py_state, torch_state = random.getstate(), torch.get_rng_state()
    np_state = np.random.get_state()  # noqa: NPY002 (the legacy global is what it reseeds)
    det = torch.are_deterministic_algorithms_enabled()
    det_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    cudnn = (torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark)
    cuda_states = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None
    try:
        for lg in loggers:
            lg.setLevel(logging.WARNING)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=PossibleUserWarning)
            warnings.filterwarnings("ignore", message=".*does not have many workers.*")
            warnings.filterwarnings("ignore", message=".*GPU available but not used.*")
            warnings.filterwarnings("ignore", message=".*treespec.*")  # Lightning vs torch
            yield
    finally:
        for lg, lv in zip(loggers, levels, strict=True):
            lg.setLevel(lv)
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002
        torch.set_rng_state(torch_state)
        if cuda_states is not None:
            torch.cuda.set_rng_state_all(cuda_states)
        torch.use_deterministic_algorithms(det, warn_only=det_warn)
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = cudnn


class AutoregressiveSignatureModel(HighLevelPredictor):
    """Tiny GRU language model over words, with exact P(h | p) over the candidates.

    Parameters: network size (``embedding_dim``, ``hidden_size``, ``num_layers``),
    training (``learning_rate``, ``weight_decay``, ``batch_size``, ``max_epochs``,
    ``patience`` epochs without validation improvement before stopping,
    ``val_fraction`` of the training words held out for early stopping when ``fit``
    gets no ``validation_words``), ``seed``, ``accelerator``
    (Lightning's, ``"auto"`` by default), ``enable_progress_bar``, ``num_threads``
    (torch intra-op threads while training and scoring, restored afterwards; None
    leaves torch's setting: a network this small gains nothing from more threads and
    slows down several-fold when they compete for shared cores), plus the common ones
    of :class:`HighLevelPredictor`. Inference runs on the CPU in float64.

    ``fit(words, alphabet=None, validation_words=None)``: with validation words (the
    run's validation split, non-empty) early stopping and the kept checkpoint are
    chosen on them and every training word trains; without them a seeded
    ``val_fraction`` of the training words is held out for that (logged at info).

    Learned: ``network_`` (:class:`SignatureGRU`, the weights with the best validation
    log-loss), ``best_val_logloss_`` (nats per word, on the validation data),
    ``n_epochs_`` (epochs trained), ``best_epoch_`` (0-based epoch of the kept weights),
    ``validation_source_`` (which data chose them: ``"validation"`` for the given
    validation words, ``"holdout"`` for the internal hold-out of the training words).
    """

    _file_kind = "torch"
    _uses_validation_words = True

    def __init__(
        self,
        embedding_dim: int = 16,
        hidden_size: int = 32,
        num_layers: int = 1,
        learning_rate: float = 0.01,
        weight_decay: float = 0.0,
        batch_size: int = 128,
        max_epochs: int = 30,
        patience: int = 3,
        val_fraction: float = 0.1,
        seed: int = 0,
        accelerator: str = "auto",
        enable_progress_bar: bool = False,
        num_threads: int | None = 1,
        candidates: str = "observed",
        length_prior: bool = True,
        uniform_at_start: bool = False,
        max_candidates: int = 100_000,
    ):
        super().__init__(
            candidates=candidates,
            length_prior=length_prior,
            uniform_at_start=uniform_at_start,
            max_candidates=max_candidates,
        )
        self.embedding_dim = embedding_dim
        self.hidden_size = hidden_size
        self.num_layers = num_layers
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.batch_size = batch_size
        self.max_epochs = max_epochs
        self.patience = patience
        self.val_fraction = val_fraction
        self.seed = seed
        self.accelerator = accelerator
        self.enable_progress_bar = enable_progress_bar
        self.num_threads = num_threads

    def _check_params(self) -> None:
        super()._check_params()
        for name in ("embedding_dim", "hidden_size", "num_layers", "batch_size", "max_epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"{name} must be an int >= 1, got {v!r}")
        nt = self.num_threads
        if nt is not None and (isinstance(nt, bool) or not isinstance(nt, (int, np.integer))
                               or nt < 1):
            raise ConfigError(f"num_threads must be None or an int >= 1, got {nt!r}")
        for name in ("patience", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ConfigError(f"{name} must be an int >= 0, got {v!r}")
        if not (isinstance(self.learning_rate, (int, float)) and self.learning_rate > 0):
            raise ConfigError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        if not (isinstance(self.weight_decay, (int, float)) and self.weight_decay >= 0):
            raise ConfigError(f"weight_decay must be >= 0, got {self.weight_decay!r}")
        if not (isinstance(self.val_fraction, (int, float)) and 0 < self.val_fraction < 1):
            raise ConfigError(f"val_fraction must be in (0, 1), got {self.val_fraction!r}")

    # ------------------------------------------------------------------ tokens
    def _tokens(self, w: Word) -> tuple[list[int], list[int]]:
        nA = len(self.alphabet_)
        idx = [self._letter_index[a] for a in w]
        return [nA + 1, *idx], [*idx, nA]

    def _new_network(self) -> SignatureGRU:
        return SignatureGRU(len(self.alphabet_), int(self.embedding_dim), int(self.hidden_size),
                            int(self.num_layers))

    # ------------------------------------------------------------------ fitting
    def _fit(self, words: list[Word], validation_words: list[Word] | None = None) -> None:
        pairs = [self._tokens(w) for w in words]
        val_pairs = [self._tokens(w) for w in validation_words] if validation_words else None
        if val_pairs is None:
            log.info(
                "%s: no validation words; early stopping on a held-out %.0f%% of the %d "
                "training words", type(self).__name__, 100 * float(self.val_fraction),
                len(words),
            )
        with _threads(self.num_threads), _quiet_and_isolated(), \
                tempfile.TemporaryDirectory() as tmp:
            pl.seed_everything(int(self.seed), workers=True, verbose=False)
            system = SignatureLMSystem(self._new_network(), float(self.learning_rate),
                                       float(self.weight_decay))
            data = WordDataModule(pairs, pad=len(self.alphabet_) + 2,
                                  batch_size=int(self.batch_size),
                                  val_fraction=float(self.val_fraction), seed=int(self.seed),
                                  val_pairs=val_pairs)
            trainer = make_trainer(
                max_epochs=int(self.max_epochs),
                accelerator=self.accelerator,
                devices=1,
                logger=False,
                enable_checkpointing=False,
                enable_progress_bar=bool(self.enable_progress_bar),
                enable_model_summary=False,
                deterministic=True,
                num_sanity_val_steps=0,
                default_root_dir=tmp,
                callbacks=[EarlyStopping(monitor="val_logloss", mode="min",
                                         patience=int(self.patience))],
            )
            trainer.fit(system, datamodule=data)
        net = system.network.cpu()
        if system.best_state is not None:
            net.load_state_dict(system.best_state)
        self.network_ = net.double().eval()
        self.best_val_logloss_ = float(system.best_val)
        self.n_epochs_ = int(trainer.current_epoch)
        self.best_epoch_ = int(system.best_epoch)
        self.validation_source_ = data.validation_source

    # ------------------------------------------------------------------ inference
    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        with _threads(self.num_threads), torch.no_grad():
            return self._score_words(words)

    def _score_words(self, words: list[Word]) -> np.ndarray:
        out = np.empty(len(words))
        pad = len(self.alphabet_) + 2
        for lo in range(0, len(words), _CHUNK):
            inputs, targets = pad_batch([self._tokens(w) for w in words[lo : lo + _CHUNK]], pad)
            logp = torch.log_softmax(self.network_(inputs), dim=-1)
            valid = targets != IGNORE
            picked = logp.gather(-1, targets.clamp(min=0).unsqueeze(-1)).squeeze(-1)
            out[lo : lo + len(inputs)] = (picked * valid).sum(1).numpy()
        return out

    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        with _threads(self.num_threads):
            return self._next_token_log_proba(prefixes)[:, : len(self.alphabet_)]

    def _next_token_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        pad = len(self.alphabet_) + 2
        out = np.empty((len(prefixes), len(self.alphabet_) + 1))
        with torch.no_grad():
            for lo in range(0, len(prefixes), _CHUNK):
                chunk = prefixes[lo : lo + _CHUNK]
                inputs, _ = pad_batch([self._tokens(p) for p in chunk], pad)
                logp = torch.log_softmax(self.network_(inputs), dim=-1)
                last = torch.tensor([len(p) for p in chunk])  # position of the newest input
                out[lo : lo + len(chunk)] = logp[torch.arange(len(chunk)), last].numpy()
        return out

    def end_proba(self, prefixes) -> np.ndarray:
        """P(end of word | reduced prefix); (B,)."""
        self._check_fitted()
        ps = self._validated_list(prefixes, "prefix")
        if not ps:
            return np.zeros(0)
        with _threads(self.num_threads):
            return np.exp(self._next_token_log_proba(ps)[:, -1])

    # ------------------------------------------------------------------ persistence
    def _fitted_to_dict(self) -> dict:
        return {
            "state_dict": {k: v.detach().cpu().clone() for k, v in
                           self.network_.state_dict().items()},
            "best_val_logloss": self.best_val_logloss_,
            "n_epochs": self.n_epochs_,
            "best_epoch": self.best_epoch_,
            "validation_source": self.validation_source_,
        }

    def _fitted_from_dict(self, d: dict, where: str) -> None:
        sd = d["state_dict"]
        if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
            raise ModelFileError(f"{where}: the network weights are not a state dict of tensors")
        net = self._new_network().double()
        net.load_state_dict({k: v.double() for k, v in sd.items()}, strict=True)
        if not all(torch.isfinite(v).all() for v in net.state_dict().values()):
            raise ModelFileError(f"{where}: the network weights are not finite")
        self.network_ = net.eval()
        self.best_val_logloss_ = float(d["best_val_logloss"])
        self.n_epochs_ = int(d["n_epochs"])
        self.best_epoch_ = int(d.get("best_epoch", -1))  # -1: a file from before it was kept
        source = d.get("validation_source", "holdout")  # older files: always the hold-out
        if source not in VALIDATION_SOURCES:
            raise ModelFileError(
                f"{where}: validation_source {source!r} is not one of {VALIDATION_SOURCES}"
            )
        self.validation_source_ = source
