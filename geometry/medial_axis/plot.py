""":func:`plot_medial_axis`: the skeleton on a matplotlib axis (matplotlib is imported only when called).
"""

from __future__ import annotations

import numpy as np

from geometry.medial_axis.model import MedialAxis, _polygon_parts


def plot_medial_axis(ax, ma: MedialAxis, *, show_polygon: bool = True, show_radius: bool = False,
                     color: str | None = None):
    """Draw the polygon, the branches, junctions (squares) and ends (dots) on a matplotlib
    Axes, in mm; with ``show_radius`` the branch points are coloured by inscribed radius.
    Returns ``ax``. Matplotlib is imported only here."""
    import matplotlib.pyplot as plt  # noqa: F401  (deferred: geometry must not need it)

    if show_polygon:
        for part in _polygon_parts(ma.polygon):
            for ring in [part.exterior, *part.interiors]:
                x, y = ring.xy
                ax.plot(x, y, color="0.3", lw=0.8)
    cmap = plt.get_cmap("tab10")
    for b in ma.branches:
        ax.plot(b.points[:, 0], b.points[:, 1], color=color or cmap(b.index % 10), lw=1.5)
        if show_radius:
            ax.scatter(b.points[:, 0], b.points[:, 1], c=b.radius, s=4, cmap="viridis", zorder=3)
    for nodes, marker in ((ma.junctions(), "s"), (ma.ends(), "o")):
        if nodes:
            xy = np.array([ma.xy(n) for n in nodes])
            ax.plot(xy[:, 0], xy[:, 1], marker, color="k", ms=4, ls="none", zorder=4)
    ax.set_aspect("equal")
    return ax
