"""Links from scikit-learn's HTML display of an estimator to its API page.

scikit-learn draws an estimator in a notebook as an HTML diagram whose "?" button
opens ``estimator._get_doc_link()``. :class:`DocLinkMixin` sets the three hooks
that :class:`sklearn.base.BaseEstimator` reads for that link so that it points to
the estimator's page in skpbd's API reference (``docs/api.rst``, pages generated
under ``api/generated/``).
"""

from __future__ import annotations

import itertools

__all__ = ["DOC_ROOT", "DocLinkMixin"]

#: Root URL of the published documentation (the output of ``docs/``).
DOC_ROOT = "https://skpbd.readthedocs.io/en/latest/"


class DocLinkMixin:
    """Point scikit-learn's HTML "?" link to the class's page in the API reference.

    Put it before :class:`~sklearn.base.BaseEstimator` in the bases. The page of a
    class is ``api/generated/<public module>.<class name>.html`` where the public
    module is the class's module up to its first private part
    (``skpbd.mixture._gmm`` -> ``skpbd.mixture``), the module ``docs/api.rst``
    documents it under.
    """

    _doc_link_module = "skpbd"
    _doc_link_template = DOC_ROOT + "api/generated/{module}.{name}.html"

    def _doc_link_url_param_generator(self) -> dict[str, str]:
        """The template's fields for this estimator's class.

        Returns
        -------
        dict
            ``module``: the public module of the class; ``name``: its name.
        """
        cls = type(self)
        public = itertools.takewhile(
            lambda part: not part.startswith("_"), cls.__module__.split(".")
        )
        return {"module": ".".join(public), "name": cls.__name__}
