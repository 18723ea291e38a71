"""Gallery support for examples that save their figures as PNG files.

Every script in ``examples/`` runs as ``python examples/plot_x.py --out DIR``:
it saves its figures to ``DIR`` and closes them. In the gallery, sphinx-gallery
runs the same script with ``--out`` pointing to a scratch directory
(:func:`reset_argv`), and :func:`scraper` embeds the PNG files that the script
wrote there. Figures a script leaves open without saving are embedded by
sphinx-gallery's own matplotlib scraper, so both styles of example work.
"""

from __future__ import annotations

import ast
import shutil
import tempfile
from pathlib import Path

from sphinx_gallery.scrapers import figure_rst, matplotlib_scraper

_ROOT = Path(tempfile.mkdtemp(prefix="skpbd-gallery-"))
_SEEN: set[Path] = set()


def _out_dir(src_file) -> Path:
    return _ROOT / Path(src_file).stem


def reset_argv(gallery_conf, script_vars) -> list[str]:
    """Run each example as ``python plot_x.py --out <scratch directory>``.

    sphinx-gallery calls this just before it executes the script. Besides the
    arguments, it gives the script the ``__doc__`` and ``__file__`` it has when
    run directly (sphinx-gallery blanks the first and omits the second), so that
    ``argparse`` descriptions and default paths work the same in both.
    """
    src = Path(script_vars["src_file"]).resolve()
    example_globals = script_vars.get("example_globals")
    if example_globals is not None:
        tree = ast.parse(src.read_text(encoding="utf-8"))
        example_globals["__doc__"] = ast.get_docstring(tree) or ""
        example_globals["__file__"] = str(src)
    return ["--out", str(_out_dir(src))]


def scraper(block, block_vars, gallery_conf) -> str:
    """Embed the PNGs the block saved to its ``--out`` directory (else open figures)."""
    out = _out_dir(block_vars["src_file"])
    new = sorted(p for p in out.glob("*.png") if p not in _SEEN) if out.is_dir() else []
    if not new:
        return matplotlib_scraper(block, block_vars, gallery_conf)
    import matplotlib.pyplot as plt

    plt.close("all")  # drawn and saved already: do not embed twice
    rst = ""
    for png, target in zip(new, block_vars["image_path_iterator"], strict=False):
        _SEEN.add(png)
        shutil.copyfile(png, target)
        # One figure per row at full width: the report figures are wide panels.
        rst += figure_rst([target], gallery_conf["src_dir"])
    return rst
