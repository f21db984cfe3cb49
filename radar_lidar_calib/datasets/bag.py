"""ROS bags through rosbags: writing ROS 2 bags (mcap or sqlite3) and listing what a bag holds."""
from __future__ import annotations

from pathlib import Path

from ..messages import rosbags_typestore

STORAGES = ("mcap", "sqlite3")


class BagWriter:
    """A ROS 2 bag (rosbag2 version 9) written message by message; connections are added on first use.

    ``with BagWriter(path, "mcap") as bag: bag.write(topic, "sensor_msgs/msg/Imu", t_ns, msg)``;
    messages are rosbags messages (``message_types("rosbags")``), stored as CDR.
    """

    def __init__(self, path: str | Path, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise ValueError(f"bag storage {storage!r} is not one of {STORAGES}")
        self.path = Path(path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._connections = {}
        self._typestore = rosbags_typestore()
        self.counts: dict[str, int] = {}

    def __enter__(self) -> "BagWriter":
        self._writer.open()
        return self

    def __exit__(self, *exc):
        self._writer.close()

    def write(self, topic: str, msgtype: str, timestamp_ns: int, msg) -> None:
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
        self._writer.write(conn, int(timestamp_ns), self._typestore.serialize_cdr(msg, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """{topic: (message type, count)} of a ROS 1 or ROS 2 bag."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)], default_typestore=rosbags_typestore()) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
