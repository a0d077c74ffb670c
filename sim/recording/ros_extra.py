"""The optional ``ros`` extra (``rosbags``), loaded only by the commands that use it, so
that everything else runs without it; missing, it is one line naming what asked for it."""

from __future__ import annotations

from swarm_agent.errors import ConfigError

EXTRA_HINT = "needs the ros extra: pip install 'swarm-search[ros]'"


def ros_namespace(value: str, *, needed_by: str) -> str:
    """``value`` checked as a ROS 2 namespace (``--ros-namespace``), once the extra is
    known to be there; ``needed_by`` is the option or program the error names without it."""
    try:
        from sim.recording import ros2  # noqa: PLC0415 (the optional ros extra)
    except ImportError as error:
        if error.name is None or not error.name.startswith("rosbags"):
            raise
        raise ConfigError(needed_by, EXTRA_HINT) from None
    try:
        return ros2.check_ros_namespace(value)
    except ValueError as error:
        raise ConfigError("--ros-namespace", str(error)) from None
