"""The one Trainer factory: keywords pass through, curves are logged, the best epoch is kept."""

from __future__ import annotations

import csv
import importlib.util
import random

import numpy as np
import pytest
import torch

from topotorch.data import make_toy_dataset
from topotorch.errors import ConfigError
from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
from topotorch.lowlevel.mdn import ConditionalMDN

WORDS = [(1,), (1, 2), (), (-1,), (2,)] * 12
ALPHABET = (1, 2, -1, -2)


@pytest.fixture(scope="module")
def toy():
    return make_toy_dataset(150, seed=5, n_steps=20)


def tiny_mdn(**kw):
    settings = {"n_components": 2, "hidden_sizes": (16,), "n_basis": 4, "max_epochs": 6,
                "patience": 50, "batch_size": 64, "frame": "heading", "history": 4,
                "train_step": 0.2}
    return ConditionalMDN(**{**settings, **kw})


def test_the_mdn_logs_its_curve_and_keeps_the_checkpointed_epoch(toy, tmp_path):
    mdn = tiny_mdn(log_dir=str(tmp_path)).fit(toy.train.trajectories, toy.train.words,
                                               X_val=toy.val.trajectories,
                                               words_val=toy.val.words)
    folder = tmp_path / "ConditionalMDN-heading" / "version_0"
    rows = list(csv.DictReader(open(folder / "metrics.csv")))
    val = {int(r["epoch"]): float(r["val_nll"]) for r in rows if r.get("val_nll")}
    assert sorted(val) == list(range(mdn.n_epochs_))
    assert any(r.get("train_nll") for r in rows)
    assert (folder / "checkpoints" / "best.ckpt").is_file()
    assert mdn.best_epoch_ == min(val, key=val.get)  # the checkpoint is the curve's minimum
    assert mdn.best_val_nll_ == pytest.approx(val[mdn.best_epoch_], abs=1e-4)


def test_trainer_keywords_pass_through(toy):
    mdn = tiny_mdn(trainer={"accelerator": "cpu", "max_epochs": 2, "logger": "none"})
    mdn.fit(toy.train.trajectories, toy.train.words)
    assert mdn.n_epochs_ == 2  # the trainer's max_epochs wins over the model's 6
    gru = AutoregressiveSignatureModel(
        max_epochs=9, patience=50, trainer={"max_epochs": 3, "options": {"limit_val_batches": 1}})
    gru.fit(WORDS, alphabet=ALPHABET)
    assert gru.n_epochs_ == 3


def test_a_fit_leaves_the_global_random_state_alone(toy):
    random.seed(1)
    np.random.seed(1)  # noqa: NPY002 (the legacy global is what seeding touches)
    torch.manual_seed(1)
    expected = (random.random(), np.random.rand(), torch.rand(1).item())  # noqa: NPY002
    random.seed(1)
    np.random.seed(1)  # noqa: NPY002
    torch.manual_seed(1)
    tiny_mdn(max_epochs=1).fit(toy.train.trajectories, toy.train.words)
    AutoregressiveSignatureModel(max_epochs=1).fit(WORDS, alphabet=ALPHABET)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == expected  # noqa: NPY002


@pytest.mark.parametrize("trainer, message", [
    ({"logger": "wandb"}, "trainer.logger must be one of csv, tensorboard, none"),
    ({"callbacks": []}, "trainer.callbacks is set by topotorch"),
])
def test_bad_trainer_settings_are_named(toy, trainer, message):
    with pytest.raises(ConfigError, match=message):
        tiny_mdn(max_epochs=1, trainer=trainer, log_dir="unused").fit(
            toy.train.trajectories, toy.train.words)


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is not None
                    or importlib.util.find_spec("tensorboardX") is not None,
                    reason="tensorboard is installed here")
def test_tensorboard_without_the_package_says_what_to_install(tmp_path):
    with pytest.raises(ConfigError, match="pip install tensorboard"):
        AutoregressiveSignatureModel(max_epochs=1, log_dir=str(tmp_path),
                                     trainer={"logger": "tensorboard"}).fit(WORDS,
                                                                            alphabet=ALPHABET)


def test_a_ctrl_c_in_a_fit_stays_a_ctrl_c(toy):
    """Lightning turns a Ctrl-C into ``exit(1)`` and ignores SIGINT after it: the fit gives
    the KeyboardInterrupt back (for the command's one line and exit 130) and Ctrl-C works
    again."""
    import signal
    from unittest import mock

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    before = signal.getsignal(signal.SIGINT)
    try:
        with mock.patch.object(torch.optim.Optimizer, "zero_grad", ctrl_c), \
                pytest.raises(KeyboardInterrupt):
            tiny_mdn(trainer={"logger": "none"}).fit(toy.train.trajectories, toy.train.words)
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        signal.signal(signal.SIGINT, before)
