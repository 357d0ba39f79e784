"""AutoregressiveSignatureModel: the GRU as a scikit-learn style high-level predictor.

Tokens: the letters of ``alphabet_`` (0..|A|-1), end ``$`` (|A|), start ``^``
(|A|+1, input only) and padding (|A|+2, input only). P(h) is the product of the
network's next-token probabilities over h1..hm and ``$``; P(h | p) is exact: every
candidate is scored once after training (one batched forward pass) and the
common machinery of :class:`~topotorch.highlevel.base.HighLevelPredictor`
conditions on p.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from numbers import Integral, Real
from typing import ClassVar

import numpy as np
import torch
from sklearn.utils._param_validation import Interval

from topotorch._params import SEED
from topotorch.distributions.runtime import torch_threads
from topotorch.errors import ModelFileError
from topotorch.highlevel.autoregressive.network import IGNORE, SignatureGRU, pad_batch
from topotorch.highlevel.base import HighLevelPredictor
from topotorch.topology.words import Word

__all__ = ["VALIDATION_SOURCES", "AutoregressiveSignatureModel"]

# the package's name, as before it was split (tests and users filter on it)
log = logging.getLogger("topotorch.highlevel.autoregressive")

VALIDATION_SOURCES = ("validation", "holdout")

_CHUNK = 8192  # candidates scored per forward pass; bounds memory only


class AutoregressiveSignatureModel(HighLevelPredictor):
    """Tiny GRU language model over words, with exact P(h | p) over the candidates.

    Inference runs on the CPU in float64.

    Parameters
    ----------
    embedding_dim, hidden_size, num_layers : int
        Network size (:class:`~topotorch.highlevel.autoregressive.network.SignatureGRU`).
    learning_rate : float
        Adam's learning rate.
    weight_decay : float
        Adam's (L2) weight decay.
    batch_size : int
        Training batch size.
    max_epochs : int
        Upper bound on the training epochs.
    patience : int
        Epochs without validation improvement before stopping.
    val_fraction : float
        The share of the training words held out for early stopping when ``fit``
        gets no ``validation_words``.
    random_state : int
        Seeds the hold-out, the initialisation and the batches.
    trainer : dict or None
        Lightning ``Trainer`` keywords (the run's ``trainer`` config node:
        ``accelerator``, ``devices``, ``precision``, ``max_epochs``, ``logger``, ...; see
        :func:`topotorch._lightning.fit_system`); None: one device of the best
        accelerator there is.
    log_dir : str or None
        Where the training curve (``CSVLogger``) and the best checkpoint go:
        ``<log_dir>/autoregressive/version_<n>/``; None writes nothing.
    enable_progress_bar : bool
        Show Lightning's progress bar while training.
    num_threads : int or None
        torch intra-op threads while training and scoring, restored afterwards;
        None leaves torch's setting (a network this small gains nothing from more
        threads and slows down several-fold when they compete for shared cores).
    candidates, length_prior, uniform_at_start, max_candidates
        As every :class:`~topotorch.highlevel.base.HighLevelPredictor`.

    Attributes
    ----------
    network_ : SignatureGRU
        The weights with the best validation log-loss (float64, eval mode).
    best_val_logloss_ : float
        Their log-loss on the validation data, nats per word.
    n_epochs_ : int
        Epochs trained.
    best_epoch_ : int
        0-based epoch of the kept weights.
    validation_source_ : {"validation", "holdout"}
        Which data chose them: the given validation words, or the internal
        hold-out of the training words.
    alphabet_, candidates_, length_counts_, n_fallbacks_
        As every :class:`~topotorch.highlevel.base.HighLevelPredictor`.

    Notes
    -----
    ``fit(words, alphabet=None, validation_words=None)``: with validation words
    (the run's validation split, non-empty) early stopping and the kept
    checkpoint are chosen on them and every training word trains; without them a
    seeded ``val_fraction`` of the training words is held out for that (logged at
    info). Fitting leaves the global random generators, torch's thread count and
    its determinism flags as it found them.
    """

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
        random_state: int = 0,
        trainer: dict | None = None,
        log_dir: str | None = None,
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
        self.random_state = random_state
        self.trainer = trainer
        self.log_dir = log_dir
        self.enable_progress_bar = enable_progress_bar
        self.num_threads = num_threads

    _parameter_constraints: ClassVar[dict] = {
        **HighLevelPredictor._parameter_constraints,
        **{key: [Interval(Integral, 1, None, closed="left")]
           for key in ("embedding_dim", "hidden_size", "num_layers", "batch_size", "max_epochs")},
        "learning_rate": [Interval(Real, 0, None, closed="neither")],
        "weight_decay": [Interval(Real, 0, None, closed="left")],
        "patience": [Interval(Integral, 0, None, closed="left")],
        "val_fraction": [Interval(Real, 0, 1, closed="neither")],
        "random_state": [SEED],
        "trainer": [Mapping, None],
        "log_dir": [str, os.PathLike, None],
        "enable_progress_bar": ["boolean"],
        "num_threads": [Interval(Integral, 1, None, closed="left"), None],
    }

    # ------------------------------------------------------------------ tokens
    def tokens(self, w: Word) -> tuple[list[int], list[int]]:
        """The network's input and target token ids of one word (what
        :class:`~topotorch.highlevel.autoregressive.data.WordDataModule` takes).

        Letters are their index in ``alphabet_``; ``len(alphabet_)`` is the end token and
        ``len(alphabet_) + 1`` the start token (the padding id is one more).

        Parameters
        ----------
        w : tuple of int
            A word over the fitted alphabet.

        Returns
        -------
        inputs : list of int
            The start token, then the letters.
        targets : list of int
            The letters, then the end token: ``inputs`` shifted by one.
        """
        nA = len(self.alphabet_)
        idx = [self._letter_index[a] for a in w]
        return [nA + 1, *idx], [*idx, nA]

    def _new_network(self) -> SignatureGRU:
        return SignatureGRU(len(self.alphabet_), int(self.embedding_dim), int(self.hidden_size),
                            int(self.num_layers))

    # ------------------------------------------------------------------ fitting
    def _fit(self, words: list[Word], validation_words: list[Word] | None = None) -> None:
        # Lightning takes seconds to import: only a fit imports it (the config schema
        # reads this module's constraints in every run)
        import lightning as L
        from lightning.pytorch.callbacks import EarlyStopping

        from topotorch._lightning import fit_system, isolate_rng
        from topotorch.highlevel.autoregressive.data import WordDataModule
        from topotorch.highlevel.autoregressive.system import AutoregressiveSystem

        pairs = [self.tokens(w) for w in words]
        val_pairs = [self.tokens(w) for w in validation_words] if validation_words else None
        if val_pairs is None:
            log.info(
                "%s: no validation words; early stopping on a held-out %.0f%% of the %d "
                "training words", type(self).__name__, 100 * float(self.val_fraction),
                len(words),
            )
        # seed_everything reseeds the global generators: the caller gets its own back
        with torch_threads(self.num_threads), isolate_rng():
            L.seed_everything(int(self.random_state), workers=True, verbose=False)
            system = AutoregressiveSystem(self._new_network(), float(self.learning_rate),
                                       float(self.weight_decay))
            data = WordDataModule(pairs, pad=len(self.alphabet_) + 2,
                                  batch_size=int(self.batch_size),
                                  val_fraction=float(self.val_fraction),
                                  seed=int(self.random_state), val_pairs=val_pairs)
            fitted = fit_system(
                system, data,
                max_epochs=int(self.max_epochs),
                monitor="val_logloss",
                trainer=self.trainer,
                log_dir=self.log_dir,
                name="autoregressive",
                enable_progress_bar=bool(self.enable_progress_bar),
                callbacks=[EarlyStopping(monitor="val_logloss", mode="min",
                                         patience=int(self.patience))],
            )
        net = system.network.cpu()
        if fitted.best_state is not None:
            net.load_state_dict(fitted.best_state)
        self.network_ = net.double().eval()
        self.best_val_logloss_ = float(fitted.best_score)
        self.n_epochs_ = fitted.n_epochs
        self.best_epoch_ = -1 if fitted.best_epoch is None else int(fitted.best_epoch)
        self.training_log_ = fitted.log_dir
        self.validation_source_ = data.validation_source

    # ------------------------------------------------------------------ inference
    def _log_prob_reduced(self, words: list[Word]) -> np.ndarray:
        with torch_threads(self.num_threads), torch.no_grad():
            return self._score_words(words)

    def _score_words(self, words: list[Word]) -> np.ndarray:
        out = np.empty(len(words))
        pad = len(self.alphabet_) + 2
        for lo in range(0, len(words), _CHUNK):
            inputs, targets = pad_batch([self.tokens(w) for w in words[lo : lo + _CHUNK]], pad)
            logp = torch.log_softmax(self.network_(inputs), dim=-1)
            valid = targets != IGNORE
            picked = logp.gather(-1, targets.clamp(min=0).unsqueeze(-1)).squeeze(-1)
            out[lo : lo + len(inputs)] = (picked * valid).sum(1).numpy()
        return out

    def _next_letter_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        with torch_threads(self.num_threads):
            return self._next_token_log_proba(prefixes)[:, : len(self.alphabet_)]

    def _next_token_log_proba(self, prefixes: list[Word]) -> np.ndarray:
        pad = len(self.alphabet_) + 2
        out = np.empty((len(prefixes), len(self.alphabet_) + 1))
        with torch.no_grad():
            for lo in range(0, len(prefixes), _CHUNK):
                chunk = prefixes[lo : lo + _CHUNK]
                inputs, _ = pad_batch([self.tokens(p) for p in chunk], pad)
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
        with torch_threads(self.num_threads):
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
        self.best_epoch_ = int(d["best_epoch"])
        source = d["validation_source"]
        if source not in VALIDATION_SOURCES:
            raise ModelFileError(
                f"{where}: validation_source {source!r} is not one of {VALIDATION_SOURCES}"
            )
        self.validation_source_ = source
