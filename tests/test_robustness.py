"""Issue 17: no silent nonsense. Bad files and values, interrupts, workers and consistent outputs."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest

from pipeline.config import load_config
from pipeline.errors import ConfigError, InputError
from pipeline.forceconstraints import ForceParameters
from pipeline.output import json_text, write_files

ROOT = Path(__file__).resolve().parent.parent
PEG = ROOT / "meshes" / "square_peg" / "square_peg.stl"
BLOCK = ROOT / "meshes" / "square_peg" / "square_hole_block.stl"


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def config_file(tmp_path, extra="", name="c.yaml"):
    path = tmp_path / name
    path.write_text(f"insertor: {{mesh: {PEG}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n{extra}")
    return path


# -- configuration files --------------------------------------------------------------------------

def test_yaml_exponent_without_dot_is_a_number(tmp_path):
    cfg = load_config(config_file(tmp_path, "contacts: {translation: 1e-4, rotation: 2E-3}\n"))
    assert cfg.contacts.translation == (1e-4,) * 3
    assert cfg.contacts.rotation == (2e-3,) * 3


def test_duplicate_yaml_key_is_an_error(tmp_path):
    path = config_file(tmp_path, "forces: {mu: 0.2}\nforces: {mu: 0.3}\n")
    with pytest.raises(ConfigError, match=r"'forces' given twice \(lines 3 and 4\)"):
        load_config(path)


@pytest.mark.parametrize("field", ["f_min", "f_max"])
def test_negative_forces_are_errors(tmp_path, field):
    with pytest.raises(ConfigError, match=f"forces: {field} must be a nonnegative number"):
        load_config(config_file(tmp_path, f"forces: {{{field}: -1}}\n"))
    with pytest.raises(InputError, match=field):
        ForceParameters(**{field: -2.0})


def test_schedule_fields_of_the_command_are_read(tmp_path):
    cfg = load_config(config_file(tmp_path, "forces: {lateral_mu: mu, mu: 0.3}\n"
                                            "schedule: {nominal_force: 8, margin: 2, slip_angle: 0.2}\n"))
    assert cfg.schedule.nominal_force == 8.0 and cfg.schedule.margin == 2.0 and cfg.schedule.slip_angle == 0.2
    assert cfg.schedule.forces.lateral_mu == 0.3
    with pytest.raises(ConfigError, match="schedule.nominal_force"):
        load_config(config_file(tmp_path, "schedule: {nominal_force: -8}\n"))


def test_config_that_is_not_text_or_is_a_folder(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"\xff\xfe\x00insertor")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(bad)
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)
    r = cli("run", str(bad), "-o", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


# -- the projection problem file ------------------------------------------------------------------

@pytest.mark.parametrize("problem, message", [
    ({"N": [[1, True]], "d": [1], "A": [[1, 0]]}, "field 'N' must hold numbers; found true"),
    ({"N": [[1, 0]], "d": [1], "A": [[1, 0]], "extra": 1}, "unknown field"),
    ({"N": [[1, 0]], "d": [False], "A": [[1, 0]]}, "field 'd' must hold numbers; found false"),
])
def test_project_problem_refused(tmp_path, problem, message):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(problem))
    r = cli("project", str(path))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_project_output_a_folder(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"N": [[1, 0], [-1, 0], [0, 1], [0, -1]], "d": [1, 1, 1, 1], "A": [[1, 0]]}))
    r = cli("project", str(path), "-o", str(tmp_path))
    assert r.returncode == 2 and "-o" in r.stderr and "is a folder" in r.stderr


# -- command line ----------------------------------------------------------------------------------

def test_version():
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("pipeline ") and r.stdout.split()[1][0].isdigit()


@pytest.mark.parametrize("args, flag", [(["run", "--time-limit", "-1"], "--time-limit"),
                                        (["run", "--max-size", "0"], "--max-size"),
                                        (["simulate", "--samples", "-3"], "--samples"),
                                        (["simulate", "--errors", "-1"], "--errors")])
def test_bad_flag_values_refused_before_any_work(tmp_path, args, flag):
    t0 = time.perf_counter()
    r = cli(*args, "-o", str(tmp_path / "o"))
    assert r.returncode == 2 and flag in r.stderr
    assert not (tmp_path / "o").exists()  # refused before the output folder was even made
    assert time.perf_counter() - t0 < 30


# -- outputs ---------------------------------------------------------------------------------------

def test_write_files_replaces_none_when_one_fails(tmp_path):
    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "b.html").mkdir()  # a directory in the way of the second file
    with pytest.raises(InputError, match="b.html"):
        write_files({tmp_path / "a.json": "new a", tmp_path / "b.html": "new b"})
    assert (tmp_path / "a.json").read_text() == "old a"
    assert not list(tmp_path.glob(".*.tmp"))


def test_write_files_removes_temporary_files_of_dead_writers(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".schedule.json.{dead.stdout.strip()}.abcd.tmp"
    stale.write_text("half")
    write_files({tmp_path / "schedule.json": "{}"})
    assert not stale.exists() and (tmp_path / "schedule.json").read_text() == "{}"


def test_write_files_takes_turns(tmp_path):
    """Two writers of one folder never interleave: each pair of files is from one writer."""
    errors = []

    def writer(tag):
        try:
            for i in range(40):
                write_files({tmp_path / "schedule.json": f"{tag}{i}", tmp_path / "report.html": f"{tag}{i}"})
                if (tmp_path / "schedule.json").read_text()[0] not in "ab":
                    errors.append("garbage")
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    seen = []

    def reader():
        import fcntl

        for _ in range(200):
            fd = os.open(tmp_path, os.O_RDONLY)
            fcntl.flock(fd, fcntl.LOCK_EX)  # as a writer would: read a settled pair
            try:
                if (tmp_path / "schedule.json").exists() and (tmp_path / "report.html").exists():
                    seen.append(((tmp_path / "schedule.json").read_text(), (tmp_path / "report.html").read_text()))
            finally:
                os.close(fd)

    threads = [threading.Thread(target=writer, args=(t,)) for t in "ab"] + [threading.Thread(target=reader)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert seen and all(s == r for s, r in seen)


def test_two_runs_into_one_folder_write_files_that_belong_together(tmp_path):
    out = tmp_path / "out"
    runs = [subprocess.Popen([sys.executable, "-m", "pipeline.cli", "run", str(ROOT / "configs" / c), "-o", str(out),
                              "-q", "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for c in ("square_peg.yaml", "agh_square.yaml")]
    for r in runs:
        r.communicate(timeout=300)
        assert r.returncode == 0
    schedule = json.loads((out / "schedule.json").read_text())
    html = (out / "report.html").read_text()
    name = load_config(schedule["config"]).name
    assert f"<title>Wrench schedule: {name}</title>" in html.replace("&#x27;", "'")
    assert not list(out.glob(".*.tmp"))


# -- interrupts and workers ------------------------------------------------------------------------

def _children(pid):
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _start_run(tmp_path, *extra):
    out = tmp_path / "out"
    out.mkdir()
    (out / "schedule.json").write_text("previous")
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "run", str(ROOT / "configs" / "agh_hexagonal.yaml"),
                             "-o", str(out), "-q", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    return proc, out


def _wait_for_workers(proc, n, timeout=60):
    t0 = time.time()
    while time.time() - t0 < timeout:
        kids = [k for k in _children(proc.pid) if _alive(k)]
        if len(kids) >= n:
            return kids
        time.sleep(0.1)
    raise AssertionError("the workers did not start")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers on Linux only")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_run_leaves_no_worker(tmp_path, sig):
    proc, out = _start_run(tmp_path, "--workers", "3")
    kids = _wait_for_workers(proc, 3)
    os.kill(proc.pid, sig)
    proc.communicate(timeout=60)
    deadline = time.time() + 10
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if _alive(k)]
    assert proc.returncode in (128 + sig, -sig)
    assert (out / "schedule.json").read_text() == "previous"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process groups")
@pytest.mark.parametrize("delay", [0.3, None])
def test_ctrl_c_is_one_line_and_writes_nothing(tmp_path, delay):
    proc, out = _start_run(tmp_path, "--workers", "3")
    if delay is None:
        _wait_for_workers(proc, 3)
    else:
        time.sleep(delay)  # during the imports
    os.killpg(proc.pid, signal.SIGINT)  # as the terminal does: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "Traceback" not in err and err.strip().splitlines()[-1] == \
        "pipeline: interrupted (SIGINT); no output written"
    assert (out / "schedule.json").read_text() == "previous" and not (out / "report.html").exists()


def test_an_interrupt_during_an_import_is_raised_once_the_import_is_over(monkeypatch):
    """Ctrl-C while a module is being imported is recorded and raised by a timer after the import
    (an exception raised inside the import machinery crashed the interpreter now and then);
    outside an import it is raised at once, and the pending timer is cancelled."""
    from pipeline import processes

    monkeypatch.setattr(processes, "_FIRED", [])
    armed = []
    monkeypatch.setattr(signal, "setitimer", lambda which, seconds: armed.append(seconds))

    class Code:
        def __init__(self, name):
            self.co_filename = name

    class Frame:
        def __init__(self, name, back=None):
            self.f_code, self.f_back = Code(name), back

    inside = Frame("numpy/__init__.py", Frame("<frozen importlib._bootstrap>", Frame("pipeline/cli.py")))
    processes._handler(signal.SIGINT, inside)  # no exception: deferred
    assert processes._FIRED == [signal.SIGINT] and armed == [processes.DEFER_SECONDS]
    processes._handler(signal.SIGALRM, inside)  # the timer, the import still under way: again
    assert armed == [processes.DEFER_SECONDS] * 2
    with pytest.raises(processes.Interrupted) as info:
        processes._handler(signal.SIGALRM, Frame("pipeline/cli.py"))  # the import is over
    assert info.value.signum == signal.SIGINT and armed[-1] == 0.0
    monkeypatch.setattr(processes, "_FIRED", [])
    processes._handler(signal.SIGALRM, Frame("pipeline/cli.py"))  # a stray alarm: nothing


def test_backend_failure_of_project_names_the_file(tmp_path, monkeypatch, capsys):
    """A cddlib failure (its 'numerical inconsistency') reaches the user with the problem file's name."""
    import pipeline.cli as cli_module
    from pipeline.errors import BackendError

    path = tmp_path / "p.json"
    path.write_text(json.dumps({"N": [[1, 0], [-1, 0], [0, 1], [0, -1]], "d": [1, 1, 1, 1], "A": [[1, 0]]}))

    def failing(*a, **k):
        raise BackendError("cddlib failed converting 4 halfspaces in R^2 to generators: numerical inconsistency")

    monkeypatch.setattr("pipeline.projection.project", failing)
    code = cli_module.main(["project", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"pipeline: error: {path}: cddlib failed") and "numerical inconsistency" in err


def test_full_disk_is_one_line_and_leaves_the_old_files(tmp_path, monkeypatch):
    import errno

    import pipeline.output as output

    (tmp_path / "schedule.json").write_text("old")
    real = os.fdopen

    class Full:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(output.os, "fdopen", lambda fd, *a, **k: Full(real(fd, *a, **k)))
    with pytest.raises(InputError, match="No space left on device"):
        write_files({tmp_path / "schedule.json": "new", tmp_path / "report.html": "new"})
    assert (tmp_path / "schedule.json").read_text() == "old" and not (tmp_path / "report.html").exists()
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("extra, message", [
    ("schedule: {nominal_force: 400}\n", r"schedule: nominal_force \(400.0 N\) is more than six contacts at f_max"),
    ("forces: {f_min: 60, f_max: 50}\n", r"f_min \(60.0\) must not exceed f_max \(50.0\)"),
    ("schedule: {nominal_force: 30, force_bound: 20}\n", r"schedule: nominal_force \(30.0 N\) exceeds force_bound"),
    ("contacts: {clearance: 1.0e-6, geometric_tolerance: 1.0e-5}\n", "exceeds contacts.clearance"),
])
def test_values_that_make_the_model_meaningless(tmp_path, extra, message):
    with pytest.raises(ConfigError, match=message):
        load_config(config_file(tmp_path, extra))


def test_json_text_is_the_data_and_keeps_non_finite_numbers():
    """orjson's text reads back as the standard library's; data with an infinity or NaN (which
    orjson would write as null) keeps them, through the standard library."""
    import math

    import numpy as np

    data = {"a": [0.1, 1e-05, -0.0, 1e300, 5e-324, 2 ** 60, None, True, "x"], "nested": [{"b": (1.5, [2.0])}],
            "array": np.arange(3.0)}
    text = json_text(data)
    assert json.loads(text) == {**json.loads(json.dumps({k: v for k, v in data.items() if k != "array"})),
                                "array": [0.0, 1.0, 2.0]}
    assert text.endswith("\n") and "\n  " in text  # small: indented
    for bad in (float("inf"), -math.inf, float("nan")):
        back = json.loads(json_text({"a": [1.0, {"b": [bad]}]}))["a"][1]["b"][0]
        assert back is not None and (math.isnan(back) if math.isnan(bad) else back == bad)
    big = {"x": [0.123456789] * 200_000}  # beyond the indenting limit: compact
    assert "\n" not in json_text(big).rstrip("\n") and json.loads(json_text(big)) == big


def test_no_critical_point_says_how_close_the_parts_come(tmp_path, capsys):
    """A clearance fit: without contact_horizon the horizon defaults to twice the parts' nearest
    lateral approach, said on stderr, which for the Factory round pair is the radial clearance
    between the fitted cylinders, and the insertion has critical points; with a horizon set below
    the clearance there is none, and the run says so with the parts' nearest approach."""
    from pipeline.cli import main
    from pipeline.parts import load_part
    from pipeline.surfaces import smooth_patches

    factory = ROOT / "meshes" / "third_party" / "isaacgymenvs_factory"
    peg, hole = factory / "factory_round_peg_8mm_loose.obj", factory / "factory_round_hole_8mm_subdiv_3x.obj"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        radius = [next(p.radius for p in smooth_patches(load_part(f, unit="m")) if p.kind == "cylinder")
                  for f in (peg, hole)]
    parts = (f"insertor: {{mesh: {peg}, unit: m}}\ncontainer: {{mesh: {hole}, unit: m}}\n"
             "trajectory: {mode: poses, start: {translation: [0, 0, 0.014]}, goal: {translation: [0, 0, 0]}}\n")
    config = tmp_path / "round.yaml"
    config.write_text(parts)
    assert main(["critical-points", str(config)]) == 0
    captured = capsys.readouterr()
    line = next(x for x in captured.err.splitlines() if "contact_horizon" in x)
    assert "the default for parts with a clearance" in line
    clearance = float(re.search(r"nearest lateral approach along the insertion, ([0-9.e+-]+) m", line).group(1))
    assert clearance == pytest.approx(radius[1] - radius[0], rel=0.1)
    horizon = float(re.search(r"contact horizon ([0-9.e+-]+) mm", captured.out).group(1)) * 1e-3
    assert horizon == pytest.approx(2 * clearance, rel=1e-2) and " 0 critical points" not in captured.out
    config.write_text(parts + "contact_horizon: 1.0e-8\n")
    assert main(["critical-points", str(config)]) == 0
    line = next(x for x in capsys.readouterr().err.splitlines() if "no critical point" in x)
    assert "(1e-08 m)" in line and "set contact_horizon above that" in line
    nearest = float(re.search(r"come no closer than ([0-9.e+-]+) m", line).group(1))
    assert nearest == pytest.approx(radius[1] - radius[0], rel=0.1)
