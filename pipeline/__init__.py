"""Catenary's detection method, headless.

One module per stage of the dissertation's method (section 3.2): each stage
is a function ``image(s), params -> frozen result dataclass``. Nothing here
imports Qt, pyqtgraph, ``gui`` or ``annotations``.

Conventions used throughout: images are row-major numpy arrays ``(H, W)`` or
``(H, W, 3)``; colour images are RGB ``uint8``; point arrays are ``(N, 2)`` in
``(x, y)`` = (column, row) order.
"""
