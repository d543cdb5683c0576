"""The paper's Sec 2.5 example end to end: speed maps -> plan -> simulated execution."""

import numpy as np

from paddlebot.workflows.reproduce import plan_section


def test_paper_example_reaches_every_target_within_one_percent(tmp_path, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    md, info = plan_section(tmp_path, client="serial", quick=True)
    # the paper's +x/+y/+z-only plan is infeasible on the model's maps (robot 1 is faster than
    # robot 2 at every frequency, yet both must move 10 mm along y): the diagnostic says so
    assert "infeasible" in md and "along y" in info["preface"][0]
    result = info["result"]
    assert result.plan.is_whole_cycle
    assert np.all(result.error_norms_m <= 10e-6 + 1e-9)  # maps: within the planner's tolerance
    # simulating the whole plan (transients at each switch) lands within 1 % of each displacement
    assert np.all(info["relative_errors"] < 0.01)
    assert (tmp_path / "plan" / "field_program.png").exists()
    # the interactive figure is self-contained (plotly.js embedded, no script fetched) and draws every robot
    html = (tmp_path / "plan" / "trajectories_simulated.html").read_text()
    assert "<script src=" not in html and "plotly.js" in html.lower()
    assert all(f'"name":"{r}"' in html.replace(" ", "") for r in result.robots)
