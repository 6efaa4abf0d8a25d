"""Why a channel of a window has no estimate: :class:`Failure`, on every identification result.

``ChannelEstimate.failure`` (and ``WindowArrays.failure``, ``solve.Solution.failure``) says which
check refused the channel; ``reason`` keeps the human-readable detail (e.g. how many regression rows
there were). Callers branch on the enum, never on the text.
"""
from __future__ import annotations

from enum import Enum

__all__ = ["Failure"]


class Failure(str, Enum):
    non_finite = "non_finite"            # nan / inf samples in the window
    flat_line = "flat_line"              # constant signal
    overflow = "overflow"                # samples so large that the statistics overflowed (reset)
    too_few_samples = "too_few_samples"  # fewer regression rows than the model needs
    singular = "singular"                # (near-)collinear regressors
    non_finite_statistics = "non_finite_statistics"
    no_dof = "no_dof"                    # no residual degrees of freedom

    @property
    def message(self) -> str:
        """The default ``reason`` text."""
        return _MESSAGES[self]


_MESSAGES = {
    Failure.non_finite: "non-finite samples (nan/inf) in window",
    Failure.flat_line: "flat line: constant signal",
    Failure.overflow: "samples too large: statistics overflowed, channel state reset",
    Failure.too_few_samples: "too few samples",
    Failure.singular: "singular regressors (constant or degenerate signal)",
    Failure.non_finite_statistics: "non-finite statistics",
    Failure.no_dof: "no residual degrees of freedom",
}
