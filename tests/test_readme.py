"""The README's Python example runs as written and prints what its comments say."""

from __future__ import annotations

import re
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
