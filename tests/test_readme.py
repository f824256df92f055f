"""The README's Python example runs as written and prints what its comments say, and its
``micromech simulate`` command lines run as written."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_example() -> str:
    text = README.read_text()
    start = text.index("## Quick example: Python")
    return text[
        text.index("```python\n", start) + len("```python\n") : text.index("```\n", start + 30)
    ]


def test_the_python_example_prints_what_its_comments_say(tmp_path, monkeypatch):
    """It printed a peak q 3.7-3.8 % off its converged path (60 steps) and took 39 s for its
    first reverse-mode derivative (a first-use walkthrough); each printed number is now
    the one its comment gives, to the digits given."""
    code = python_example()
    # the numbers of the comments on print lines, in order (each line's value its last)
    said = [
        re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", line.split("#", 1)[1])
        for line in code.splitlines()
        if line.startswith("print(") and "#" in line
    ]
    printed = []
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"print": lambda *a: printed.append(a)})
    assert (tmp_path / "grouted.csv").exists()
    assert len(printed) == len(said) == 2
    (status, message, peak), (derivative,) = printed
    assert (status, message) == (0, "completed") and said[0][:1] == ["0"]
    assert float(peak) == pytest.approx(float(said[0][1]), abs=0.005)
    assert float(derivative) == pytest.approx(float(said[1][-1]), rel=5e-4)


def simulate_examples() -> list[list[str]]:
    """The README's ``micromech simulate`` command lines (its quick example and its
    variations), as argument lists without the program's name."""
    lines = re.findall(r"^\s+(?:\.venv/bin/)?micromech (simulate .*)$", README.read_text(), re.M)
    return [shlex.split(line) for line in lines]


def test_the_simulate_examples_run_as_written(tmp_path, monkeypatch, capsys):
    """Each ``micromech simulate`` line of the README exits 0 and writes its CSV, in a
    folder that holds what the lines read: the README's own path table (``--path``) and
    a calibration result (``--params``)."""
    import micromech as mm
    from micromech.cli import main

    text = README.read_text()
    start = text.index("A mixed path (`--scene mixed --path path.toml`)")
    table = text[text.index("```toml\n", start) + len("```toml\n") : text.index("```\n", start)]
    (tmp_path / "path.toml").write_text(table)
    fitted = mm.to_public(mm.material("fontainebleau", "intra-j-0.175"))
    (tmp_path / "result.json").write_text(json.dumps({"params": fitted}))
    monkeypatch.chdir(tmp_path)
    examples = simulate_examples()
    assert len(examples) >= 9 and any("--cavitation-kpa" in a for a in examples)
    for argv in examples:
        out = argv[argv.index("--out") + 1]
        code = main(argv)
        printed = capsys.readouterr()
        assert code == 0, (argv, printed.err)
        assert (tmp_path / out).stat().st_size > 0, argv
        assert "status 0 (ok)" in printed.out, (argv, printed.out)
