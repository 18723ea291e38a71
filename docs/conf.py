"""Sphinx configuration of the skpbd documentation.

Build with warnings as errors (``pip install ".[docs]"`` first)::

    python -m sphinx -W -b html docs docs/_build/html
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_sphinxext"))
os.environ.setdefault("MPLBACKEND", "Agg")

from gallery_sources import stage  # noqa: E402
from saved_png_scraper import reset_argv, scraper  # noqa: E402

import skpbd  # noqa: E402

project = "skpbd"
author = "the skpbd developers"
copyright = "2026, the skpbd developers"  # noqa: A001
release = skpbd.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax shipped with the site: math without a CDN
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py"]
root_doc = "index"
default_role = "literal"
nitpicky = False

# API reference: one page per public name (docs/api.rst lists them).
autosummary_generate = True
autodoc_default_options = {"inherited-members": False}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types

# numpydoc: render the sections, and check every public docstring for the
# sections the project requires (tests/test_docs.py runs the same checks).
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = {"PR01", "RT01"}
numpydoc_validation_exclude = {
    # Named tuples returned by functions: their fields are documented as
    # Attributes, and nobody constructs them (no Parameters to document).
    r"^skpbd\.control\.(ImpedanceGains|Trajectory|FiniteHorizonSolution)$",
    r"^skpbd\.mixture\.ConditionalMixture$",
    r"\.__init__$",
    r"\._[a-z]",  # private helpers
    r"\.(count|index)$",  # tuple methods inherited by NamedTuple results
}

intersphinx_mapping = {
    "python": ("https://docs.python.org/3", None),
    "numpy": ("https://numpy.org/doc/stable/", None),
    "scipy": ("https://docs.scipy.org/doc/scipy/", None),
    "sklearn": ("https://scikit-learn.org/stable/", None),
    "matplotlib": ("https://matplotlib.org/stable/", None),
}
# The build must not depend on the network: intersphinx inventories that cannot
# be fetched only warn, which -W would turn into errors, so they are opt-in.
if not os.environ.get("SKPBD_DOCS_INTERSPHINX"):
    intersphinx_mapping = {}

# The gallery runs a staged copy of examples/ (titles underlined, see
# _sphinxext/gallery_sources.py); the scripts themselves stay plain Python.
GALLERY_SRC = stage(HERE.parent / "examples", HERE / "_build" / "gallery_src")

sphinx_gallery_conf = {
    "examples_dirs": str(GALLERY_SRC),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",  # execute every plot_*.py
    "ignore_pattern": r"__init__\.py",
    "reset_argv": reset_argv,
    "image_scrapers": (scraper,),
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "within_subsection_order": "FileNameSortKey",
    "doc_module": ("skpbd",),
    "backreferences_dir": None,
    "show_memory": False,
    "plot_gallery": "True",
}

# sphinx-gallery's configuration holds functions (the scraper): not cacheable.
suppress_warnings = ["config.cache"]


def _skip_metadata_routing(app, what, name, obj, skip, options):
    """Leave out scikit-learn's generated ``set_<method>_request`` methods."""
    if re.fullmatch(r"set_\w+_request", name):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_metadata_routing)


html_theme = "pydata_sphinx_theme"
html_title = f"skpbd {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
}
html_static_path: list[str] = []
html_show_sourcelink = False
