"""Any expert, fitted and queried in each track's agent-centric frame.

An expert over absolute positions fitted on some scenes says nothing about
another: leave-one-scene-out needs a frame that travels with the agent.
:class:`AgentCentric` moves every track into its own frame
(:mod:`topotorch.data.frames`): the origin at its ``anchor``-th point (the last
observed one of the protocol) and, with ``frame="heading"``, the x axis along its
heading there. The expert inside fits and conditions in that frame; its mixture is
moved back into the world (:meth:`~topotorch.distributions.TrajectoryMixture.moved`).

The homotopy classes stay the world frame's: words and P(h | p) pass through
unchanged, as the scene defines them. A frame is a rigid motion, so the expert's
likelihoods are the same in either frame, and the frame can be chosen like any other
setting: ``frame="auto"`` fits both and keeps the world's axes only if they predict
the validation tracks better by more than one standard error
(:func:`~topotorch.selection.choose_frame`). The heading frame comes first, as in the
conditional MDN's choice of its frame: a model in it does not depend on how a scene is
oriented, which is what a model fitted on other scenes has to do without.

Queries must observe at least ``anchor`` points, since the frame is read from them.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from numbers import Integral
from typing import ClassVar

import numpy as np
from sklearn.base import clone
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions

from topotorch._params import ordered
from topotorch.data.frames import agent_frame, to_frame
from topotorch.distributions import TrajectoryMixture
from topotorch.errors import ConfigError, DataError
from topotorch.lowlevel.base import LowLevelExpert
from topotorch.topology.words import Word

__all__ = ["FRAMES", "AgentCentric"]

log = logging.getLogger(__name__)

# heading: moved to the anchor point and rotated to the heading there; world: the
# world's axes, moved to the anchor point; auto: chosen on validation (heading first)
FRAMES = ("auto", "heading", "world")


class AgentCentric(LowLevelExpert):
    """``expert`` in each track's frame at its ``anchor``-th point.

    Parameters
    ----------
    expert : LowLevelExpert
        The expert fitted and queried in the frame (unfitted; a clone is fitted).
    anchor : int, default=8
        The frame's origin is each track's point ``anchor - 1`` (ETH/UCY's 8 observed
        points: the last observed one). Queries must observe at least this many.
    frame : {"auto", "heading", "world"}, default="auto"
        ``heading``: x points along the step into the origin; ``world``: the world's
        axes at the origin; ``auto``: chosen on validation, the heading frame unless
        the world's axes predict better by more than one standard error.

    Attributes
    ----------
    expert_ : LowLevelExpert
        The fitted expert, in the chosen frame.
    frame_ : str
        The chosen frame; ``frame_scores_`` and ``frame_source_`` say how.
    """

    _parameter_constraints: ClassVar[dict] = {
        "expert": [HasMethods(["fit", "posterior"]), None],
        "anchor": [Interval(Integral, 1, None, closed="left")],
        "frame": [StrOptions(ordered(FRAMES))],
    }

    def __init__(self, expert: LowLevelExpert | None = None, anchor: int = 8,
                 frame: str = "auto") -> None:
        self.expert = expert
        self.anchor = anchor
        self.frame = frame

    # ------------------------------------------------------------------ frames
    def _frame_of(self, Y: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        Y = np.asarray(Y, dtype=np.float64)
        if Y.ndim != 3 or Y.shape[-1] != 2 or Y.shape[1] < int(self.anchor):
            raise DataError(f"AgentCentric: tracks of shape (B, >= anchor={self.anchor}, 2) "
                            f"expected (the frame is read from the first {self.anchor} "
                            f"points), got {Y.shape}")
        return agent_frame(Y, int(self.anchor), rotate=frame == "heading")

    def _in_frame(self, X: np.ndarray | None, frame: str) -> np.ndarray | None:
        if X is None or len(X) == 0:
            return X
        origin, rot = self._frame_of(X, frame)
        return to_frame(np.asarray(X, dtype=np.float64), origin, rot)

    def _check_horizon(self, t_obs: int) -> None:
        if int(t_obs) < int(self.anchor):
            raise DataError(f"AgentCentric: the frame is read from the first {self.anchor} "
                            f"points, so a query must observe at least {self.anchor}; got "
                            f"t_obs={t_obs}")

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        X: np.ndarray,
        words: Sequence[Word] | None = None,
        *,
        valid: np.ndarray | None = None,
        X_val: np.ndarray | None = None,
        words_val: Sequence[Word] | None = None,
        class_probs_val: np.ndarray | None = None,
        candidates: Sequence[Word] | None = None,
        horizons_val: Sequence[int] | None = None,
        class_probs_train: np.ndarray | None = None,
        horizons_train: Sequence[int] | None = None,
    ) -> AgentCentric:
        """Fit ``expert`` on ``X`` (N, T, 2) moved into each track's frame; with
        ``frame="auto"`` once per frame, keeping the heading frame unless the world's
        axes predict ``X_val`` better by more than one standard error
        (:func:`~topotorch.selection.choose_frame`). The other arguments pass
        to the expert as they are (the classes are the world frame's)."""
        from topotorch.selection.frame import choose_frame

        self._validate_params()
        if self.expert is None:
            raise ConfigError("AgentCentric: give the expert to fit in the frame "
                              "(lowlevel.expert)")
        X = np.asarray(X, dtype=np.float64)
        for h in [*(horizons_val or []), *(horizons_train or [])]:
            self._check_horizon(h)
        extras = {"words_val": words_val, "valid": valid, "class_probs_val": class_probs_val,
                  "candidates": candidates, "horizons_val": horizons_val,
                  "class_probs_train": class_probs_train, "horizons_train": horizons_train}

        def fit_in(frame: str) -> LowLevelExpert:
            return clone(self.expert).fit(self._in_frame(X, frame), words,
                                          X_val=self._in_frame(X_val, frame), **extras)

        horizons = [int(h) for h in horizons_val] if horizons_val else [int(self.anchor)]
        frames = ["heading", "world"] if self.frame == "auto" else [self.frame]
        has_val = X_val is not None and len(X_val) > 0
        self.expert_, self.frame_, self.frame_scores_, self.frame_source_ = choose_frame(
            type(self.expert).__name__, frames, fit_in,
            (lambda model, frame: _scores(model, self._in_frame(X_val, frame), horizons,
                                          class_probs_val, candidates)) if has_val else None,
            n_val=len(X_val) if has_val else 0)
        self.n_steps_ = int(X.shape[1])
        return self

    @property
    def reads_training_class_probs(self) -> bool:
        """Whether the expert inside reads the training tracks' P(h | p)."""
        return bool(getattr(self.expert, "reads_training_class_probs", False))

    # ------------------------------------------------------------------ learned state
    def _check_fitted(self) -> None:
        if not hasattr(self, "expert_"):
            raise ConfigError("AgentCentric: fit before asking for a posterior")

    @property
    def classes_(self) -> list[Word]:
        self._check_fitted()
        return self.expert_.classes_

    @property
    def n_components_(self) -> int:
        self._check_fitted()
        return self.expert_.n_components_

    @property
    def obs_noise(self) -> float | None:
        return getattr(self.expert, "obs_noise", None)

    def training_horizons(self, n_steps: int, horizons: Sequence[int] | None) -> list[int] | None:
        return self.expert.training_horizons(n_steps, horizons)

    def naive_twin(self, **overrides) -> AgentCentric:
        """The expert's naive twin in the same frame: fitted where the expert's twin
        is (the GMM family's shared fit), with the chosen frame."""
        self._check_fitted()
        twin = type(self)(self.expert_.naive_twin(**overrides), self.anchor, self.frame_)
        inner = twin.expert
        if hasattr(inner, "n_steps_"):
            twin.expert_, twin.frame_ = inner, self.frame_
            twin.frame_scores_, twin.frame_source_ = {}, "given"
            twin.n_steps_ = self.n_steps_
            twin.expert = clone(inner)
        return twin

    # ------------------------------------------------------------------ conditioning
    def posterior(self, Y: np.ndarray, t_obs: int, class_probs: np.ndarray | None = None,
                  candidates: Sequence[Word] | None = None) -> TrajectoryMixture:
        """The expert's posterior given each query's first ``t_obs`` >= ``anchor``
        points, conditioned in the query's frame and moved back into the world."""
        self._check_fitted()
        self._check_horizon(t_obs)
        Y = np.asarray(Y, dtype=np.float64)
        origin, rot = self._frame_of(Y, self.frame_)
        local = self.expert_.posterior(to_frame(Y, origin, rot), t_obs, class_probs,
                                       candidates)
        return local.moved(origin, rot)

    def future_log_likelihood(self, Y: np.ndarray, horizons: Sequence[int],
                              class_probs: np.ndarray | None = None,
                              candidates: Sequence[Word] | None = None) -> np.ndarray:
        """(B, H) the expert's log p(y_{t+1..T} | y_{1..t}) in each track's frame (the
        same in the world: the frame is a rigid motion)."""
        self._check_fitted()
        for h in horizons:
            self._check_horizon(h)
        return self.expert_.future_log_likelihood(self._in_frame(Y, self.frame_), horizons,
                                                  class_probs, candidates)


def _scores(model, X: np.ndarray, horizons, class_probs, candidates) -> np.ndarray:
    from topotorch.selection.criterion import prediction_scores

    return prediction_scores(model, X, horizons, class_probs, candidates)
