"""The api layer: the library's functions that take file paths, over the core's functions on values.

Above ``ripcli.io`` (which reads and writes each kind of file) and below the shell (``ripcli.cli``,
which only parses options and prints). Its modules:

- ``record``: make canonical demonstration logs -- replay a trace or a foreign log, or synthesise;
- ``characterise``: logs -> a behaviour model file (paper section 2.1);
- ``reproduce``: a model file and a scene file -> a path file (section 2.2);
- ``recognise``: logs scored against model files (recognition);
- ``plot``: the paper's figures from log, model and scene files;
- ``fleet``: many logs or behaviours at once, on a local process pool or a Dask cluster
  (``distributed``, imported lazily, only here).

Functions that take values rather than paths are the lower layers' (``ripcli.characterise``,
``ripcli.reproduce``, ``ripcli.recognise``); ``ripcli`` itself names the common ones (docs/library.md).
"""

__all__ = ["characterise", "diff", "fleet", "plot", "recognise", "record", "reproduce", "update"]
