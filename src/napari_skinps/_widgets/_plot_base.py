"""A matplotlib figure in a dock widget that follows napari's dark/light theme.

``PlotDock`` holds a :class:`matplotlib.figure.Figure` drawn by ``FigureCanvasQTAgg`` (matplotlib's object API,
never pyplot, so no global state), the matplotlib navigation toolbar, and restyles the axes from the viewer's
theme colours (canvas, text, foreground) whenever the theme changes. Subclasses draw in :meth:`draw_plot` and
call :meth:`redraw`.
"""

from __future__ import annotations

from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg, NavigationToolbar2QT
from matplotlib.figure import Figure
from qtpy.QtWidgets import QWidget

from ._scroll import scrolled_layout
from ._worker import disconnect_quietly

__all__ = ["PlotDock", "theme_colours"]


def theme_colours(theme_name: str) -> dict[str, str]:
    """``{"background", "text", "foreground"}`` hex colours of a napari theme (``"dark"`` if unknown)."""
    from napari.utils.theme import get_theme

    try:
        theme = get_theme(theme_name)
    except (KeyError, ValueError):  # "system" or a theme that was unregistered
        theme = get_theme("dark")
    return {"background": theme.background.as_hex(), "text": theme.text.as_hex(),
            "foreground": theme.foreground.as_hex()}


class PlotDock(QWidget):
    """Base of the plot docks: figure, canvas, toolbar, theme-aware axes.

    Parameters
    ----------
    napari_viewer : napari.Viewer
    figsize : (float, float)
        Initial figure size in inches (the canvas resizes with the dock).
    """

    def __init__(self, napari_viewer, *, figsize=(4.0, 3.0)):
        super().__init__()
        self.viewer = napari_viewer
        self.figure = Figure(figsize=figsize, layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.canvas.setMinimumHeight(220)
        self.toolbar = NavigationToolbar2QT(self.canvas, self)
        self.axes = self.figure.add_subplot(111)
        self.plot_layout = scrolled_layout(self)
        self.plot_layout.addWidget(self.toolbar)
        self.plot_layout.addWidget(self.canvas, stretch=1)
        napari_viewer.events.theme.connect(self._on_theme)

    # ------------------------------------------------------------------ theme
    @property
    def colours(self) -> dict[str, str]:
        """The current theme's colours (see :func:`theme_colours`)."""
        return theme_colours(self.viewer.theme)

    def apply_theme(self) -> None:
        """Colour figure, axes, ticks, labels, title and legend from the viewer's theme."""
        c = self.colours
        self.figure.set_facecolor(c["background"])
        for ax in self.figure.axes:
            ax.set_facecolor(c["background"])
            for spine in ax.spines.values():
                spine.set_color(c["foreground"])
            ax.tick_params(colors=c["text"], which="both")
            ax.xaxis.label.set_color(c["text"])
            ax.yaxis.label.set_color(c["text"])
            ax.title.set_color(c["text"])
            legend = ax.get_legend()
            if legend is not None:
                legend.get_frame().set_facecolor(c["background"])
                legend.get_frame().set_edgecolor(c["foreground"])
                for text in legend.get_texts():
                    text.set_color(c["text"])

    def _on_theme(self, _event=None) -> None:
        self.apply_theme()
        self.canvas.draw_idle()

    # ------------------------------------------------------------------ drawing
    def draw_plot(self) -> None:  # pragma: no cover - overridden
        """Draw into ``self.axes`` (already cleared)."""

    def redraw(self) -> None:
        """Clear the axes, call :meth:`draw_plot`, restyle and draw the canvas."""
        self.axes.clear()
        self.draw_plot()
        self.apply_theme()
        self.canvas.draw_idle()

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        disconnect_quietly(self.viewer.events.theme, self._on_theme)
        super().closeEvent(event)
