"""``fliptail up``'s lines: the live line, the notes it carries, the one-line failures, and the stall watch."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

from fliptail_control.app import output
from fliptail_control.app.up_plan import UpOptions


class StallWatch:
    """Whether the simulation still advances: sim time unchanged for ``stall_after`` wall seconds, outside a hold of
    ``up``'s own, is a stall (the simulator's own holds expire after its ``hold_timeout``)."""

    def __init__(self, stall_after: float, start_after: float = 120.0) -> None:
        self.stall_after = stall_after
        self.start_after = start_after  # t = 0 until every reader is matched: start-up takes longer
        self.last_t = 0.0
        self.since = time.monotonic()

    def stalled(self, t: float, held: bool) -> float | None:
        """Seconds of wall time the sim time has not advanced (outside holds), once that passes ``stall_after``; else None."""
        now = time.monotonic()
        if t != self.last_t:
            self.last_t, self.since = t, now
            return None
        waited = now - self.since
        allowed = self.start_after if t == 0.0 else self.stall_after
        return waited if waited > allowed and not held else None


class UpOutput:
    """Human lines go to stdout, or to stderr when stdout carries the one JSON document."""

    def __init__(self, options: UpOptions) -> None:
        self.stream = sys.stderr if options.json else sys.stdout
        self.live = not options.quiet
        self.tty = self.stream.isatty() and self.live
        self._last = 0.0
        self._mid_line = False  # a live line is on screen without its newline

    def say(self, line: str) -> None:
        """A line of its own (after the live line, if one is on screen)."""
        self.end_live()
        print(line, file=self.stream, flush=True)

    def live_line(self, make: Callable[[], str | None]) -> None:
        """The live line from ``make()``: redrawn twice a second on a terminal, a line every 5 s elsewhere."""
        now = time.monotonic()
        if not self.live or now - self._last < (0.5 if self.tty else 5.0):
            return
        line = make()
        if line is None:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + line)
            self.stream.flush()
            self._mid_line = True
        else:
            print(line, file=self.stream, flush=True)

    def end_live(self) -> None:
        """End the live line on screen with its newline."""
        if self._mid_line:
            self.stream.write("\n")
            self._mid_line = False


def live_text(started: bool, t: float, v: float, average: float, target: float | None, note: str = "") -> str | None:
    """The live line; none before the simulator's first status, and no NaN for what is not known yet; ``note`` last."""
    if not started:
        return None
    avg = f"{average:.4f} m/s" if math.isfinite(average) else "not yet (under 10 periods)"
    tgt = f"{target:.4f} m/s" if target is not None and math.isfinite(target) else "not known yet"
    speed = f"{v:+.4f} m/s" if math.isfinite(v) else "no state yet"
    return f"t = {t:7.2f} s   v = {speed}   average over 10 periods {avg}   target {tgt}" + (f"   {note}" if note else "")


#: Wall seconds a hold must last before the live line calls it foreign: up's own end within a fraction of a second, and
#: the status that shows one may come after up has moved the hold on.
FOREIGN_HOLD_AFTER = 2.0


def foreign_hold(values: Mapping[str, Any], sent: Mapping[str, float] | None) -> str:
    """The note for a hold ``up`` did not ask for (the simulator's ``hold_at`` is not the one up sent), or ""."""
    if (not values.get("held") or float(values.get("held_for", 0.0)) < FOREIGN_HOLD_AFTER
            or float(values.get("hold_at", 0.0)) == float((sent or {}).get("hold_at", 0.0))):
        return ""
    return (f"HELD at t = {float(values.get('sim_time', math.nan)):.2f} s by a hold_at up did not set "
            f"({float(values.get('held_for', 0.0)):.0f} s; released after hold_timeout)")



def fail(text: str, code: int) -> int:
    """A run that ends badly: one line on stderr, and the --json document says the same."""
    print(text, file=sys.stderr, flush=True)
    output.error(text, code)
    return code
