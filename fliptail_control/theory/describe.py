"""One wording of a design in force and of the speed loop's state, for every log line, message and report."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["design_text", "loop_text", "world_text"]


def design_text(summary: Mapping[str, Any], target: float) -> str:
    """The design in force in one line: the target, v_cmd (its design speed), period, α, κ_eff, the per-motor k_c,i
    when there are any, and the strategy."""
    s = summary
    per_motor = [float(k) for k in s.get("k_c_motor") or ()]
    motors = f", k_c,i {' '.join(f'{k:.3g}' for k in per_motor)} N·m/rad" if any(per_motor) else ""
    return (f"target {target:.4g} m/s, v_cmd {s['v_o']:.4g} m/s, period {s['period_s']:.4g} s, α {s['alpha']:.4g} rad, "
            f"κ_eff {s['kappa_eff']:.4g}{motors} ({s['strategy']})")


def loop_text(state: Mapping[str, Any]) -> str:
    """The speed loop's state in one line: where v_cmd is on the design path, after how many updates, and its word."""
    return (f"speed loop: target {state['target_speed']:.4f} m/s, v_cmd {state['v_cmd']:.4f} m/s at κ_eff "
            f"{state['kappa_eff']:.3g}, α {state['alpha']:.3f} rad ({state['knob']} knob) after {state['updates']} updates; "
            f"{state['message']}")


def world_text(estimate: Mapping[str, Any] | str) -> str:
    """The identified world in one line: each parameter with its standard error, and the fit residual."""
    if isinstance(estimate, str):
        return f"world identified: {estimate}"
    vals, std = estimate["values"], estimate["std"]
    return ("world identified: " + ", ".join(f"{k} {vals[k]:.4g} ± {std[k]:.2g}" for k in vals)
            + f" (fit residual {100 * estimate['residual']:.2g} %, {estimate['windows']} windows)")
