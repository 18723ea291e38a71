"""Stage ``examples/`` for sphinx-gallery without changing the scripts.

sphinx-gallery takes the first paragraph of an example's docstring as its title
only when it is underlined (reST). The scripts of ``examples/`` open with a plain
one-line summary, as a Python module docstring does. :func:`stage` copies the
directory and underlines that first line where it is not underlined already, so
the gallery shows every script under its own summary.
"""

from __future__ import annotations

import ast
import re
import shutil
from pathlib import Path

_UNDERLINE = re.compile(r"^([=\-~^*+#])\1+\s*$")


def _titled(source: str) -> str:
    docstring = ast.get_docstring(ast.parse(source), clean=False)
    if not docstring:
        return source
    lines = docstring.strip("\n").splitlines()
    if len(lines) > 1 and _UNDERLINE.match(lines[1]):
        return source
    title = lines[0].strip()
    start = source.index(title)
    end = start + len(title)
    return source[:end] + "\n" + "=" * len(title) + source[end:]


def stage(src: Path, dst: Path) -> Path:
    """Copy ``src`` to a fresh ``dst``, titling each ``.py`` docstring; return dst."""
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for path in sorted(src.iterdir()):
        if path.is_file() and path.suffix in {".py", ".rst", ".txt"}:
            text = path.read_text(encoding="utf-8")
            if path.suffix == ".py":
                text = _titled(text)
            (dst / path.name).write_text(text, encoding="utf-8")
    return dst
