"""The package as a user installs it: a wheel in a fresh venv, used outside the repository."""

from __future__ import annotations

import importlib.util
import site
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ("train", "evaluate", "predict", "describe", "discover", "aggregate", "toy")
# the top-level modules of the dependencies in pyproject.toml
DEPENDENCIES = ("torch", "numpy", "scipy", "sklearn", "lightning", "hydra", "omegaconf",
                "matplotlib", "yaml", "tqdm", "threadpoolctl", "joblib")

CHECKS = """
import sys
from pathlib import Path
import topotorch
assert not Path(topotorch.__file__).resolve().is_relative_to(Path(sys.argv[1])), topotorch.__file__
from sklearn.base import clone
from topotorch.highlevel import VOMP, NGram
from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
from topotorch.lowlevel import ClassGMM, ConstantVelocity, NaiveGMM
from topotorch.lowlevel.mdn import ConditionalMDN, NaiveMDN
from topotorch.predictor import NaivePredictor, TopologyInformedPredictor
from topotorch.topology import Scene, signature
from topotorch.data.gc import default_gc_scene_path
from topotorch.data.atc import default_atc_scene_path
from topotorch.resources import config_dir
for est in (VOMP(), NGram(), AutoregressiveSignatureModel(), ClassGMM(), NaiveGMM(),
            ConstantVelocity(), ConditionalMDN(), NaiveMDN(),
            TopologyInformedPredictor(VOMP(), ClassGMM()), NaivePredictor(NaiveGMM())):
    twin = clone(est)
    assert type(twin) is type(est), est
assert callable(signature) and isinstance(Scene, type)
assert default_gc_scene_path().is_file() and default_atc_scene_path().is_file()
assert (config_dir() / "train.yaml").is_file() and (config_dir() / "dataset" / "gc.yaml").is_file()
assert (Path(topotorch.__file__).parent / "py.typed").is_file()
print("ok")
"""


def running_site_dirs() -> list[str]:
    """Where the running interpreter finds its packages: its site directories (a venv's
    own, not its base interpreter's) and the folder holding each dependency, in order,
    without the checkout (the wheel, not the source tree, is under test)."""
    dirs = [*site.getsitepackages()]
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    for name in DEPENDENCIES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin is not None:
            dirs.append(str(Path(spec.origin).resolve().parents[
                0 if spec.submodule_search_locations is None else 1]))
    found = []
    for d in dict.fromkeys(dirs):
        path = Path(d).resolve()
        if path.is_dir() and path != ROOT:
            found.append(str(path))
    return found


def link_site_dirs(env_dir: Path, dirs: list[str]) -> Path:
    """A ``.pth`` file in the venv's site-packages that adds ``dirs`` as site directories,
    so that the ``.pth`` files there are read too (a venv holding its packages through
    one of its own, editable installs)."""
    python = env_dir / "bin" / "python"
    purelib = subprocess.run([str(python), "-c",
                              "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    pth = Path(purelib) / "_topotorch_test_running_site.pth"
    pth.write_text("".join(f"import site; site.addsitedir({d!r})\n" for d in dirs))
    return pth


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv holding only the wheel built from this checkout; its dependencies are the
    running interpreter's (``system_site_packages`` would give the base interpreter's,
    which inside a venv lacks them)."""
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
    venv.create(env_dir, system_site_packages=False, with_pip=False)
    python = env_dir / "bin" / "python"
    link_site_dirs(env_dir, running_site_dirs())
    # this interpreter's pip installs into the venv (--python): seconds less than a pip of
    # the venv's own
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                              "-q", "--no-deps", str(wheel)],
                             capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr[-2000:]
    work = tmp / "elsewhere"
    work.mkdir()
    return env_dir / "bin", work


@pytest.mark.slow  # imports torch, Lightning and scikit-learn afresh
@pytest.mark.ci_slow
def test_the_wheel_ships_its_configs_and_every_estimator_clones(installed):
    bin_dir, work = installed
    out = subprocess.run([str(bin_dir / "python"), "-c", CHECKS, str(ROOT)], cwd=work,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


# where the installed package is and what its commands call, without importing it
ENTRY_POINTS = """
import importlib.util
from importlib.metadata import entry_points
print("package", importlib.util.find_spec("topotorch").origin)
for e in sorted(entry_points(group="console_scripts"), key=lambda e: e.name):
    if e.name.startswith("topotorch-"):
        print(e.name, e.attr, importlib.util.find_spec(e.module).origin)
"""


def test_the_wheel_ships_its_data_and_every_command(installed):
    """The package data, each command's script and the module it calls, from the wheel
    (the slow tests below import every estimator from it and run each command's --help)."""
    bin_dir, work = installed
    out = subprocess.run([str(bin_dir / "python"), "-c", ENTRY_POINTS], cwd=work,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line.split() for line in out.stdout.splitlines()]
    package = Path(lines[0][1]).parent
    assert lines[0][0] == "package" and not package.resolve().is_relative_to(ROOT), package
    for data in ("conf/train.yaml", "conf/dataset/gc.yaml", "conf/scenes/gc.yaml", "py.typed"):
        assert (package / data).is_file(), data
    found = {name: (attr, Path(origin)) for name, attr, origin in lines[1:]}
    assert sorted(found) == sorted(f"topotorch-{c}" for c in COMMANDS)
    for c in COMMANDS:
        assert (bin_dir / f"topotorch-{c}").is_file(), c
        attr, origin = found[f"topotorch-{c}"]
        assert attr == "main" and origin.name == f"{c}.py", (c, attr, origin)
        assert not origin.resolve().is_relative_to(ROOT), origin  # the wheel's, not the checkout's


@pytest.mark.slow  # a fresh interpreter per command, each importing the library
def test_every_command_has_help(installed):
    bin_dir, work = installed
    procs = {c: subprocess.Popen([str(bin_dir / f"topotorch-{c}"), "--help"], cwd=work,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for c in COMMANDS}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"topotorch-{name} --help: {stderr[-2000:]}"
        assert "usage" in stdout.lower() or "== Config ==" in stdout, (name, stdout[:500])
