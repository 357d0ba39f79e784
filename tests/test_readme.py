"""The README's library snippet runs as written."""

from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_library_tour_snippet_runs(tmp_path, monkeypatch):
    text = README.read_text()
    code = text[text.index("## Library tour"):].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)  # it writes model.pt
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["mix"].weights.shape == (4, 9)
    assert (tmp_path / "model.pt").exists()
