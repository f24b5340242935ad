"""Simulation: the paper's stylus and demonstrator, so that every log carries real dynamics.

Core subpackage (numpy; the stylus's fast path uses scipy.signal). Three modules, imported by name (this
file imports none of them, so that ``ripcli.simulate.stylus`` does not load the scenarios):

* ``stylus`` -- the PD-controlled Phantom Premium of section 2.1 (``StylusParameters``, ``simulate``,
  ``StylusRun``, ``tracking_error``): it executes reproductions and records the synthetic logs;
* ``scenarios`` -- synthesised demonstrations of the line-drawing task (section 2.1, figs. 2, 4 and 6):
  scenes, plans, ``synthesise``, and the checks of a drawn line;
* ``detour`` -- demonstrations that go round an object the scene does not declare, on 2-4 routes
  (issue 27; registered in ``scenarios.SCENARIOS``, synthesised through ``scenarios.synthesise``).
"""

__all__ = ["detour", "scenarios", "stylus"]
