"""The boundary: files in, files out, foreign errors turned into ripcli errors that name the file.

Modules, one format or rule each: ``files`` (atomic outputs, bounded reads, stdin), ``strict_json``
(the one strict JSON reader), ``compression`` (the one bounded zstd/lz4 decompressor), ``csv_trace``
(CSV stylus traces), ``scene`` (scene and fiducial files), ``model_file`` (behaviour models as JSON),
``path_file`` (reproduced paths: CSV, JSON, MCAP), ``manifest`` (log lists and manifests), ``ros2``
(ROS 2 bags and CDR through rosbags), ``protobuf`` (Foxglove protobuf messages), ``figures`` (the
paper's figures, matplotlib imported lazily), and the subpackage ``mcap`` (demonstration logs). Import
the module you need (``from ripcli.io import mcap as mcap_io``); this package imports none of them, so
that importing one format does not load the others' dependencies.
"""

__all__: list[str] = []
