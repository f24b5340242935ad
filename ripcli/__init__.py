"""ripcli: Claassens' statistical imitation system (relational interest points + Gaussian mixtures).

The front door. ``import ripcli`` loads nothing but this file: the public names below are imported
from their subpackage on first use (PEP 562), so ``import ripcli`` and ``ripcli --help`` load no
numpy. docs/library.md shows them at work.

- ``read_demonstration`` / ``write_demonstration``: a demonstration log (MCAP, docs/log-format.md)
- ``Demonstration``: the value a log holds (times, stylus positions, fiducial tracks)
- ``synthesise``: a simulated line-drawing demonstration (section 2.1's task)
- ``CharacteriseConfig``, and ``ripcli.characterise.characterise``: demonstrations -> a behaviour
  model (section 2.1)
- ``BehaviourModel``; ``load_model`` / ``save_model``: the model and its file (docs/model.schema.json)
- ``ripcli.reproduce.reproduce``: the most likely path through a new scene (section 2.2)
- ``score_demonstration`` / ``recognise_log``: how well models explain a log (recognition)

``ripcli.characterise`` and ``ripcli.reproduce`` are subpackages (Python binds a subpackage to its
parent's attribute), so their entry functions are called through them.

The layers, lowest first; a module imports its own layer and lower ones only, and ``ripcli.errors``
from anywhere (tests/system/test_layers.py reads every import and checks this):

======================  =============================================================  ===============
layer                   owns                                                           may import
======================  =============================================================  ===============
``ripcli.core``         arrays, units, demonstrations, frames, normalisation, RIP      numpy, scipy
                        geometry, obstacles
``ripcli.gmm``          Gaussian mixtures and split/merge EM (section 2.1.4), GMR      numpy, scipy
``ripcli.model``        the behaviour model's values (RIPs, segments, calibration)     numpy, scipy
``ripcli.simulate``     the simulated PD stylus and the line-drawing scenarios         numpy, scipy
``ripcli.reproduce``    reproduction in a new scene (section 2.2)                      numpy, scipy
``ripcli.recognise``    recognition: scoring logs against models                       numpy, scipy
``ripcli.characterise`` characterisation: RIP search, culling, segmentation, fitting   numpy, scipy
                        (section 2.1)
``ripcli.io``           files: logs (MCAP, ROS 2 bags, CSV), scenes, models, paths,    + mcap, rosbags,
                        atomic outputs, figures                                        protobuf, ...,
                                                                                       matplotlib
``ripcli.api``          the functions over files: record, characterise, reproduce,    + distributed
                        recognise; fleets of logs (local pools or Dask)                (fleet)
``ripcli.cli``          the click shell (``ripcli``), thin over the api                + click, rich
======================  =============================================================  ===============
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> the module it is imported from on first use (its subpackage where it exports it)
_HOMES = {
    "Demonstration": "ripcli.core.demonstration",
    "read_demonstration": "ripcli.io.mcap",
    "write_demonstration": "ripcli.io.mcap",
    "synthesise": "ripcli.simulate.scenarios",
    "CharacteriseConfig": "ripcli.characterise",
    "BehaviourModel": "ripcli.model",
    "load_model": "ripcli.io.model_file",
    "save_model": "ripcli.io.model_file",
    "score_demonstration": "ripcli.recognise",
    "recognise_log": "ripcli.recognise",
}

__all__ = ["__version__", *_HOMES]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'ripcli' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # the next look-up is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})
