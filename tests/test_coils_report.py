"""The reproduce report's coil section (paddlebot.workflows.coils.coils_section), quick mode."""

from __future__ import annotations

import pytest

from paddlebot.cluster import dask_client
from paddlebot.workflows.coils import coils_section


@pytest.mark.slow
def test_coils_section_quick_writes_its_figures_and_states_the_checks(tmp_path, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    with dask_client(None, 2) as client:
        md, facts = coils_section(tmp_path, client, quick=True)
    assert md.startswith("## Real coils")
    assert facts["helmholtz_max_rel"] < 1e-3  # magpylib vs 8 mu0 N I / (5^1.5 R)
    for f in ("coils_10cm/field_map.png", "coils_10cm/envelope.png", "coils_10cm/waveforms.png",
              "coils_speed_maps.png", "plan_coils10/coil_phase_table.csv", "plan_coils10/verification.csv"):
        assert (tmp_path / f).is_file(), f
    assert "> 5 % first at (Hz)" in md and "what keeps it from the tolerance" in md
    assert len(facts["departures"]) == 9  # 3 robots x (10 cm x, 10 cm z, 5 cm x)
