"""Static pictures of PoleWatch results (matplotlib, headless Agg backend).

* :mod:`.poles`     pole maps: z-plane with the unit circle and the (f, zeta) plane, 3-sigma ellipses
                    from each pole's own covariance, class clouds and reference regions;
* :mod:`.campbell`  natural frequency vs running speed with the 1X, 2X ... lines;
* :mod:`.waterfall` spectrum vs speed (or time) of a displacement record;
* :mod:`.orbit`     shaft centre orbit (x, y);
* :mod:`.figures`   the seed paper's figures regenerated from simulation (``make figures``).

Functions take plain data (pole JSON dicts as written by ``polewatch identify``, arrays), draw on
given axes or a new figure, and return the figure; :func:`save` writes it.
"""
from __future__ import annotations

from schemas.optional import require

matplotlib = require("matplotlib")
matplotlib.use("Agg")  # the service and CI have no display; must precede pyplot imports

from service.plots.common import save  # noqa: E402

__all__ = ["save"]
