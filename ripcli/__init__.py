"""ripcli: a statistical imitation system (Claassens, relational interest points + Gaussian mixtures).

The core modules (``rips``, ``segmentation``, ``gmm``, ``reproduction``, ``recognition``, ``stylus``,
``scenarios``) use numpy and scipy only; the boundary modules (``mcap_io``, ``csv_io``, ``scene``,
``model_file``, ``fsio``) read and write files; ``ripcli.cli`` is the click shell.
"""

__version__ = "0.1.0"
