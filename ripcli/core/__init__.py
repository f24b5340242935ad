"""The core: the values and the geometry that every stage of the pipeline shares.

numpy and scipy only (and the standard library): the core never touches a path, never prints and
never reads the clock. Times are float seconds here; integer nanoseconds live at the MCAP boundary.
It owns:

- ``arrays``: the float64/int64 aliases and read-only copies (``frozen_array``);
- ``units``: nanoseconds per second, the int64-ns range check, the sample count of a duration at a rate;
- ``demonstration``: the Demonstration value (a pose track and its fiducials) and its speeds;
- ``frames``: rotations onto the x-axis with a referred roll, and object frames (section 2.1.3, eq. 1);
- ``normalisation``: the normalisation map of section 2.1.3 (FULL, TRANSLATE), the degenerate-piece
  rule (MIN_SEGMENT_LENGTH) and the Subtrajectory and Segment values;
- ``rips``: the RIP templates as geometry (eq. 1-3: placing a RIP in a scene, section 2.2.1) and the
  speed rule at a RIP; the search for RIPs is ripcli.characterise's;
- ``obstacles``: a scene's obstacles as signed-distance shapes (reproduction's collision term);
- ``rotations``: quaternion products, log/exp maps at a base rotation, the mean rotation and its spread
  in degrees (the tool's orientation; no Euler angles).

Import-free on purpose: ``ripcli --help`` imports this package without numpy. Import a module
(``from ripcli.core.demonstration import Demonstration``).
"""

__all__ = ["arrays", "demonstration", "frames", "normalisation", "obstacles", "rips", "rotations", "units"]
