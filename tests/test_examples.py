"""Every example configuration runs end to end through the CLI and tracks its path."""

import json
from pathlib import Path

import pytest

from omnilpv.cli import main

ROOT = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = sorted(p for p in ROOT.glob("*.toml") if not p.stem.startswith("campaign_"))
CAMPAIGNS = sorted(ROOT.glob("campaign_*.toml"))


@pytest.mark.parametrize("config", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(config, tmp_path):
    out = tmp_path / config.stem
    argv = ["run", "--config", str(config), "--out", str(out)]
    if config.stem != "lemniscate":
        argv.append("--no-animation")  # one GIF is enough to test the animation
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["certificate"]["passed"]
    assert metrics["max_reference_deviation_m"] < 1e-3
    assert metrics["final_position_error_m"] < 0.02
    assert (out / "fig3_paths.png").is_file() and (out / "trajectory.csv").is_file()
    if config.stem == "lemniscate":
        assert (out / "robot.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_there_are_examples_for_each_kind_asked_for():
    names = {p.stem for p in EXAMPLES}
    assert {"paper", "lemniscate", "waypoints", "user_robot"} <= names


@pytest.mark.parametrize("spec", CAMPAIGNS, ids=[p.stem for p in CAMPAIGNS])
def test_campaign_examples_parse_and_their_first_runs_draw(spec):
    from omnilpv.studies.campaign import CampaignSpec, draw_run
    import omnilpv

    campaign = CampaignSpec.from_toml(spec)
    assert campaign.runs == 10_000 and set(campaign.rates) == {200.0, 1000.0}
    assert max(campaign.levels) == pytest.approx(0.1)
    draw = draw_run(campaign, omnilpv.RobotParams.paper(), 0)
    assert draw["rate_hz"] in (200.0, 1000.0)
