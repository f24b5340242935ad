"""Simulation: the paper's Phantom stylus and its line-drawing task, for demonstrations and reproductions.

numpy and scipy only, as the core: no files, no printing, no clock, every random choice from a given
``rng``. It owns:

- ``stylus``: a PD set-point controlled stylus with a saturated force (section 2.1's Phantom Premium:
  ``m x'' = kp (r - x) + kd (r' - x')``), which executes a path as the hardware would;
- ``scenarios``: synthesised demonstrations of the line-drawing task (section 2.1, figs. 2, 4 and 6):
  a brush from a start point into an ink cup, a dip, a line on the paper, and their variants.

Import-free on purpose: ``ripcli --help`` stays free of numpy. Import a module
(``from ripcli.simulate import scenarios``).
"""

__all__ = ["scenarios", "stylus"]
