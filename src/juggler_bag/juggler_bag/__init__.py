"""rosbag2-compatible MCAP bags: write, read, record, play, describe. No juggler knowledge.

In the manner of the ``mcap`` package: few public names, context managers, explicit
lifecycle (``open``/``close``), times as integer nanoseconds, errors as
:class:`juggler_core.errors.BagError` (the project's one exception hierarchy, so every CLI turns
them into one line and exit 2). The pure parts are re-exported here; the ROS parts import rclpy
only when used:

- :class:`~.writer.BagWriter` (rosbag2 layout, splitting, SIGKILL-durable chunks),
  :class:`~.reader.BagReader` (summary-indexed, or a scan; reads past truncation and damaged
  chunks), :class:`~.qos.OfferedQos`, :class:`~.select.TopicSelection`,
  :class:`~.schemas.SchemaLibrary` (definitions, type hashes, exact CDR encoder),
  :func:`~.info.bag_info`;
- :mod:`.recorder` (``Recorder``, ``record``), :mod:`.player` (``Player``, ``play``),
  :mod:`.recorder_node` (``main``), :mod:`.environment` (what the ROS 2 wheels need).

See ``docs/bags.md``.
"""

from juggler_core.errors import BagError

from .info import bag_info
from .qos import OfferedQos
from .reader import BagMessage, BagReader, TopicInfo
from .schemas import SchemaLibrary
from .select import TopicSelection
from .writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "OfferedQos", "SchemaLibrary",
           "TopicInfo", "TopicSelection", "bag_info"]
