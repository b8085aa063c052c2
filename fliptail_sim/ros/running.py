"""Running a node: the ros2/examples ``main``."""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from fliptail_sim.validation import FliptailError

#: Fast DDS's timing for every fliptail process (a participant's announcements, a writer's heartbeat; see the file).
#: Other RMWs ignore it.
FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fastdds_profile.xml")


def use_fastdds_profile() -> None:
    """Before ``rclpy.init``: Fast DDS reads :data:`FASTDDS_PROFILE`, unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` names a
    profile already (the user's stays in force)."""
    if os.path.exists(FASTDDS_PROFILE):
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None, spin: Callable[[Any], None] | None = None,
             drain_on_stop: bool = False) -> int:
    """The ros2/examples main(): init, spin, clean shutdown on Ctrl-C / SIGTERM / external shutdown.

    A refused configuration (a :class:`~fliptail_sim.validation.FliptailError` while the node is built)
    is one line on stderr and exit status 2; any other exception keeps its traceback.

    ``drain_on_stop`` (the recorder): Ctrl-C and SIGTERM only note the request
    (:func:`~fliptail_sim.ros.spinning.note_stop`, rclpy's own handlers not installed, so the context stays up) and
    ``spin`` returns when the node has finished what had arrived; the node is then destroyed as after any spin.
    """
    from fliptail_sim.ros.spinning import interrupted, note_stop, shutdown

    use_fastdds_profile()
    # `kill -USR1 <pid>` writes every thread's stack to the node's stderr (faulthandler needs no GIL: it works on a
    # node blocked inside the ROS client library too) and the node goes on
    faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    if drain_on_stop:
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(args=None if args is None else list(args), signal_handler_options=SignalHandlerOptions.NO)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, note_stop)
    else:
        rclpy.init(args=None if args is None else list(args))
    context = rclpy.get_default_context()
    node = None
    code = 0
    try:
        node = factory()
        # what the node built lives for the run: out of the collector's sight, a full collection no longer walks it
        # (measured here: 47-61 ms pauses of the controller and the designer in a 20 s run, none after)
        gc.collect()
        gc.freeze()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except FliptailError as exc:  # refused configuration: say what and exit non-zero
        print(f"fliptail: {exc}", file=sys.stderr)
        code = 2
    except Exception as exc:
        if not interrupted(exc, context):
            raise
        # a signal shut the context down while a callback was publishing: that is a shutdown, not a failure
    finally:
        if node is not None:
            node.destroy_node()
        shutdown(context)
    return code
