"""Catenary's front ends: the command line (``gui.cli``, no Qt) and the desktop app (``gui.app``).

Importing this package imports no Qt; only ``catenary gui`` loads PySide6.
"""
