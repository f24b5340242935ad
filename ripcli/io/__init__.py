"""The boundary: files in and out, where foreign errors become ripcli errors that name the file.

Below it the library works on values; here paths are read and written (every output atomically).
It owns:

- ``files``: atomic outputs, output-path checks (never over an input), bounded reads and stdin, read errors
  that name the file;
- ``strict_json``: the one strict JSON reader (duplicate keys, NaN refused; a BOM accepted);
- ``compression``: the one bounded zstd/lz4 decompressor;
- ``results``: recognition results as JSON;
- ``mcap``: demonstration logs in MCAP (the canonical format, docs/log-format.md) and the foreign pose
  logs it replays (ROS 2 bags, Foxglove protobuf), decoded by ``ros2`` and ``protobuf``;
- ``csv_trace``: a stylus trace in CSV (t, x, y[, z]);
- ``scene``: fiducial and scene files (fiducials, obstacles);
- ``model_file``: the versioned JSON model file (docs/model-format.md);
- ``path_file``: reproduced paths as CSV, the JSON spline or a canonical MCAP log;
- ``manifest``: log lists and manifests of behaviours, the inputs of commands over many logs;
- ``figures``: the paper's figures for the user's data (matplotlib, imported only when drawing).

Optional packages (mcap, rosbags, the protobuf support, matplotlib) are imported lazily where used.
Import-free on purpose: ``ripcli --help`` stays free of numpy. Import a module
(``from ripcli.io.model_file import load_model``).
"""

__all__ = ["compression", "csv_trace", "figures", "files", "manifest", "mcap", "model_file", "path_file", "protobuf",
           "results", "ros2", "scene", "strict_json"]
