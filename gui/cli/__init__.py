"""The command line: ``catenary COMMAND`` (:mod:`gui.cli.main`), one module per command in
:mod:`gui.cli.commands`. Headless: nothing here imports Qt at import time."""
