"""Catenary's front ends over the headless layers: ``gui.cli`` the command line (no Qt) and
``gui.qt`` the desktop app (PySide6 + pyqtgraph).

Importing this package imports no Qt; only ``catenary gui`` loads PySide6.
"""
