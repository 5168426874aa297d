"""pipeline: plan the forces of robotic insertions from CAD.

The package is a set of stages, one module each; import what you need, e.g.::

    from pipeline.projection import project
    from pipeline.polyhedron import Polyhedron

Nothing heavy is imported here.
"""

__version__ = "0.1.0"
