"""The live plots: the session's recent history in a panel docked left of the 3D view."""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot

PLOT_SECONDS = 10.0
PLOTS = (  # title, then (series of GET /api/history, label, colour) per line
    ("normalised manipulability", (("manipulability_normalized", "m / m_max", "#d62728"),)),
    ("gaze distance [m]", (("gaze_distance", "d_h", "#1f77b4"),)),
    ("min obstacle distance [m]", (("min_obstacle_distance", "d", "#9467bd"),)),
    (
        "separation S vs S_p [m]",
        (("separation", "S", "#ff7f0e"), ("protective_distance", "S_p", "#8c564b")),
    ),
    ("speed scale", (("speed_scale", "s", "#17becf"),)),
    ("deviation from path [m]", (("deviation", "e", "#2ca02c"),)),
    ("period solve time [µs]", (("solve_time_us", "µs", "#7f7f7f"),)),
)


def plotted(t: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, ...]:
    """What a plot is sent for the times ``t`` and its ``lines`` (one row per line, NaN where the
    session had no value): uPlot scales no axis over a series with NaN in it, and a new axis
    given to a plot makes the viewer rebuild it and stop following its data, so no NaN is sent.
    The times at which no line has a value are left out (unless none has: the plot is sent as is,
    blank with its time axis); at the others a line without a value is drawn at 0 (S_p without
    monitoring: no separation is required)."""
    shown = ~np.isnan(lines).all(axis=0)
    if not shown.any():
        return (t, *lines)
    return (t[shown], *np.nan_to_num(lines[:, shown], nan=0.0))


class Plots:
    """One uPlot per entry of :data:`PLOTS`, in their own window docked left, so they stay in
    view while the sliders of the main panel move."""

    def __init__(self, server: viser.ViserServer) -> None:
        panel = server.gui.add_panel()
        with panel.add_tab("Live plots", viser.Icon.CHART_LINE):
            self.plots = [
                (
                    tuple(key for key, _, _ in lines),
                    server.gui.add_uplot(
                        (np.zeros(1),) * (1 + len(lines)),
                        (
                            viser.uplot.Series(label="t [s]"),
                            *(viser.uplot.Series(label=label, stroke=color, width=2) for _, label, color in lines),
                        ),
                        title=title,
                        aspect=2.8,
                        scales={"x": viser.uplot.Scale(time=False)},
                    ),
                )
                for title, lines in PLOTS
            ]
        panel.dock_left()
        panel.set_width(330)

    def show(self, history: dict[str, list]) -> None:
        """Shows ``history`` (``Session.recent``: the series of ``GET /api/history``)."""
        t = np.array(history["t"], float)
        if len(t) < 2:
            return
        for keys, handle in self.plots:
            lines = np.array([[np.nan if v is None else v for v in history[k]] for k in keys], float)
            handle.data = plotted(t, lines)
