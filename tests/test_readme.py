"""The README and the documentation pages say what the code does.

The README's library snippet runs as written, and the library tour of the site holds the
same snippet; the README's test command is the one CI runs; the README's links lead to
files that exist; the tables the site includes are what their commands print; and every
module, config option and experiment the pages name exists. (Links inside the site are
checked by ``mkdocs build --strict``.)
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def documented_text() -> list[tuple[str, str]]:
    """(name, text) of the README and of every page source under docs/."""
    pages = [README, *sorted(DOCS.rglob("*.md"))]
    return [(str(p.relative_to(ROOT)), p.read_text()) for p in pages]


def readme_snippet() -> str:
    text = README.read_text()
    return python_blocks(text[text.index("## In Python"):])[0]


def run_snippet(code: str, tmp_path, monkeypatch) -> dict:
    monkeypatch.chdir(tmp_path)  # it writes model.pt
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["mix"].weights.shape == (4, 9)
    assert (tmp_path / "model.pt").exists()
    return namespace


@pytest.mark.slow  # the defaults choose the GMM's structure on validation: many fits
@pytest.mark.ci_slow
def test_readme_library_snippet_runs(tmp_path, monkeypatch):
    run_snippet(readme_snippet(), tmp_path, monkeypatch)


# the snippet with fewer tracks and the paper's GMM structure pinned: every call it makes
SMALLER = {"make_toy_dataset(1000, seed=0)": "make_toy_dataset(200, seed=0)",
           "ClassGMM(n_components=3, obs_noise=0.1)":
               "ClassGMM(n_components=3, obs_noise=0.1, allocation='fixed', covariance='full', "
               "basis='none')"}


def test_readme_library_snippet_runs_on_a_small_fit(tmp_path, monkeypatch):
    code = readme_snippet()
    for old, new in SMALLER.items():
        assert old in code, f"the README snippet no longer holds {old!r}: update SMALLER"
        code = code.replace(old, new)
    run_snippet(code, tmp_path, monkeypatch)


def test_library_tour_page_holds_the_readme_snippet():
    # the snippet run above is the tour's first one, so the tour's is checked too
    assert python_blocks((DOCS / "library.md").read_text())[0] == readme_snippet()


def test_readme_test_command_is_what_ci_runs():
    command = "python -m pytest -q -n auto --maxprocesses=4 --dist loadfile"
    tests = README.read_text().split("## Tests", 1)[1].split("\n## ", 1)[0]
    assert f"bash scripts/setup.sh && {command}\n" in tests
    assert f"\n{command}\n" in (ROOT / ".ci" / "run").read_text()


def _slug(heading: str) -> str:
    # Python-Markdown's toc slug (what mkdocs anchors are)
    s = re.sub(r"[^\w\s-]", "", heading.strip().lower())
    return re.sub(r"[-\s]+", "-", s).strip("-")


def test_readme_links_lead_to_files_and_headings_that_exist():
    text = README.read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links
    for link in links:
        if re.match(r"[a-z]+://", link):
            continue
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.exists(), f"README links to {link}, which does not exist"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", target.read_text(), flags=re.M)
            assert anchor in {_slug(h) for h in headings}, f"README: no heading #{anchor} in {path}"


def test_included_tables_are_what_their_commands_print():
    from tests.test_bad_inputs import table

    assert (DOCS / "tables" / "bad_inputs.md").read_text() == table(), (
        "docs/tables/bad_inputs.md is stale: "
        "python -m tests.test_bad_inputs --table > docs/tables/bad_inputs.md")
    for name, text in documented_text():
        for included in re.findall(r'^--8<-- "([^"]+)"$', text, flags=re.M):
            assert (DOCS / included).is_file(), f"{name} includes {included}, which is missing"


def test_documented_modules_exist():
    """Every ``python -m <module>`` of this repository that a page names is there."""
    named = set()
    for name, text in documented_text():
        for module in re.findall(
                r"python -m ((?:topotorch|benchmarks|experiments|tests)(?:\.\w+)+)", text):
            named.add(module)
            parts = module.split(".")
            base = ROOT.joinpath(*parts)
            assert (base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()), (
                f"{name} names python -m {module}, which does not exist")
    assert "topotorch.cli.aggregate" in named


GROUPS = ("dataset", "highlevel", "lowlevel", "trainer", "experiment", "hparams_search",
          "recipe")


def test_documented_config_options_exist():
    """Every ``group=option`` of the config groups above that a page names is a config."""
    conf = ROOT / "conf"
    pattern = re.compile(r"(?<![\w.@/+-])\+?(" + "|".join(GROUPS) + r")=([\w,]+)")
    checked = 0
    for name, text in documented_text():
        if name.startswith("docs/tables/"):  # the bad-inputs table names bad options on purpose
            continue
        for line in text.splitlines():
            if "--config-dir" in line:  # a sweep's own experiment/best.yaml
                continue
            for group, options in pattern.findall(line):
                for option in options.split(","):
                    if option:
                        assert (conf / group / f"{option}.yaml").is_file(), (
                            f"{name} names {group}={option}, which is no config")
                        checked += 1
    assert checked > 20
