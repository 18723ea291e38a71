"""The README's quickstart runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quickstart_runs(capsys):
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python block"
    namespace: dict = {}
    exec(compile(blocks[0], "README quickstart", "exec"), namespace)  # noqa: S102
    assert namespace["mean"].shape == (200, 2)
    assert namespace["cov"].shape == (200, 2, 2)
    assert namespace["rows"].shape == (200, 6)
    assert "n_components" in capsys.readouterr().out


def test_task_frames_block_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in blocks if "TPGMM" in b)
    namespace: dict = {}
    exec(compile(block, "README task frames", "exec"), namespace)  # noqa: S102
    assert namespace["ref"].shape == (100, 2)
    assert namespace["gains"].damping.shape == (100, 2, 2)
    assert "(100, 2, 2)" in capsys.readouterr().out
