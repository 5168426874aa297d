"""The README's stage-by-stage example runs as written (from the repository root)."""

import os
import re
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_schedule_example_runs(capsys):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- readme-example: schedule -->\n```python\n(.*?)```", text, re.S)
    assert block, "the README lost its stage-by-stage example"
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exec(compile(block.group(1), "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    lines = [l for l in capsys.readouterr().out.splitlines() if l.startswith("s = ")]
    assert len(lines) == 3  # the square peg's three critical points
    assert all(re.search(r"states, command \[[^\]]+\] covers \d+ \[(predicted|partly predicted|no anticipated state)\]", l)
               for l in lines), lines  # a command wrench (six numbers) at each, and its verdict
