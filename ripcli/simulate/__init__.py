"""Simulation: the paper's stylus and demonstrator, so that every log carries real dynamics.

Core subpackage (numpy; the stylus's fast path uses scipy.signal). Two modules, imported by name (this
file imports neither, so that ``ripcli.simulate.stylus`` does not load the scenarios):

* ``stylus`` -- the PD-controlled Phantom Premium of section 2.1 (``StylusParameters``, ``simulate``,
  ``StylusRun``, ``tracking_error``): it executes reproductions and records the synthetic logs;
* ``scenarios`` -- synthesised demonstrations of the line-drawing task (section 2.1, figs. 2, 4 and 6):
  scenes, plans, ``synthesise``, and the checks of a drawn line.
"""

__all__ = ["scenarios", "stylus"]
