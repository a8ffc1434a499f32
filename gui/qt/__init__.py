"""The desktop app (PySide6 + pyqtgraph): a thin layer over ``pipeline`` and ``annotations`` that
draws their result objects (:mod:`gui.qt.app` is the main window)."""
