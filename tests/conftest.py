"""Helpers shared by the tests, as fixtures.

- ``nlk_cli``: run the ``nlk`` command in a fresh interpreter (as a user's shell does);
- ``one_line_error``: check that a finished ``nlk`` process failed with exactly one line on
  stderr (no traceback) and return that line;
- ``two_lane_road``: two parallel 3.5 m lanes through a left and a right curve, as one
  :class:`~nlk.plugin.road.RoadLines` (for closed-loop tests that change lanes).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def run_nlk(*args, cwd=None, timeout: float = 300.0) -> subprocess.CompletedProcess:
    """``nlk ARGS...`` in a new interpreter of this environment; output captured as text."""
    return subprocess.run([sys.executable, "-m", "nlk.tools.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def check_one_line_error(result: subprocess.CompletedProcess, code: int = 2) -> str:
    """The one stderr line of a refused ``nlk`` run (exit ``code``, no traceback)."""
    lines = [ln for ln in result.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    assert result.returncode == code, (result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr, result.stderr
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.fixture(scope="session")
def nlk_cli():
    """``nlk_cli(*args, cwd=None, timeout=300)``: run ``nlk`` as a subprocess (see :func:`run_nlk`)."""
    return run_nlk


@pytest.fixture(scope="session")
def one_line_error():
    """``one_line_error(result, code=2)``: the single stderr line of a refused run."""
    return check_one_line_error


def make_two_lane_road():
    """(lines, right lane id, left lane id): lanes 3.5 m apart through a 350 m left and a 300 m
    right curve, the left lane the right one offset along the normals."""
    from nlk.plugin.road import RoadLines, sections_polyline

    pts = sections_polyline([("straight", 150, 0), ("curve", 300, 350.0), ("straight", 100, 0),
                             ("curve", 250, -300.0), ("straight", 400, 0)], step_m=1.0)
    seg = np.diff(pts, axis=0)
    nrm = np.column_stack([-seg[:, 1], seg[:, 0]]) / np.hypot(*seg.T)[:, None]
    nrm = np.vstack([nrm, nrm[-1:]])
    lines = RoadLines()
    a = lines.add(pts, 3.5, name="right lane", left_clearance_m=3.5)
    b = lines.add(pts + 3.5 * nrm, 3.5, name="left lane", right_clearance_m=3.5)
    return lines, a, b


@pytest.fixture
def two_lane_road():
    """A fresh :func:`make_two_lane_road` (its lines are not shared between tests)."""
    return make_two_lane_road()


# ------------------------------------------------------------------ the wheel's game scenarios
GAME = None
try:
    import sumo

    GAME = Path(sumo.SUMO_HOME) / "tools" / "game"
except ImportError:
    pass
needs_game = pytest.mark.skipif(GAME is None or not (GAME / "ramp.sumocfg").is_file(),
                                reason="the eclipse-sumo wheel's tools/game/ramp.sumocfg is not installed")


@pytest.fixture
def ramp(tmp_path) -> Path:
    """The game's ramp scenario, copied (with its network, routes and additionals) into tmp_path."""
    shutil.copytree(GAME / "ramp", tmp_path / "ramp")
    for name in ("ramp.sumocfg", "input_additional.add.xml"):
        shutil.copy(GAME / name, tmp_path / name)
    return tmp_path / "ramp.sumocfg"
