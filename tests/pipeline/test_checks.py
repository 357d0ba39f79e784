"""The checks a run makes before any work (topotorch.pipeline.checks)."""

import pytest

from topotorch.errors import ConfigError
from topotorch.pipeline.checks import check_split_overrides


@pytest.mark.parametrize("overrides", [
    ["dataset.split.n_train=1000", "dataset.n=200", "seed=1"],
    ["-m", "dataset.split.n_train=30,60", "+recipe=paper"],
    ["dataset.split={method:per_class,min_class_train:5}"],  # the whole node at once
    ["lowlevel.n_train=3", "n_val=2", "dataset=gc"],  # not the dataset's keys
])
def test_the_split_node_keys_pass(overrides):
    check_split_overrides(overrides)


@pytest.mark.parametrize(("override", "now"), [
    ("dataset.n_train=1000", "dataset.split.n_train=1000"),
    ("+dataset.test_seed=0", "dataset.split.test_seed=0"),
    ("dataset.val_fraction=0", "dataset.split.val_fraction=0"),
    ("dataset.test_scene=hotel", "dataset.split.test_scene=hotel"),
    ("dataset.split=per_class", "dataset.split.method=per_class"),
])
def test_a_flat_split_key_is_refused_naming_its_key_now(override, now):
    with pytest.raises(ConfigError) as info:
        check_split_overrides(["dataset=gc", override])
    message = str(info.value)
    assert message.endswith(f"write {now}") and "\n" not in message
    assert message.startswith(f"{override.partition('=')[0].lstrip('+')} is now "
                              f"{now.partition('=')[0]} ")
