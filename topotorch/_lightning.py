"""Lightning Trainers for the neural models, built one way."""

from __future__ import annotations

from topotorch.errors import ConfigError


def make_trainer(**kwargs):
    """``lightning.pytorch.Trainer(**kwargs)``; an accelerator this machine lacks is a
    one-line ConfigError that names the override to use instead."""
    import lightning.pytorch as pl
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        return pl.Trainer(**kwargs)
    except MisconfigurationException as err:
        raise ConfigError(
            f"trainer accelerator={kwargs.get('accelerator')!r} devices="
            f"{kwargs.get('devices')!r}: {err} on this machine; use trainer=cpu "
            "(or trainer.accelerator=auto)"
        ) from None
