"""Topic selection shared by the recorder and the player (pure Python).

rosbag2's rules: explicit topic names and the include regex add up; the exclude regex wins over
both; ``--all`` takes every topic except hidden ones (a name component starting with ``_``, such
as ``/x/_service_event``). Regular expressions are searched anywhere in the name (``re.search``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field

from juggler_core.errors import BagError


def compile_pattern(pattern: str | None, what: str) -> re.Pattern[str] | None:
    """``re.compile(pattern)`` (None for no pattern); BagError naming ``what`` when invalid."""
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error as error:
        raise BagError(f"{what} '{pattern}' is not a valid regular expression: {error}") from None


def check_topic_name(name: str, what: str, *, relative: bool = False) -> str:
    """``name`` if it is a valid ROS topic name (fully qualified unless ``relative``); else
    BagError naming ``what`` and the reason (rclpy's validation rules)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_topic_name import validate_topic_name

    try:
        (validate_topic_name if relative else validate_full_topic_name)(name)
    except InvalidTopicNameException as error:
        reason = str(error).splitlines()[0].split(": ", 1)[-1]
        raise BagError(f"{what} '{name}' is not a valid topic name: {reason}") from None
    return name


def is_hidden(topic: str) -> bool:
    """True when a component of the topic name starts with ``_`` (ROS hidden topic)."""
    return any(part.startswith("_") for part in topic.split("/") if part)


@dataclass(frozen=True)
class TopicSelection:
    """Which topics to take.

    Attributes:
        topics: explicit topic names (taken even when hidden).
        all_topics: take every non-hidden topic.
        regex: take topics whose name matches this expression.
        exclude: never take topics whose name matches this expression.
    """

    topics: tuple[str, ...] = ()
    all_topics: bool = False
    regex: str | None = None
    exclude: str | None = None
    _include: re.Pattern[str] | None = field(default=None, init=False, repr=False,
                                             compare=False)
    _exclude: re.Pattern[str] | None = field(default=None, init=False, repr=False,
                                             compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "topics", tuple(self.topics))
        object.__setattr__(self, "_include", compile_pattern(self.regex, "--regex"))
        object.__setattr__(self, "_exclude", compile_pattern(self.exclude, "--exclude"))
        for name in self.topics:
            if not name.startswith("/"):
                raise BagError(f"topic '{name}' must be a fully qualified name (start with /)")
            check_topic_name(name, "topic")

    @property
    def empty(self) -> bool:
        """True when nothing would ever be selected (no topics, no --all, no --regex)."""
        return not (self.topics or self.all_topics or self.regex)

    def matches(self, topic: str) -> bool:
        """Whether ``topic`` is selected."""
        if self._exclude is not None and self._exclude.search(topic):
            return False
        if topic in self.topics:
            return True
        if self._include is not None and self._include.search(topic):
            return True
        return self.all_topics and not is_hidden(topic)

    def filter(self, names: Iterable[str]) -> list[str]:
        """The selected names, in the given order."""
        return [name for name in names if self.matches(name)]
