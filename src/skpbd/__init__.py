"""skpbd: programming by demonstration as scikit-learn estimators.

Mixture models fitted by EM with GMR as ``predict`` (:mod:`skpbd.mixture`),
minimal-intervention control (:mod:`skpbd.control`), task frames
(:mod:`skpbd.frames`), DTW (:mod:`skpbd.alignment`), synthetic demonstrations
(:mod:`skpbd.datasets`), BIC/AIC scorers (:mod:`skpbd.model_selection`) and
optional matplotlib helpers (:mod:`skpbd.plotting`).

The models are those of the technical report: Sylvain Calinon, *A Programming by
Demonstration Model combining Statistics, Dynamical Systems and Optimal Control*,
technical report accompanying the PbDlib source codes,
http://programming-by-demonstration.org/lib/ (undated; its most recent references
are from 2014). Comments in the code cite its equation numbers.
"""

from .control import AttractorTransformer, LQRImpedance
from .mixture import GMM, MFA, TPGMM, WrappedGMM
from .model_selection import aic_scorer, bic_scorer

__version__ = "0.1.0.dev0"

__all__ = [
    "GMM",
    "MFA",
    "AttractorTransformer",
    "LQRImpedance",
    "TPGMM",
    "WrappedGMM",
    "__version__",
    "aic_scorer",
    "bic_scorer",
]
