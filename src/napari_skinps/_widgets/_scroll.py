"""Scroll areas that keep the docks' minimum height small, so they fit 1366 × 768 stacked with another dock.

``ScrollArea`` scrolls its content vertically only: its minimum width is the content's (nothing is ever cut off
sideways), its minimum height a fixed :data:`MIN_HEIGHT`, its preferred size the content's, so a dock with room
looks as it did without the scroll area. ``scrolled_layout(dock)`` fills a dock with one and returns the vertical
layout of its content, where the dock adds its widgets.
"""

from __future__ import annotations

from qtpy.QtCore import QEvent, QSize, Qt
from qtpy.QtWidgets import QFrame, QScrollArea, QVBoxLayout, QWidget

__all__ = ["MIN_HEIGHT", "ScrollArea", "scrolled_layout"]

MIN_HEIGHT = 200
"""Minimum height (px) of a dock's scroll area: three docks with napari's title bars fit 1366 × 768."""


class ScrollArea(QScrollArea):
    """A vertically scrolling area around ``content``; see the module docstring.

    Parameters
    ----------
    content : QWidget
    min_height : int
        Minimum height in px.
    content_width : bool
        Keep the content's minimum width (default); False lets the area be narrower than its content, which
        then wraps or is cut off on the right.
    """

    def __init__(self, content: QWidget, *, min_height: int = MIN_HEIGHT, content_width: bool = True):
        super().__init__()
        self._min_height = min_height
        self._content_width = content_width
        self.setFrameShape(QFrame.Shape.NoFrame)
        self.setWidgetResizable(True)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setWidget(content)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt API)
        # QScrollArea does not pass its content's new minimum size on (e.g. a longer results text): do, so the
        # dock widens instead of cutting the content off
        if obj is self.widget() and event.type() == QEvent.Type.LayoutRequest:
            self.updateGeometry()
        return super().eventFilter(obj, event)

    def _chrome_width(self) -> int:
        return self.verticalScrollBar().sizeHint().width() + 2 * self.frameWidth()

    def minimumSizeHint(self) -> QSize:  # noqa: N802 (Qt API)
        width = self.widget().minimumSizeHint().width() + self._chrome_width() if self._content_width else \
            super().minimumSizeHint().width()
        return QSize(width, self._min_height)

    def sizeHint(self) -> QSize:  # noqa: N802 (Qt API)
        # QScrollArea caps its hint at 24 text lines; the content's own hint keeps the dock's former layout
        hint = self.widget().sizeHint()
        return QSize(hint.width() + self._chrome_width(), max(hint.height() + 2 * self.frameWidth(),
                                                              self._min_height))


def scrolled_layout(dock: QWidget, *, min_height: int = MIN_HEIGHT) -> QVBoxLayout:
    """Fill ``dock`` with a :class:`ScrollArea` (kept as ``dock.scroll``); return its content's vertical layout."""
    content = QWidget()
    layout = QVBoxLayout(content)
    dock.scroll = ScrollArea(content, min_height=min_height)
    outer = QVBoxLayout(dock)
    outer.setContentsMargins(0, 0, 0, 0)
    outer.addWidget(dock.scroll)
    return layout
