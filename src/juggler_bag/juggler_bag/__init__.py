"""rosbag2-compatible MCAP bags: write, read, record, play, describe, plot.

In the manner of the ``mcap`` package: few public names, context managers, explicit
lifecycle (``open``/``close``), times as integer nanoseconds, errors as
:class:`juggler_core.errors.BagError`. The pure parts are re-exported here; the ROS parts
import rclpy only when used:

- :class:`~.writer.BagWriter` (rosbag2 layout, splitting, SIGKILL-durable chunks),
  :class:`~.reader.BagReader` (summary-indexed, or a scan of a truncated file),
  :class:`~.qos.OfferedQos`, :class:`~.select.TopicSelection`,
  :class:`~.schemas.SchemaLibrary` (definitions, type hashes, exact CDR encoder),
  :func:`~.info.bag_info`;
- :mod:`.recorder` (``Recorder``, ``record``), :mod:`.player` (``Player``, ``play``),
  :mod:`.plot` (``plot_bag``), :mod:`.recorder_node` (``main``), :mod:`.loadgen` (test traffic).

See ``docs/bags.md``.
"""

from .info import bag_info
from .qos import OfferedQos
from .reader import BagMessage, BagReader, TopicInfo
from .schemas import SchemaLibrary
from .select import TopicSelection
from .writer import BagWriter

__all__ = ["BagMessage", "BagReader", "BagWriter", "OfferedQos", "SchemaLibrary", "TopicInfo",
           "TopicSelection", "bag_info"]
