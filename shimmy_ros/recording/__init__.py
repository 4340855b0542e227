"""Recording without ROS: rosbag2-compatible MCAP bags (stdlib, numpy, yaml, mcap, mcap_ros2 only).

- :mod:`.msgdefs`: find ``.msg`` definitions, build rosbag2 ``ros2msg`` schemas, parse them;
- :mod:`.writer`: :class:`~.writer.BagWriter`, a bag directory of split ``.mcap`` files plus
  ``metadata.yaml`` from serialized CDR messages;
- :mod:`.reader`: :class:`~.reader.Recording`, a file or bag directory as per-topic numpy arrays;
- :mod:`.recover`: repair files whose writer was killed (``python -m shimmy_ros.recording.recover``);
- :mod:`.errors`: :class:`~.errors.RecordingError` and its subclasses.

The rclpy node that feeds :class:`~.writer.BagWriter` is :mod:`shimmy_ros.nodes.recorder`.
"""
