import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.cli import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, timeout=300)


def test_paper_summary_and_json(capsys):
    assert main(["paper"]) == 0
    out = capsys.readouterr().out
    assert "126 4-tuples, 66 independent" in out and "necessary only" in out
    assert main(["paper", "--json", "--L", "0.4"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["section2"]["regime"].startswith("all of R^3")
    assert data["section2"]["methods"]["dd"]["normals"] == []


def test_project_writes_output_atomically(tmp_path):
    problem = tmp_path / "p.json"
    problem.write_text(json.dumps({"N": [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]],
                                   "d": [1, 1, 1, 1], "A": [[1, 0, 0], [0, 1, 0]]}))
    out = tmp_path / "region.json"
    result = run("project", str(problem), "-o", str(out), "--method", "dd")
    assert result.returncode == 0, result.stderr
    region = json.loads(out.read_text())["region"]
    assert len(region["normals"]) == 4
    np.testing.assert_allclose(sorted(region["offsets"]), [1, 1, 1, 1])
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    ('{"N": [[1, 0]], "d": [1]}', "missing field 'A'"),
    ('{"N": [[1, 0]], "d": [1], "A": [[1, 0, 0]]}', "A must have 2 columns"),
    ('{"N": [[1, "x"]], "d": [1], "A": [[1, 0]]}', "N must be a 2-D array of numbers"),
])
def test_project_bad_input_is_one_line_without_traceback(tmp_path, content, message):
    problem = tmp_path / "bad.json"
    problem.write_text(content)
    out = tmp_path / "never.json"
    result = run("project", str(problem), "-o", str(out))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert message in result.stderr and str(problem) in result.stderr
    assert not out.exists()


def test_project_missing_file_and_output_folder(tmp_path):
    result = run("project", str(tmp_path / "nope.json"))
    assert result.returncode == 2 and "no such file" in result.stderr
    problem = tmp_path / "p.json"
    problem.write_text(json.dumps({"N": [[1, 0]], "d": [1], "A": [[1, 0]]}))
    result = run("project", str(problem), "-o", str(tmp_path / "missing" / "out.json"))
    assert result.returncode == 2 and "does not exist" in result.stderr
