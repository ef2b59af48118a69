"""Every example configuration runs end to end through the CLI and tracks its path."""

import json
from pathlib import Path

import numpy as np
import pytest

from omnilpv.cli import main

ROOT = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = sorted(p for p in ROOT.glob("*.toml") if not p.stem.startswith("campaign_"))
CAMPAIGNS = sorted(ROOT.glob("campaign_*.toml"))


@pytest.mark.slow  # every example end to end: `make test-slow`
@pytest.mark.parametrize("config", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(config, tmp_path):
    out = tmp_path / config.stem
    argv = ["run", "--config", str(config), "--out", str(out), "--no-animation"]  # the GIF: its own test below
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["certificate"]["passed"]
    assert metrics["max_reference_deviation_m"] < 1e-3
    assert metrics["final_position_error_m"] < 0.02
    assert (out / "fig3_paths.png").is_file() and (out / "trajectory.csv").is_file()
    assert not (out / "robot.gif").exists()


def test_the_animation_is_a_gif_with_the_frames_asked_for(paper_run, paper_params, tmp_path):
    from PIL import Image

    from omnilpv.sim.figures import animate_run

    path = animate_run(paper_run, paper_params.d, tmp_path / "robot.gif", frames=4, fps=5)
    assert path.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with Image.open(path) as gif:
        assert gif.n_frames == 4
        assert gif.info.get("duration") == 200  # ms per frame at 5 fps
        first = np.asarray(gif.convert("RGB"), dtype=float)
        gif.seek(3)
        last = np.asarray(gif.convert("RGB"), dtype=float)
    assert first.shape == last.shape and np.abs(first - last).max() > 0  # the robot moved between frames


def test_there_are_examples_for_each_kind_asked_for():
    names = {p.stem for p in EXAMPLES}
    assert {"paper", "lemniscate", "waypoints", "user_robot"} <= names


@pytest.mark.parametrize("spec", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_campaign_examples_parse_and_their_first_runs_draw(spec):
    import omnilpv
    from omnilpv.studies.campaign import CampaignSpec, draw_run

    campaign = CampaignSpec.from_toml(spec)
    if spec.stem in ("campaign_paper", "campaign_avoid"):  # the README's 10,000-run campaigns
        assert campaign.runs == 10_000 and set(campaign.rates) == {200.0, 1000.0}
    assert campaign.runs >= 1 and max(campaign.levels) == pytest.approx(0.1)
    for run in (0, campaign.runs - 1):
        assert draw_run(campaign, omnilpv.RobotParams.paper(), run)["rate_hz"] in campaign.rates
