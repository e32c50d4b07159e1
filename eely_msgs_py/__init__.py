"""The Eely interface contract (SPEC 9): topics, types, frames, QoS and conversions.

Pure Python: the codecs serialize to and from CDR bytes without a ROS runtime, so the
in-process runner and the analysis need no ROS install; the ROS 2 nodes publish the same
bytes.
"""

from eely_msgs_py import topics
from eely_msgs_py.cdr import CdrTemplate, stamp_to_time
from eely_msgs_py.errors import BagError, MessageError
from eely_msgs_py.messages import RunMessages

__all__ = ["BagError", "CdrTemplate", "MessageError", "RunMessages", "stamp_to_time", "topics"]
