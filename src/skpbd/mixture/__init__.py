"""Mixture models fitted by the shared EM engine, with GMR as ``predict``."""

from ._em import BaseMixture, ConditionalMixture
from ._gmm import GMM
from ._mfa import MFA
from ._tpgmm import TPGMM
from ._wrapped import WrappedGMM

__all__ = ["GMM", "BaseMixture", "ConditionalMixture", "TPGMM", "MFA", "WrappedGMM"]
