"""The README's main job, ``python -m skpbd``, runs and reports."""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from skpbd._tp_demo import run

# Run ``python -m skpbd`` with matplotlib made unimportable by a meta-path hook,
# as on a machine without the ``plot`` extra.
NO_MATPLOTLIB = """
import runpy, sys

class _NoMatplotlib:
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, _NoMatplotlib())
sys.argv = ["skpbd", *sys.argv[1:]]
runpy.run_module("skpbd", run_name="__main__", alter_sys=True)
"""


def _run(args, code=None, timeout=300):
    cmd = [sys.executable, "-W", "error"]
    cmd += ["-c", code, *args] if code else ["-m", "skpbd", *args]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        cmd, capture_output=True, text=True, timeout=timeout, env=env, check=False
    )


def test_python_m_skpbd(tmp_path):
    out = tmp_path / "demo.png"
    proc = _run(["--out", str(out)])  # -W error: the demo's fits must not warn
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "TPGMM" in proc.stdout and "reproduction" in proc.stdout
    assert "the minimum, inside the grid" in proc.stdout
    assert out.stat().st_size > 10_000


def test_without_matplotlib_says_how_to_install_before_any_work(tmp_path):
    out = tmp_path / "demo.png"
    proc = _run(["--out", str(out)], code=NO_MATPLOTLIB, timeout=60)
    assert proc.returncode == 1
    assert 'pip install "skpbd[plot]"' in proc.stderr
    assert "--no-plot" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""  # nothing was computed before the check
    assert not out.exists()


def test_no_plot_runs_the_pipeline_without_matplotlib(tmp_path):
    proc = _run(["--no-plot"], code=NO_MATPLOTLIB)
    assert proc.returncode == 0, proc.stderr
    assert "reproduction" in proc.stdout and "figure saved" not in proc.stdout


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_demo_fits_do_not_warn_and_bic_grid_contains_the_minimum(seed):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = run(n_situations=2, random_state=seed)
    bic = np.asarray(result.bic)
    best = int(np.argmin(bic))
    assert result.bic_inside
    assert 0 < best < len(bic) - 1
    assert result.tpgmm.n_components == result.components[best]
    # The curve rises on both sides of the chosen K (a minimum, not a plateau
    # edge): its neighbours on the grid are larger by more than rounding.
    scale = np.abs(bic).max()
    assert bic[best - 1] - bic[best] > 1e-9 * scale
    assert bic[best + 1] - bic[best] > 1e-9 * scale
    assert result.tpgmm.converged_ and result.gmm.converged_
