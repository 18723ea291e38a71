"""Mixture models fitted by the shared EM engine, with GMR as ``predict``.

GMM and its regularization (report §2-§2.1), MFA (§2.2), the wrapped GMM (§2.3),
GMR (§3) and the task-parameterized GMM (§6) of S. Calinon's technical report *A
Programming by Demonstration Model combining Statistics, Dynamical Systems and
Optimal Control* (see :mod:`skpbd`).
"""

from ._em import BaseMixture, ConditionalMixture
from ._gmm import GMM
from ._mfa import MFA
from ._tpgmm import TPGMM
from ._wrapped import WrappedGMM

__all__ = ["GMM", "BaseMixture", "ConditionalMixture", "TPGMM", "MFA", "WrappedGMM"]
