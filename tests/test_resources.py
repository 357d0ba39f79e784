"""Where the configs and scenes are found: a checkout's top-level conf/ (the wheel's copy
is tested in tests/test_install.py)."""

from pathlib import Path

from topotorch.resources import config_dir, packaged_scenes, scene_path

ROOT = Path(__file__).resolve().parents[1]


def test_a_checkout_reads_the_top_level_conf():
    assert config_dir() == ROOT / "conf"
    assert (config_dir() / "train.yaml").is_file()
    assert not (ROOT / "topotorch" / "conf").exists()  # one copy of the configs


def test_a_packaged_scene_is_found_by_name_and_by_its_old_and_new_spellings():
    assert "gc" in packaged_scenes()
    want = ROOT / "conf" / "scenes" / "gc.yaml"
    for spec in ("gc", "gc.yaml", "conf/scenes/gc.yaml", "topotorch/conf/scenes/gc.yaml"):
        assert scene_path(spec).resolve() == want, spec
