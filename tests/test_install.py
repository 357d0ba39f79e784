"""The package as a user installs it: a wheel in a fresh venv, used outside the repository."""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ("train", "evaluate", "predict", "describe", "discover", "aggregate", "toy")

CHECKS = """
import sys
from pathlib import Path
import topotorch
assert not Path(topotorch.__file__).resolve().is_relative_to(Path(sys.argv[1])), topotorch.__file__
from sklearn.base import clone
from topotorch.highlevel import VOMP, NGram
from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
from topotorch.lowlevel import ClassGMM, ConstantVelocity, NaiveGMM
from topotorch.lowlevel.mdn import ClassConditionedMDN
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor
from topotorch.topology import Scene, signature
from topotorch.data.gc import default_gc_scene_path
from topotorch.data.atc import default_atc_scene_path
from topotorch.resources import config_dir
for est in (VOMP(), NGram(), AutoregressiveSignatureModel(), ClassGMM(), NaiveGMM(),
            ConstantVelocity(), ClassConditionedMDN(),
            TopologyInformedPredictor(VOMP(), ClassGMM()), NaivePredictor(NaiveGMM())):
    twin = clone(est)
    assert type(twin) is type(est), est
assert callable(signature) and isinstance(Scene, type)
assert default_gc_scene_path().is_file() and default_atc_scene_path().is_file()
assert (config_dir() / "train.yaml").is_file() and (config_dir() / "dataset" / "gc.yaml").is_file()
assert (Path(topotorch.__file__).parent / "py.typed").is_file()
print("ok")
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv holding only the wheel built from this checkout (dependencies: the system's)."""
    pytest.importorskip("setuptools")
    tmp = tmp_path_factory.mktemp("install")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
         "-q", "-w", str(tmp / "wheel")],
        capture_output=True, text=True, timeout=300,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next((tmp / "wheel").glob("topotorch-*.whl"))
    env_dir = tmp / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    python = env_dir / "bin" / "python"
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
                             capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr[-2000:]
    work = tmp / "elsewhere"
    work.mkdir()
    return env_dir / "bin", work


def test_the_wheel_ships_its_configs_and_every_estimator_clones(installed):
    bin_dir, work = installed
    out = subprocess.run([str(bin_dir / "python"), "-c", CHECKS, str(ROOT)], cwd=work,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


def test_every_command_has_help(installed):
    bin_dir, work = installed
    procs = {c: subprocess.Popen([str(bin_dir / f"topotorch-{c}"), "--help"], cwd=work,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for c in COMMANDS}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"topotorch-{name} --help: {stderr[-2000:]}"
        assert "usage" in stdout.lower() or "== Config ==" in stdout, (name, stdout[:500])
