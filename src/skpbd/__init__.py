"""skpbd: programming by demonstration as scikit-learn estimators.

Mixture models fitted by EM with GMR as ``predict`` (:mod:`skpbd.mixture`),
minimal-intervention control (:mod:`skpbd.control`), task frames
(:mod:`skpbd.frames`), DTW (:mod:`skpbd.alignment`), synthetic demonstrations
(:mod:`skpbd.datasets`), BIC/AIC scorers (:mod:`skpbd.model_selection`) and
optional matplotlib helpers (:mod:`skpbd.plotting`).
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
