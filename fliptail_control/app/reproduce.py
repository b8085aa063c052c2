"""``fliptail reproduce``: the paper's closed-loop cases through the ROS graph, recorded and analysed.

Cases (each a ``fliptail up --record`` run in its own process and ROS domain):

* v_o = 0.3 m/s, κ = 5, η = 2   -> Figs. 4, 5 (top), 6 (η = 2), Table I row 1 as run
* v_o = 0.3 m/s, κ = 5, η = 0.2 -> Fig. 6 (η = 0.2)
* v_o = 0.1 m/s, κ = 5, η = 2   -> Fig. 5 (bottom), Fig. 3 (top), Table I row 2
* v_o = 0.1 m/s, κ = 1, η = 2   -> Fig. 3 (bottom), Table I row 3
* the Fig. 8 scenario (κ_eff = 3, 5, 1 at α = 1.25) -> Fig. 8
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from fliptail_control.analysis.figures import FigureInfo
from fliptail_control.app import output
from fliptail_control.app.config import MAX_DOMAIN_ID, config_dir
from fliptail_control.offline.paper import FIG7_PRINTED, TABLE_I_PRINTED
from fliptail_control.runs.run_analysis import analyze, load_run, reports_json
from fliptail_sim.validation import ConfigError, FliptailError, integer

CASES: tuple[tuple[str, dict[str, float], float | None, str | None], ...] = (
    ("v03_k5_eta2", {"target_speed": 0.3, "kappa": 5.0, "eta": 2.0}, 60.0, None),
    ("v03_k5_eta02", {"target_speed": 0.3, "kappa": 5.0, "eta": 0.2}, 60.0, None),
    ("v01_k5_eta2", {"target_speed": 0.1, "kappa": 5.0, "eta": 2.0}, 60.0, None),
    ("v01_k1_eta2", {"target_speed": 0.1, "kappa": 1.0, "eta": 2.0}, 60.0, None),
    ("fig8", {}, None, "fig8.yaml"),
)


def _params_file(base: Path, overrides: dict[str, float], out: Path) -> Path:
    data = yaml.safe_load(base.read_text())
    data["/**"]["ros__parameters"].update(overrides)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def run_case(name: str, overrides: dict[str, float], duration: float | None, scenario: str | None, out: Path,
             domain: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """One ``fliptail up --record`` run in its own process; its report (``--report``) and bag."""
    cfg = config_dir()
    params = _params_file(cfg / "fliptail.yaml", overrides, out / f"{name}.params.yaml")
    bag = out / "bags" / name
    report = out / f"{name}.report.json"
    cmd = [sys.executable, "-m", "fliptail_control.cli", "up", "--params", str(params), "--domain-id", str(domain),
           "--record", str(bag), "--overwrite", "--report", str(report), "--no-offline"]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    if scenario is not None:
        cmd += ["--scenario", str(cfg / scenario)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stderr is not None
    for line in p.stdout:  # up's live lines: the bar shows the last one
        if "t = " in line:
            progress(line.strip()[:60])
    err = p.stderr.read()
    if p.wait() != 0:
        last = [ln for ln in err.strip().splitlines() if ln.strip()][-1:] or [f"exit status {p.returncode}"]
        raise CaseFailed(f"case {name} failed (fliptail up exited with {p.returncode}): {last[0]}")
    return {"bag": str(bag), "up": json.loads(report.read_text())}


class CaseFailed(FliptailError):
    """A case's ``fliptail up`` run ended badly."""


def reproduce_cases(out: Path, domain: int = 60) -> Path:
    """Every case of CASES through the graph, one ROS domain each from ``domain`` on; report.md and the figures."""
    from fliptail_control.runs import plots

    integer("--domain-id", domain, 0, MAX_DOMAIN_ID - len(CASES) + 1, ConfigError)  # one domain per case

    out.mkdir(parents=True, exist_ok=True)
    (out / "bags").mkdir(exist_ok=True)
    results: dict[str, dict] = {}
    t0 = time.monotonic()
    with output.progress(total=len(CASES), desc="reproduce", unit="case") as bar:
        for k, (name, over, dur, scen) in enumerate(CASES):
            bar.set_description(f"reproduce {name}")
            res = run_case(name, over, dur, scen, out, domain + k, bar.set_postfix_str)
            run = load_run(res["bag"])
            res["run"], res["reports"] = run, analyze(run)
            results[name] = res
            bar.update(1)
    print(f"all {len(CASES)} cases done in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    figs = {}
    a, b = results["v03_k5_eta2"], results["v01_k5_eta2"]
    figs["fig4"] = plots.fig4_joint_angles(a["run"], a["reports"][-1], out / "fig4.png")
    figs["fig5"] = plots.fig5_speed([("v_o = 0.3 m/s, κ = 5", a["run"], a["reports"]),
                                      ("v_o = 0.1 m/s, κ = 5", b["run"], b["reports"])], out / "fig5.png")
    figs["fig6"] = plots.fig6_convergence([("η = 0.2", results["v03_k5_eta02"]["run"]), ("η = 2", a["run"])], out / "fig6.png")
    figs["fig8"] = plots.fig8_tracking(results["fig8"]["run"], results["fig8"]["reports"], out / "fig8.png")
    figs["fig3_k5"] = plots.fig3_snapshots(b["run"], b["reports"][-1], 0.05, out / "fig3_kappa5.png", "(κ = 5, v_o = 0.1 m/s)")
    c = results["v01_k1_eta2"]
    figs["fig3_k1"] = plots.fig3_snapshots(c["run"], c["reports"][-1], 0.05, out / "fig3_kappa1.png", "(κ = 1, v_o = 0.1 m/s)")
    report = write_report(out, results, figs)
    (out / "reproduce.json").write_text(json.dumps(
        {name: {"bag": r["bag"], "segments": reports_json(r["reports"])} for name, r in results.items()}, indent=2))
    return report


def write_report(out: Path, results: dict[str, dict], figs: Mapping[str, FigureInfo]) -> Path:
    """Write the report of a reproduction run (its cases, figures and numbers beside the paper's)."""
    L = ["# fliptail: the paper's closed-loop results, reproduced through the ROS graph", "",
         "Every number below was measured from a recorded rosbag2 bag (`bags/`) of a lockstep run at 200 Hz",
         "with `fliptail analyze`; averages are over the last 10 periods of each segment. Designs use the exact",
         "consistency root α (the paper's α come from f̄: 1.25, 0.45, 0.52; see README).", "",
         "## Table I as run (measured steady state against the paper's printed cells)", "",
         "| v_o | κ | period s (paper) | φ_1..φ_4 deg measured | φ paper | ‖z_i‖ deg measured | ‖z_i‖ paper (at the paper's α) |",
         "|---|---|---|---|---|---|---|"]
    for name, pr in zip(("v03_k5_eta2", "v01_k5_eta2", "v01_k1_eta2"), TABLE_I_PRINTED, strict=True):
        r = results[name]["reports"][-1]
        L.append(f"| {pr.v_o} | {pr.kappa:g} | {1 / r.frequency_hz:.3f} ({pr.period}) | "
                 + " ".join(f"{x:.0f}" for x in r.phases_deg[:-1]) + " | " + " ".join(pr.phases)
                 + " | " + " ".join(f"{x:.1f}" for x in r.amplitudes_deg) + " | " + " ".join(pr.amplitudes) + " |")
    L += ["", "## Fig. 5: average speed against the target", "",
          "| case | target m/s | average m/s | ripple p-p m/s | settled (1 %) after s |", "|---|---|---|---|---|"]
    for name in ("v03_k5_eta2", "v01_k5_eta2"):
        r = results[name]["reports"][-1]
        L.append(f"| {name} | {r.target_speed:.3f} | {r.average_speed:.4f} | {r.speed_ripple_pp:.4f} | {r.settle_time_s:.1f} |")
    L += ["", "The paper: 0.3 and 0.1 m/s achieved on average, with smaller ripple at 0.1 m/s.", "",
          "## Fig. 6: convergence for two η (same design, v_o = 0.3 m/s)", "",
          "| η | settled (1 %) after s | amplitude error max % |", "|---|---|---|"]
    for name, eta in (("v03_k5_eta02", 0.2), ("v03_k5_eta2", 2.0)):
        r = results[name]["reports"][-1]
        L.append(f"| {eta} | {r.settle_time_s:.1f} | {max(abs(x) for x in r.amplitude_error_pct):.2f} |")
    L += ["", "The paper: convergence is faster for η = 2.", "", "## Fig. 8: set-point tracking through κ (α = 1.25)", "",
          "| segment | κ_eff | Fig. 7 (paper) m/s | target m/s | average m/s |", "|---|---|---|---|---|"]
    for i, (r, paper, kap) in enumerate(zip(results["fig8"]["reports"], (FIG7_PRINTED[2], FIG7_PRINTED[4], FIG7_PRINTED[0]),
                                            (3, 5, 1), strict=False)):
        L.append(f"| {i + 1} ({r.start:.0f}..{r.end:.0f} s) | {kap} | {paper:.2f} | {r.target_speed:.4f} | {r.average_speed:.4f} |")
    L += ["", "## Figures", ""] + [f"![{k}]({Path(f['path']).name})" for k, f in figs.items()]
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path
