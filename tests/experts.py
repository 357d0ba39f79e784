"""Keywords that pin the GMM experts to the paper's structure: fixed counts, full
covariances, no basis. The defaults (``lowlevel=gmm``) choose all three on validation,
which takes several fits; tests about something else (weights, persistence, the online
path, bad inputs) pin them, so that they stay quick and their numbers stay as they are."""

from __future__ import annotations

PAPER = {"allocation": "fixed", "covariance": "full", "basis": "none"}
PAPER_NAIVE = {"covariance": "full", "basis": "none"}


def paper(**params) -> dict:
    """ClassGMM keywords: the paper's structure, with ``params`` on top."""
    return {**PAPER, **params}


def paper_naive(**params) -> dict:
    """NaiveGMM keywords: full covariances, no basis, with ``params`` on top."""
    return {**PAPER_NAIVE, **params}
