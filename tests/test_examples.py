"""Every script in examples/ runs headless, saves a figure and has a gallery header."""

import ast
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = sorted(EXAMPLES_DIR.glob("*.py"))


def test_examples_are_found():
    assert EXAMPLES, f"no example scripts found in {EXAMPLES_DIR}"


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs_and_saves_a_png(script, tmp_path):
    out = tmp_path / "output"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, str(script), "--out", str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, (
        f"{script.name} exited with {proc.returncode}\n"
        f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    )
    pngs = sorted(out.glob("*.png"))
    assert pngs, f"{script.name} wrote no PNG to --out {out}\nstdout:\n{proc.stdout}"
    assert all(p.stat().st_size > 0 for p in pngs)


def _load(script):
    spec = importlib.util.spec_from_file_location(script.stem, script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_has_a_gallery_header(script):
    # sphinx-gallery: a module docstring whose first line is the title,
    # underlined with '=' at least as long as the title.
    doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8")))
    assert doc, f"{script.name} has no module docstring"
    title, underline = doc.splitlines()[:2]
    assert title.strip() and set(underline) == {"="}, (title, underline)
    assert len(underline) >= len(title)


def test_fig4_finite_horizon_lqr_reduces_accelerations_and_jerks():
    """The report's Fig. 4 claim, as the example measures it."""
    ex = _load(EXAMPLES_DIR / "plot_minimal_intervention.py")
    t, y, _ = ex.make_demonstrations(
        n_demos=6, n_steps=ex.N_STEPS, duration=ex.DURATION, random_state=0
    )
    dt = t[1] - t[0]
    _, mean, cov, gains = ex.fit_controllers(t, y, dt)
    ref = ex.motion_stats(mean, dt)
    run = ex.reproduce(mean, gains["finite"], dt).position
    lqr = ex.motion_stats(run, dt)
    # Lower by a margin far above finite-difference noise (the example prints
    # 4.25 < 6.16, 12.2 < 35.3, 48.8 < 152).
    for key in ("mean |a|", "max |a|", "mean |j|"):
        assert lqr[key] < 0.8 * ref[key], (key, lqr[key], ref[key])
    # ... while staying inside the demonstrated variability.
    assert ex.mahalanobis(run, mean, cov).max() < ex.N_STD


# How sphinx-gallery executes a script: its text without the module docstring,
# no __file__, __doc__ empty, run from its folder, argv without options.
GALLERY_EXEC = """
import ast, sys
path = sys.argv[1]
tree = ast.parse(open(path, encoding="utf-8").read())
tree.body = tree.body[1:]  # the docstring becomes the gallery's text
sys.argv = [path]
exec(compile(tree, path, "exec"), {"__name__": "__main__", "__doc__": ""})
"""


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs_as_sphinx_gallery_runs_it(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-c", GALLERY_EXEC, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted((tmp_path / "output").glob("*.png"))
