"""The house rules that code review keeps forgetting: no import cycles, public faces."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "topotorch"


def import_graph() -> dict[str, set[str]]:
    """Module -> the topotorch modules it imports anywhere (top level or in a function)."""
    mods = {}
    for p in PACKAGE.rglob("*.py"):
        name = ".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join([*parts, base] if base else parts)
                # "from package import submodule" imports the submodule; any other
                # name comes from the module itself
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                           for a in node.names]
            else:
                continue
            for t in targets:
                if t.startswith("topotorch"):
                    r = resolve(t)
                    if r and r != m:
                        graph[m].add(r)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "topotorch.highlevel.autoregressive" in graph["topotorch.highlevel"]  # it sees lazy ones
    assert cycles(graph) == []
    # the detector finds one when there is one
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]


@pytest.mark.slow  # a fresh interpreter importing torch and Lightning, after a GRU fit
@pytest.mark.ci_slow
def test_a_saved_gru_loads_in_a_fresh_process_without_importing_it_first(tmp_path):
    from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel

    model = AutoregressiveSignatureModel(max_epochs=1, enable_progress_bar=False)
    model.fit([(1,), (1, 2), ()] * 10, alphabet=(1, 2, -1, -2))
    model.save(tmp_path / "autoregressive.pt")
    code = ("import sys\n"
            "from topotorch.highlevel.base import HighLevelPredictor\n"
            "assert 'topotorch.highlevel.autoregressive' not in sys.modules\n"
            f"m = HighLevelPredictor.load({str(tmp_path / 'autoregressive.pt')!r})\n"
            "print(type(m).__name__, m.predict_proba([()]).shape)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=PACKAGE.parent, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["AutoregressiveSignatureModel", "(1,", "3)"]


def test_a_run_that_trains_no_network_never_imports_lightning():
    """Lightning takes seconds to import (and to tear down): the command, its config
    schema, the default config's components and their fit leave it to the networks."""
    code = (
        "import sys\n"
        "from hydra import compose, initialize_config_dir\n"
        "from hydra.utils import instantiate\n"
        "import topotorch.cli.train  # registers the config schema\n"
        "from topotorch.data.toy import make_toy_dataset\n"
        "from topotorch.pipeline.build import seed_everything\n"
        "from topotorch.predictor import TopologyInformedPredictor\n"
        "from topotorch.resources import config_dir\n"
        "with initialize_config_dir(config_dir=str(config_dir()), version_base='1.3'):\n"
        "    cfg = compose('train', overrides=['highlevel=vomp', 'lowlevel=gmm'])\n"
        "seed_everything(0)\n"
        "data = make_toy_dataset(120, seed=0, n_steps=12)\n"
        "TopologyInformedPredictor(instantiate(cfg.highlevel), instantiate(cfg.lowlevel)"
        ").fit(data.train, data.val)\n"
        "from topotorch.lowlevel.mdn import ConditionalMDN  # its constraints, not its fit\n"
        "from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'lightning')[:3])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=PACKAGE.parent, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["[]"]


def test_every_estimator_clones_with_scikit_learn():
    import numpy as np
    from sklearn.base import clone
    from sklearn.exceptions import NotFittedError

    from topotorch.data.toy import make_toy_dataset
    from topotorch.highlevel import VOMP, NGram
    from topotorch.lowlevel.constant_velocity import ConstantVelocity
    from topotorch.lowlevel.gmm import ClassGMM, NaiveGMM
    from topotorch.lowlevel.linear import LinearExtrapolation
    from topotorch.lowlevel.mdn import ConditionalMDN

    for est in (ClassGMM(n_components=2, basis="auto"), NaiveGMM(covariance="auto"),
                ConstantVelocity(), LinearExtrapolation(n_fit=4),
                ConditionalMDN(max_epochs=3), VOMP(epsilon=0.01), NGram()):
        twin = clone(est)
        assert type(twin) is type(est) and twin.get_params() == est.get_params()
    data = make_toy_dataset(120, seed=0, n_steps=20)
    fitted = ClassGMM(n_components=2).fit(data.train.trajectories, data.train.words)
    twin = clone(fitted).set_params(n_components=1)
    assert twin.n_components == 1 and not hasattr(twin, "means_")
    with np.testing.assert_raises(NotFittedError):
        twin.score_samples(data.test.trajectories)


def test_library_modules_carry_no_command_line():
    # every command lives in topotorch/cli/
    offenders = []
    for p in PACKAGE.rglob("*.py"):
        rel = p.relative_to(PACKAGE).as_posix()
        if rel.startswith("cli/"):
            continue
        text = p.read_text()
        if "__main__" in text or "import argparse" in text:
            offenders.append(rel)
    assert offenders == []


def test_benchmarks_hold_timings_only():
    # a benchmark times a path against its reference (bench_*, and the scenes they share);
    # the studies and report scripts live in experiments/
    here = sorted(p.stem for p in (PACKAGE.parent / "benchmarks").glob("*.py"))
    assert [n for n in here if not n.startswith("bench_")] == ["__init__", "scenes"]


# what each room may import from outside itself (design.md, "Target layout")
ALLOWED = {
    "topology": {"topotorch.errors"},
    # the GRU's thread limits are the ground floor's (distributions.runtime), as the experts'
    "highlevel": {"topotorch.errors", "topotorch.io", "topotorch._lightning",
                  "topotorch._params", "topotorch.topology.words", "topotorch.selection*",
                  "topotorch.distributions.runtime"},
    # an expert's fit hands an "auto" setting over to the choice made apart from it; the
    # agent-centric frame is the data room's, plain array geometry (numpy only)
    "lowlevel": {"topotorch.errors", "topotorch.io", "topotorch._lightning",
                 "topotorch._params", "topotorch.topology.words", "topotorch.distributions*",
                 "topotorch.selection*", "topotorch.data.frames"},
    # every choice by prediction: it fits and scores the candidates the estimators hand
    # it, through the low level's covariance and basis helpers (no module cycle with them)
    "selection": {"topotorch.errors", "topotorch._params", "topotorch.lowlevel.covariance",
                  "topotorch.lowlevel.basis"},
    # the ground floor: the mixture types a fitted expert hands back, their sampler and
    # torch's thread limits; it fits nothing and imports nothing above it
    "distributions": {"topotorch.errors", "topotorch.topology.words"},
    "_params": {"topotorch.errors"},  # the estimators' parameter rules, below them all
    "data": {"topotorch.errors", "topotorch.resources", "topotorch.topology*"},
    "evaluation": {"topotorch.errors", "topotorch.data.trajectories", "topotorch.topology*",
                   "topotorch.highlevel.base", "topotorch.distributions*"},
    # the file format; the estimators' declared rules check what it restores
    "io": {"topotorch.errors", "topotorch._version", "topotorch.provenance",
           "topotorch._atomic", "topotorch._params"},
    "_atomic": {"topotorch.errors"},  # the one atomic write, below every writer
    "provenance": set(),
    # where the two levels meet: both levels, their data and the file format
    "predictor": {"topotorch.errors", "topotorch.io", "topotorch.data.trajectories",
                  "topotorch.highlevel.base", "topotorch.lowlevel*", "topotorch.topology*",
                  "topotorch.distributions*", "topotorch.selection*"},
    # composed from the levels' incremental states, through the saved bundle
    "online": {"topotorch.errors", "topotorch.io", "topotorch.distributions*",
               "topotorch.topology*", "topotorch.data.trajectories"},
    # every figure: it draws what it is handed and knows the metric names
    "plots": {"topotorch.errors", "topotorch._atomic", "topotorch.topology.words",
              "topotorch.evaluation*"},
    # the one Trainer factory (torch_threads is the ground floor's, re-exported): no level
    "_lightning": {"topotorch.errors", "topotorch._params", "topotorch.distributions*"},
    # the one reader of Hydra config: everything in the library, no command
    "pipeline": {"topotorch.errors", "topotorch._atomic", "topotorch._params",
                 "topotorch.provenance", "topotorch.resources", "topotorch.io",
                 "topotorch.data*", "topotorch.evaluation*", "topotorch.highlevel*",
                 "topotorch.lowlevel*", "topotorch.topology*", "topotorch.predictor",
                 "topotorch.distributions*", "topotorch.selection*",
                 "topotorch.online", "topotorch.plots*"},
}


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "topotorch"


def _allowed(target: str, rules: set[str]) -> bool:
    return any(target == r or (r.endswith("*") and target.startswith(r[:-1])) for r in rules)


def test_each_room_imports_only_the_floors_below_it():
    graph = import_graph()
    offenders = sorted(
        f"{m} -> {t}"
        for m, targets in graph.items() if _room(m) in ALLOWED
        for t in targets
        if _room(t) != _room(m) and not _allowed(t, ALLOWED[_room(m)])
    )
    assert offenders == []
    # the rule bites: topology importing data would be caught, and so would the
    # pipeline importing a command
    assert not _allowed("topotorch.data.csv", ALLOWED["topology"])
    assert not _allowed("topotorch.cli.predict", ALLOWED["pipeline"])
    # and the ground floor reaching up to an expert, or Lightning's plumbing to a level
    assert not _allowed("topotorch.lowlevel.base", ALLOWED["distributions"])
    assert not _allowed("topotorch.lowlevel.base", ALLOWED["_lightning"])


def test_only_pipeline_and_cli_read_hydra_config():
    offenders = []
    for p in PACKAGE.rglob("*.py"):
        rel = p.relative_to(PACKAGE).as_posix()
        if rel.startswith(("pipeline/", "cli/")):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{rel}: {n}" for n in names if n.split(".")[0] in ("hydra", "omegaconf")]
    assert offenders == []


def test_every_estimator_validates_its_parameters_in_one_place():
    import pytest

    from topotorch.errors import ConfigError
    from topotorch.highlevel import VOMP, NGram
    from topotorch.highlevel.autoregressive import AutoregressiveSignatureModel
    from topotorch.lowlevel import ClassGMM, ConstantVelocity, LinearExtrapolation, NaiveGMM
    from topotorch.lowlevel.mdn import ConditionalMDN

    bad = [(VOMP(epsilon=-1.0), "epsilon"), (NGram(n=0), "n"),
           (AutoregressiveSignatureModel(hidden_size=0), "hidden_size"),
           (ClassGMM(class_weighting="bogus"), "class_weighting"),
           (NaiveGMM(covariance="bogus"), "covariance"),
           (ConstantVelocity(n_prefixes=0), "n_prefixes"),
           (LinearExtrapolation(n_fit=1), "n_fit"),
           (ConditionalMDN(objective="bogus"), "objective")]
    for est, name in bad:
        with pytest.raises(ConfigError, match=name):
            est._validate_params()


def _imported_modules(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names.append(node.module or "")
    return names


def test_only_plots_imports_matplotlib():
    # every figure is drawn in topotorch/plots/; the one other use of matplotlib is
    # topology.geometry's point-in-polygon test (matplotlib.path), which draws nothing
    offenders = []
    for p in PACKAGE.rglob("*.py"):
        rel = p.relative_to(PACKAGE).as_posix()
        if rel.startswith("plots/"):
            continue
        for name in _imported_modules(p):
            if name.split(".")[0] != "matplotlib":
                continue
            if rel == "topology/geometry.py" and name == "matplotlib.path":
                continue
            offenders.append(f"{rel}: {name}")
    assert offenders == []
    # nor does any module reach pyplot through plots
    assert not [p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
                if "plots.plt" in p.read_text()]


# ------------------------------------------------------------------ the tests' own rule

TESTS = Path(__file__).resolve().parent

# underscore attributes a test may read anywhere: not topotorch's privates
PUBLIC_UNDERSCORES = {
    "_target_": "Hydra's config key naming the class a config builds",
    "_exit": "os._exit, a public function of the standard library",
    "_parameter_constraints": "scikit-learn's estimator protocol: the declared rules",
    "_validate_params": "scikit-learn's estimator protocol: the check of those rules",
}

# (test file, private name) pairs with no public way to test the same behaviour
ALLOWED_PRIVATE = {
    # the guard wraps Hydra's own writer of .hydra/config.yaml: the test calls the wrapped
    # function and checks that a second guard does not wrap it again
    ("test_atomic_writes.py", "_save_config"),
    # internal modules of public-named helpers, imported by several floors; their names
    # are the package's to settle, the tests test the helpers themselves
    ("test_atomic_writes.py", "topotorch._atomic"),
    ("test_atomic_writes.py", "topotorch.cli._guard"),
    ("test_security.py", "topotorch.cli._guard"),
    ("test_guard.py", "topotorch.cli._guard"),
    ("test_params.py", "topotorch._params"),
}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_names(source: str) -> list[tuple[int, str]]:
    """(line, name) of every private topotorch name a test module imports (an underscore
    name, or one from an underscore module) and every underscore attribute it reads."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("topotorch"):
            if any(_private(part) for part in node.module.split(".")):
                found.append((node.lineno, node.module))
            found += [(node.lineno, a.name) for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith(
                "topotorch") and any(_private(part) for part in a.name.split("."))]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            if node.attr not in PUBLIC_UNDERSCORES:
                found.append((node.lineno, node.attr))
    return found


def test_the_tests_use_only_public_topotorch_names():
    offenders, allowed_seen = [], set()
    for p in sorted(TESTS.rglob("*.py")):
        for line, name in private_names(p.read_text()):
            if (p.name, name) in ALLOWED_PRIVATE:
                allowed_seen.add((p.name, name))
            else:
                offenders.append(f"{p.relative_to(TESTS.parent)}:{line}: {name}")
    assert offenders == []
    # an exception that no test needs any more goes from the list
    assert allowed_seen == ALLOWED_PRIVATE
    # the rule bites: private imports and attributes, OmegaConf's internals among them
    snippet = ("from topotorch.pipeline.schema import _resolve\n"
               "from topotorch._params import describe\n"
               "import topotorch.cli._guard\n"
               "node = cfg._get_node('x')\n"
               "ok = cfg.dataset._target_, est.__class__\n")
    assert [name for _, name in private_names(snippet)] == [
        "_resolve", "topotorch._params",
        "topotorch.cli._guard", "_get_node"]
