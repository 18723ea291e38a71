"""The README's main job, ``python -m skpbd``, runs and reports."""

import os
import subprocess
import sys


def test_python_m_skpbd(tmp_path):
    out = tmp_path / "demo.png"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", "skpbd", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "TPGMM" in proc.stdout and "reproduction" in proc.stdout
    assert out.stat().st_size > 10_000
