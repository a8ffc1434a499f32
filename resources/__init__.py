"""Files catenary reads at run time, installed as the package ``catenary_resources``.

Read them through :func:`pipeline.locations.resource`, never by a path
relative to a module: an installed copy has no ``resources/`` folder.
"""
