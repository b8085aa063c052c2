"""Start a node module so that Ctrl-C or SIGTERM at any moment ends it quietly (``python -m fliptail_sim.ros.start
MODULE ARGS...``), as ``fliptail up`` starts its nodes.

Starting Python and importing a node (rclpy, numpy, scipy) takes about a second; a signal in that second would
otherwise end the child with a KeyboardInterrupt traceback from deep inside an import, or from the interpreter's
own start-up. ``fliptail up`` starts its children with SIGINT and SIGTERM blocked (pending until unblocked);
here they are unblocked once a handler that only notes them is in place, and noted while the module loads.
Once it has loaded, a noted signal ends the process with 130 (SIGINT) or 143 (SIGTERM) and no output; otherwise
the node's ``main`` runs with Python's usual handlers, under which ``run_node`` shuts down cleanly.
"""

from __future__ import annotations

import importlib
import signal
import sys
from types import FrameType


def main(argv: list[str] | None = None) -> int:
    """Start the node module named first with the rest as its arguments; a stop before it runs ends quietly."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        print("usage: python -m fliptail_sim.ros.start MODULE [ARGS...]", file=sys.stderr)
        return 2
    noted: list[int] = []

    def note(signum: int, _frame: FrameType | None) -> None:
        noted.append(signum)

    stops = (signal.SIGINT, signal.SIGTERM)
    for s in stops:
        signal.signal(s, note)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)  # fliptail up starts its children with them blocked: now noted
    try:
        module = importlib.import_module(args[0])
    finally:  # Python's usual handlers, whatever the parent left (an inherited "ignore" would make Ctrl-C do nothing)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if noted:
        return 128 + noted[0]
    sys.argv = [args[0], *args[1:]]
    return int(module.main() or 0)


if __name__ == "__main__":
    raise SystemExit(main())
