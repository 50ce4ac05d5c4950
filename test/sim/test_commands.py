"""The dexrl sim commands write their pictures."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run(args, tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run([sys.executable, "-m", "dexrl_ros.cli", "sim", *args], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)


def _is_png(path):
    with open(path, "rb") as fh:
        return fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_trace_writes_png(tmp_path):
    out = tmp_path / "trace.png"
    res = _run(["trace", "--backend", "kinematic", "--seed", "1", "--out", str(out)], tmp_path)
    assert res.returncode == 0, res.stderr
    assert _is_png(out) and "steps" in res.stdout


def test_render_writes_png(tmp_path):
    out = tmp_path / "hand.png"
    res = _run(["render", "--out", str(out), "--width", "320", "--height", "240"], tmp_path)
    if res.returncode == 1 and "offscreen rendering failed" in res.stderr:
        pytest.skip("no offscreen OpenGL on this machine: " + res.stderr.strip().splitlines()[0])
    assert res.returncode == 0, res.stderr
    assert _is_png(out)


def test_bad_backend_is_a_usage_error(tmp_path):
    res = _run(["trace", "--backend", "bullet"], tmp_path)
    assert res.returncode == 2 and "bullet" in res.stderr


def test_pressure_curve_and_width_sweep(tmp_path):
    out = tmp_path / "p.png"
    res = _run(["pressure", "--out", str(out)], tmp_path)
    assert res.returncode == 0, res.stderr
    assert _is_png(out) and "MuJoCo points" in res.stdout
    res = _run(["widths", "--backend", "kinematic", "--episodes", "2", "--widths", "20,40"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert "20.0" in res.stdout and "40.0" in res.stdout
    res = _run(["widths", "--backend", "kinematic", "--widths", "80"], tmp_path)
    assert res.returncode == 2 and "object_width" in res.stderr


def test_stick_slip_trace_writes_png_and_shows_the_jumps(tmp_path):
    import re

    out = tmp_path / "stickslip.png"
    res = _run(["stickslip", "--out", str(out)], tmp_path)
    assert res.returncode == 0, res.stderr
    assert _is_png(out)
    jumps = [float(x) for x in re.findall(r": (\d+(?:\.\d+)?)", res.stdout.split("counts:")[1])]
    ideal, sliding, stick = jumps
    assert stick > 3 * ideal and stick > 2 * sliding, res.stdout
