"""The coil-system section of the reproduce report: :func:`coils_section`.

(1) the example triads (T/A from magpylib against the Helmholtz closed form, inductance,
resistance, L/R, the highest frequency each axis plays 7 mT at, non-uniformity over the
workspace) with the 10 cm triad's figures; (2) the paper robots' speed maps under the realized
waves against the ideal square wave's, and the lowest frequency where they differ by more than 5 %;
(3) the Sec 2.5 request played by the 10 cm triad (examples/plans/paper_sec25_coils10.toml),
verified with the realized waves at each robot's local amplitude, and what keeps it from the
tolerance.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..coils import geometry as geo
from ..coils.config import load_coils  # noqa: E402
from ..coils.figures import axis_summary, coil_report  # noqa: E402
from ..coils.speeds import DEPARTURE_FLOOR, first_departure, realized_field  # noqa: E402
from ..configfiles import load_robot  # noqa: E402
from ..params import Field
from ..studies.speedmap import speed_maps

__all__ = ["coils_section", "EXAMPLES"]

from .. import units
from ..coils.planning import CoilLimitError  # noqa: E402
from ..control.openloop.planner import InfeasiblePlanError  # noqa: E402
from ..resources import EXAMPLES  # noqa: E402
from .plan import plan_and_verify  # noqa: E402

_SYSTEMS = ("helmholtz_10cm", "helmholtz_5cm")
_COMPARED = (("helmholtz_10cm", "x"), ("helmholtz_10cm", "z"), ("helmholtz_5cm", "x"))


def _systems_table(systems: dict, B0: float) -> tuple[list[str], dict]:

    lines = ["| coils | axis | radius (cm) | turns | mT/A (magpylib) | vs 8 mu0 N/(5^1.5 R) | L (mH) | R (ohm) | L/R (ms) "
             "| driver | highest f at 7 mT (Hz) | max non-uniformity | max transverse |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    worst = 0.0
    rows = {}
    for name, s in systems.items():
        for a in "xyz":
            r = axis_summary(s, a, B0)
            rows[(name, a)] = r
            exact = geo.helmholtz_centre_T_per_A(r["turns"], r["radius_m"])
            rel = r["T_per_A"] / exact - 1
            worst = max(worst, abs(rel))
            lines.append(f"| {s.name} | {a} | {r['radius_m'] * 100:.3g} | {r['turns']} | {units.mT(r['T_per_A']):.5g} | "
                         f"{rel:+.1e} | {r['inductance_H'] * 1e3:.4g} | {r['resistance_ohm']:.3g} | {r['tau_ms']:.3g} "
                         f"| {r['mode']}, {r['voltage_limit_V']:g} V, {r['current_limit_A']:g} A | "
                         f"{r['max_frequency_Hz']:.3g} | {r['max_deviation']:.1e} | {r['max_transverse']:.1e} |")
    return lines, {"rows": rows, "helmholtz_max_rel": worst}


def _compare_maps(out: Path, systems: dict, client: Any, quick: bool, B0: float) -> tuple[list[str], dict]:

    robots = [load_robot(EXAMPLES / "robots" / f"robot{i}.toml") for i in (1, 2, 3)]
    freqs = np.geomspace(0.3, 25.0, 6 if quick else 24)
    ideal = speed_maps(robots, freqs, field=Field(amplitude_T=B0), client=client)
    found: dict[tuple[str, str, str], dict] = {}
    fig, axs = plt.subplots(1, len(_COMPARED), figsize=(4.2 * len(_COMPARED), 3.6), constrained_layout=True,
                            sharey=True)
    for j, (name, axis) in enumerate(_COMPARED):
        s = systems[name]
        real = speed_maps(robots, freqs, field=realized_field(s, axis, float(freqs[0]), B0), client=client)
        for m_i, m_r in zip(ideal, real):
            dep = first_departure(m_i, m_r, 0.05)
            found[(s.name, axis, dep["robot"])] = dep
            axs[j].semilogx(freqs, 100 * dep["relative_difference"], "o-", ms=3, label=dep["robot"])
        axs[j].axhline(5, color="k", ls="--", lw=0.7)
        axs[j].axhline(-5, color="k", ls="--", lw=0.7)
        axs[j].set_title(f"{s.name}, axis {axis}", fontsize=9)
        axs[j].set_xlabel("frequency (Hz)")
        axs[j].grid(True, which="both", alpha=0.3)
    axs[0].set_ylabel("realized / ideal speed - 1 (%)")
    axs[0].legend(fontsize=8)
    fig.suptitle(f"speed maps under the realized waves at {units.mT(B0):g} mT (gaps: ideal speed < "
                 f"{DEPARTURE_FLOOR:.0%} of its largest)", fontsize=9)
    fig.savefig(out / "coils_speed_maps.png", dpi=110)
    plt.close(fig)
    lines = ["| coils | axis | robot | > 5 % first at (Hz) | within 5 % up to (Hz) | largest |difference| where counted |",
             "|---|---|---|---|---|---|"]
    for (sname, axis, robot), dep in found.items():
        rel = dep["relative_difference"]
        big = np.nanmax(np.abs(rel)) if np.isfinite(rel).any() else float("nan")
        first = f"{dep['first_Hz']:.3g}" if dep["first_Hz"] is not None else f"none up to {freqs[-1]:g}"
        last = f"{dep['last_within_Hz']:.3g}" if dep["last_within_Hz"] is not None else "-"
        lines.append(f"| {sname} | {axis} | {robot} | {first} | {last} | {big:.1%} |")
    return lines, {"departures": found, "frequencies_Hz": freqs}


def _plan(out: Path, client: Any, quick: bool) -> tuple[list[str], dict]:
    plan_dir = out / "plan_coils10"
    plan_dir.mkdir(parents=True, exist_ok=True)
    src = EXAMPLES / "plans" / "paper_sec25_coils10.toml"
    text = src.read_text().replace('config = "../robots/', f'config = "{(EXAMPLES / "robots").as_posix()}/')
    text = text.replace('config = "../coils/', f'config = "{(EXAMPLES / "coils").as_posix()}/')
    if quick:
        text = text.replace("count = 200", "count = 10")
    req_path = plan_dir / src.name
    req_path.write_text(text)
    try:
        run = plan_and_verify(req_path, plan_dir, client=client)
    except (InfeasiblePlanError, CoilLimitError) as err:
        return [f"The Sec 2.5 request on the 10 cm triad cannot be planned: {err}", ""], {"error": str(err)}
    result, ver, text_md, facts = run.result, run.verification, run.coils_text, run.coils_facts
    dropped = [w for w in result.warnings if "dropped" in w]
    lines = [f"The Sec 2.5 request (signed axes, whole cycles, 10 um) played by the 10 cm triad "
             f"(`examples/plans/paper_sec25_coils10.toml`{', quick: 10 frequencies' if quick else ''}): each axis "
             f"plans on its own realized-wave speed maps at the frequencies its driver makes at 7 mT; "
             f"{len(result.plan.phases)} phases, {result.total_time_s / 3600:.2f} h. The export is per-axis currents "
             f"and voltages (`plan_coils10/coil_phase_table.csv`). Verified with the realized waves at each robot's "
             f"local amplitude:", "", ver.markdown(result.starts_m), "", text_md]
    return lines, {"result": result, "verification": ver, "explanation": facts, "dropped": dropped}


def coils_section(out: Path, client: Any, quick: bool) -> tuple[str, dict]:
    """Markdown for the report and its facts; figures go into ``out`` (coils_10cm/, coils_speed_maps.png,
    plan_coils10/). ``client``: the Dask client of the speed maps (or "serial")."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    B0 = 7e-3
    systems = {n: load_coils(EXAMPLES / "coils" / f"{n}.toml") for n in _SYSTEMS}
    coil_report(systems["helmholtz_10cm"], out / "coils_10cm", amplitude_T=B0)
    table, tfacts = _systems_table(systems, B0)
    cmp_lines, cfacts = _compare_maps(out, systems, client, quick, B0)
    plan_lines, pfacts = _plan(out, client, quick)
    md = ["## Real coils: the field a coil system and its drivers make", "",
          "Each axis is a Helmholtz pair of magpylib current loops; the drivers are 48 V / 10 A (10 cm) and "
          "24 V / 5 A (5 cm) current loops with voltage saturation, so a square wave's edges slew at ~V/L; a square "
          "wave counts as playable where B reaches 95 % of B0 within a quarter of each half period "
          "(docs/coils.md).", "", *table, "",
          f"magpylib's centre field matches the closed form 8 mu0 N I/(5^(3/2) R) to {tfacts['helmholtz_max_rel']:.1e} "
          f"(target 0.1 %).", "",
          "![field map](coils_10cm/field_map.png) ![envelope](coils_10cm/envelope.png) "
          "![waveforms](coils_10cm/waveforms.png)", "",
          "Speed maps under the realized waves against the ideal square wave's, 7 mT at the centre "
          "(the lowest frequency where a robot's speed differs by more than 5 %; points where the ideal speed is "
          f"below {DEPARTURE_FLOOR:.0%} of its largest, near a sign change, are not counted):", "", *cmp_lines, "",
          "![realized vs ideal speed maps](coils_speed_maps.png)", "", *plan_lines]
    return "\n".join(md), {**tfacts, **cfacts, **pfacts}
