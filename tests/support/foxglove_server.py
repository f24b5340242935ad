"""A Foxglove SDK WebSocket server in another process, publishing a log's poses at the log's rate.

    python -m tests.support.foxglove_server LOG.mcap --encoding json|cdr|protobuf [--speed X] [--clients N]
        [--restart-after N --down S] [--no-tf] [--topic T] [--port P]

Prints its port on the first line of stdout, waits until ``--clients`` clients subscribed to the pose
topic, then publishes each sample (foxglove.PoseInFrame as JSON, or as protobuf by the SDK's own typed
channels, foxglove.channels.PoseInFrameChannel, or geometry_msgs/msg/PoseStamped as CDR through rosbags)
at its log time / ``speed``, and the fiducials once on /tf_static (FrameTransforms JSON or protobuf, or
tf2_msgs/msg/TFMessage CDR) before the first pose. ``--restart-after N`` stops the server
after N samples, waits S seconds, starts it again on the same port, waits for the clients to subscribe
again and goes on from sample N (a bridge restarted mid-stream). Exits when every sample is sent.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import foxglove
import numpy as np

from ripcli.io.mcap import read_demonstration
from ripcli.io.mcap.schemas import FRAME_TRANSFORMS, POSE_IN_FRAME, SCHEMAS
from ripcli.io.mcap.writer import frame_transforms_payload, pose_payloads, sample_times_ns

EPOCH_NS = 1_700_000_000 * 10**9


class Subscribers(foxglove.ServerListener):
    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.count = 0
        self.lock = threading.Condition()

    def on_subscribe(self, client, channel) -> None:  # noqa: ANN001
        if channel.topic != self.topic:  # count the pose subscriptions only
            return
        with self.lock:
            self.count += 1
            self.lock.notify_all()

    def wait(self, n: int, timeout: float = 30.0) -> None:
        with self.lock:
            self.lock.wait_for(lambda: self.count >= n, timeout)


def cdr_payloads(typestore, ns: np.ndarray, positions: np.ndarray) -> list[bytes]:  # noqa: ANN001
    types = typestore.types
    out = []
    for t, p in zip(ns.tolist(), positions, strict=True):
        header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                                         nanosec=t % 10**9),
                                              frame_id="world")
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        message = types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
        out.append(bytes(typestore.serialize_cdr(message, "geometry_msgs/msg/PoseStamped")))
    return out


def cdr_tf(typestore, t: int, fiducials: dict) -> bytes:  # noqa: ANN001
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    transforms = [types["geometry_msgs/msg/TransformStamped"](
        header=types["std_msgs/msg/Header"](stamp=stamp, frame_id="world"), child_frame_id=f"object/{name}",
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        for name, p in fiducials.items()]
    return bytes(typestore.serialize_cdr(types["tf2_msgs/msg/TFMessage"](transforms=transforms),
                                         "tf2_msgs/msg/TFMessage"))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("log")
    parser.add_argument("--encoding", choices=("json", "cdr", "protobuf"), default="json")
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--clients", type=int, default=1)
    parser.add_argument("--restart-after", type=int, default=None)
    parser.add_argument("--down", type=float, default=1.0)
    parser.add_argument("--no-tf", action="store_true")
    parser.add_argument("--topic", default="/robot/pose")
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args(argv)
    demo = read_demonstration(args.log)
    ns = sample_times_ns(demo) - int(demo.start_ns) + EPOCH_NS  # a wall clock's times, as a robot's
    positions = np.column_stack([demo.positions, np.zeros(len(ns))]) if demo.n_dims == 2 else demo.positions
    fiducials = {name: track.positions[0] for name, track in demo.fiducials.items()}
    if args.encoding == "json":
        payloads = pose_payloads(ns, positions)
        tf = frame_transforms_payload(int(ns[0]), fiducials)
        pose_schema = foxglove.Schema(name=POSE_IN_FRAME, encoding="jsonschema",
                                      data=json.dumps(SCHEMAS[POSE_IN_FRAME]).encode())
        tf_schema = foxglove.Schema(name=FRAME_TRANSFORMS, encoding="jsonschema",
                                    data=json.dumps(SCHEMAS[FRAME_TRANSFORMS]).encode())
    elif args.encoding == "protobuf":  # the SDK encodes: its typed channels and message classes
        from foxglove import messages

        upright = messages.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        payloads = [messages.PoseInFrame(
            timestamp=messages.Timestamp(sec=t // 10**9, nsec=t % 10**9), frame_id="world",
            pose=messages.Pose(position=messages.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                               orientation=upright))
                    for t, p in zip(ns.tolist(), positions, strict=True)]
        t0 = int(ns[0])
        tf = messages.FrameTransforms(transforms=[messages.FrameTransform(
            timestamp=messages.Timestamp(sec=t0 // 10**9, nsec=t0 % 10**9), parent_frame_id="world",
            child_frame_id=f"object/{name}", translation=messages.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=messages.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)) for name, p in fiducials.items()])
    else:
        from rosbags.typesys import Stores, get_typestore

        typestore = get_typestore(Stores.ROS2_HUMBLE)
        payloads = cdr_payloads(typestore, ns, positions)
        tf = cdr_tf(typestore, int(ns[0]), fiducials)
        pose_schema = foxglove.Schema(name="geometry_msgs/msg/PoseStamped", encoding="ros2msg", data=b"")
        tf_schema = foxglove.Schema(name="tf2_msgs/msg/TFMessage", encoding="ros2msg", data=b"")
    listener = Subscribers(args.topic)
    server = foxglove.start_server(port=args.port, server_listener=listener)
    port = server.port
    print(port, flush=True)
    if args.encoding == "protobuf":
        from foxglove.channels import FrameTransformsChannel, PoseInFrameChannel

        pose_channel = PoseInFrameChannel(args.topic)
        tf_channel = None if args.no_tf else FrameTransformsChannel("/tf_static")
    else:
        pose_channel = foxglove.Channel(args.topic, schema=pose_schema, message_encoding=args.encoding)
        tf_channel = None if args.no_tf else foxglove.Channel("/tf_static", schema=tf_schema,
                                                              message_encoding=args.encoding)
    listener.wait(args.clients)
    time.sleep(0.3)  # the /tf_static subscriptions follow the pose one
    if tf_channel is not None:
        tf_channel.log(tf, log_time=int(ns[0]))
    start_wall = time.monotonic()
    for i, (t, payload) in enumerate(zip(ns.tolist(), payloads, strict=True)):
        if i == args.restart_after:
            server.stop()
            time.sleep(args.down)
            seen = listener.count
            server = foxglove.start_server(port=port, server_listener=listener)
            listener.wait(seen + args.clients)
            time.sleep(0.3)
            if tf_channel is not None:
                tf_channel.log(tf, log_time=int(ns[0]))
            start_wall = time.monotonic() - (t - ns[0]) / 1e9 / args.speed
        delay = start_wall + (t - ns[0]) / 1e9 / args.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pose_channel.log(payload, log_time=t)
    time.sleep(0.5)
    server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
