"""Robustness campaigns: determinism, Dask against in-process, resume without duplicates, failures reported."""

import json

import numpy as np
import pytest

import omnilpv
from omnilpv import ConfigError, SimulationError
from omnilpv.studies.campaign import CampaignSpec, draw_run, load_results, rerun, run_campaign

SPEC = {
    "seed": 11,
    "runs": 24,
    "chunk_size": 6,
    "duration": 3.0,
    "design": {"sigma": 0.1},
    "uncertainty": {"levels": [0.0, 0.1], "distribution": "uniform"},
    "initial_state": {"spread": [0.1, 0.0, 0.1, 0.0, 0.05, 0.0]},
    "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02], "levels": [0.0, 1.0]},
    "rates": {"values": [200.0, 1000.0]},
    "delay": {"samples": [0, 2]},
    "faults": {"probability": 0.3, "stuck_probability": 0.5, "effectiveness": [0.3, 0.8], "time": [0.5, 2.0]},
}


@pytest.fixture(scope="module")
def spec():
    return CampaignSpec.from_dict(SPEC)


@pytest.fixture(scope="module")
def reference_rows(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("inproc")
    summary = run_campaign(spec, out, in_process=True)
    assert summary["runs_done"] == 24 and summary["failed_chunks"] == []
    return load_results(out).to_pylist(), out


def test_draws_depend_only_on_seed_and_run(spec):
    p = omnilpv.RobotParams.paper()
    a, b = draw_run(spec, p, 5), draw_run(spec, p, 5)
    assert a == b and draw_run(spec, p, 6) != a
    other = CampaignSpec.from_dict({**SPEC, "seed": 12})
    assert draw_run(other, p, 5) != a
    assert all(0.9 - 1e-12 <= a[f"factor_{k}"] <= 1.1 + 1e-12 for k in ("M", "J", "Cv"))


@pytest.mark.slow  # an end-to-end run: `make test-slow`
def test_local_cluster_gives_the_same_rows_as_in_process(spec, reference_rows, tmp_path):
    rows, _ = reference_rows
    run_campaign(spec, tmp_path, workers=2)
    assert load_results(tmp_path).to_pylist() == rows


def test_interrupted_campaign_resumes_without_redoing_or_duplicating(spec, reference_rows, tmp_path):
    rows, _ = reference_rows
    first = run_campaign(spec, tmp_path, in_process=True, max_chunks=2)
    assert first["runs_done"] == 12
    done_files = sorted(p.name for p in (tmp_path / "runs").iterdir())
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").iterdir()}
    second = run_campaign(spec, tmp_path, in_process=True)
    assert second["new_runs"] == 12 and second["runs_done"] == 24
    assert all((tmp_path / "runs" / f).stat().st_mtime_ns == stamps[f] for f in done_files)  # not redone
    result = load_results(tmp_path).to_pylist()
    assert result == rows
    assert len({r["run"] for r in result}) == 24


def test_a_failing_chunk_is_retried_then_reported(spec, tmp_path, monkeypatch):
    import omnilpv.studies.campaign.runner as campaign

    calls = {"n": 0}
    real = campaign.run_chunk

    def flaky(spec_, design, chunk):
        if chunk == 1:
            calls["n"] += 1
            raise SimulationError("injected failure")
        return real(spec_, design, chunk)

    monkeypatch.setattr(campaign, "run_chunk", flaky)
    summary = run_campaign(spec, tmp_path, in_process=True, retries=2)
    assert calls["n"] == 3 and summary["failed_chunks"] == [1] and summary["runs_done"] == 18
    assert "injected failure" in json.loads((tmp_path / "failed_chunks.json").read_text())["1"]


def test_rerun_reproduces_a_stored_run(reference_rows):
    rows, out = reference_rows
    worst = max(rows, key=lambda r: r["final_position_error_m"])
    d, _, batch = rerun(out, worst["run"])
    assert batch.metrics["final_position_error_m"][0] == pytest.approx(worst["final_position_error_m"], abs=1e-12)
    assert d["noise_seed"] == worst["noise_seed"]


def test_summary_has_what_was_asked(reference_rows, spec):
    from omnilpv.studies.campaign import summarize

    _, out = reference_rows
    s = summarize(out, spec)
    assert 0.0 <= s["success_rate"] <= 1.0 and len(s["worst_runs"]) == 10
    assert set(s["success_by"]) >= {"uncertainty_level", "noise_level", "rate_hz", "delay_samples", "fault"}
    assert {"p5", "p50", "p95"} <= set(s["rms_position_error_m"])


@pytest.mark.parametrize(
    "change,match",
    [
        ({"runz": 3}, "unknown key"),
        ({"runs": 0}, "runs"),
        ({"uncertainty": {"levels": [2.0]}}, "levels"),
        ({"uncertainty": {"distribution": "cauchy"}}, "distribution"),
        ({"noise": {"std": [0.1]}}, "std"),
        ({"faults": {"probability": 1.5}}, "probability"),
        ({"delay": {"samples": [0.5]}}, "integer"),
        ({"uncertainty": {"parameters": ["mass"]}}, "parameters"),
        ({"rates": {"hz": [1]}}, "unknown key"),
    ],
)
def test_bad_specs_name_the_field(change, match):
    with pytest.raises(ConfigError, match=match):
        CampaignSpec.from_dict({**SPEC, **change})


def test_noise_is_the_same_on_any_batch_composition(paper_design):
    base = dict(duration=2.0, noise_std=np.array([0.01, 0.05, 0.01, 0.05, 0.01, 0.05]))
    alone = omnilpv.simulate_batch(paper_design, n_runs=1, seed=np.array([77], dtype=np.uint64), **base)
    mixed = omnilpv.simulate_batch(paper_design, n_runs=5, seed=np.array([1, 2, 77, 3, 4], dtype=np.uint64), **base)
    for name, values in alone.metrics.items():
        np.testing.assert_array_equal(values[0], mixed.metrics[name][2], err_msg=name)
    quiet = omnilpv.simulate_batch(paper_design, n_runs=1, duration=2.0)
    assert quiet.metrics["rms_position_error_m"][0] != alone.metrics["rms_position_error_m"][0]


def test_stuck_wheel_and_delay_reach_the_plant(paper_design):
    b = omnilpv.simulate_batch(
        paper_design,
        n_runs=2,
        duration=2.0,
        record_rate=1000.0,
        delay=np.array([0, 3]),
        faults=[[omnilpv.WheelFault(2, "attenuated", gamma=0.0, time=0.5)], None],
    )
    healthy = omnilpv.simulate_batch(paper_design, n_runs=1, duration=2.0, record_rate=1000.0)
    before, after = b.t <= 0.5, b.t > 0.51  # the fault acts in the plant from 0.5 s on
    np.testing.assert_array_equal(b.q[0, before], healthy.q[0, before])
    assert np.all(np.any(b.q[0, after] != healthy.q[0, after], axis=1))
    assert np.all(b.u[1, :3] == 0.0) and np.any(b.u[1, 3] != 0.0)  # nothing arrives before the delay


@pytest.mark.slow  # an end-to-end run: `make test-slow`
def test_cli_campaign_and_rerun(tmp_path, capsys):
    from omnilpv.cli import main

    spec_file = tmp_path / "c.toml"
    spec_file.write_text("seed = 1\nruns = 8\nchunk_size = 4\nduration = 2.0\n[rates]\nvalues = [500.0]\n")
    assert main(["campaign", "--spec", str(spec_file), "--out", str(tmp_path / "camp"), "--in-process"]) == 0
    assert (tmp_path / "camp" / "summary.json").is_file() and (tmp_path / "camp" / "distributions.png").is_file()
    assert main(["campaign", "rerun", str(tmp_path / "camp"), "--run", "3"]) == 0
    assert (tmp_path / "camp" / "reruns" / "run-000003" / "paths.png").is_file()
    assert main(["campaign", "rerun", str(tmp_path / "camp"), "--run", "99"]) == 2
    assert main(["campaign", "--out", str(tmp_path / "x")]) == 2


def test_several_trajectories_are_drawn_and_reported(tmp_path):
    spec = CampaignSpec.from_dict(
        {
            "seed": 5,
            "runs": 12,
            "chunk_size": 6,
            "duration": 2.0,
            "trajectories": [{"kind": "circle"}, {"kind": "lemniscate", "period": 40.0, "heading": 0.0}],
        }
    )
    summary = run_campaign(spec, tmp_path, in_process=True)
    rows = load_results(tmp_path).to_pylist()
    assert {r["trajectory"] for r in rows} == {0, 1}
    assert set(summary["success_by"]["trajectory"]) == {"0", "1"}


def test_a_folder_of_another_campaign_is_not_mixed_in(spec, tmp_path):
    run_campaign(spec, tmp_path, in_process=True, max_chunks=1)
    other = CampaignSpec.from_dict({**SPEC, "seed": 99})
    with pytest.raises(ConfigError, match="another spec"):
        run_campaign(other, tmp_path, in_process=True)


def test_a_campaign_killed_mid_run_resumes_to_the_same_rows(reference_rows, tmp_path):
    """SIGKILL the CLI while chunks are being written, then resume: same rows, none twice.

    One run per chunk (rows do not depend on the chunking). The CLI runs in a child whose third
    chunk never ends, so the kill lands after exactly two chunks however loaded the machine is
    (racing a poll against the chunks' own speed made the count depend on the load).
    """
    import os
    import signal
    import subprocess
    import sys
    import time

    rows, _ = reference_rows
    spec_dict = {**SPEC, "chunk_size": 1}
    spec_file = tmp_path / "spec.toml"
    lines = [f"{k} = {json.dumps(v)}" for k, v in spec_dict.items() if not isinstance(v, dict)]
    for key, value in spec_dict.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    spec_file.write_text("\n".join(lines) + "\n")
    out = tmp_path / "camp"
    child = (
        "import sys, time\n"
        "from omnilpv.studies.campaign import runner\n"
        "real = runner.run_chunk\n"
        "def stalling(spec, design, chunk):\n"
        "    if chunk >= 2:\n"
        "        time.sleep(3600)\n"
        "    return real(spec, design, chunk)\n"
        "runner.run_chunk = stalling\n"
        "from omnilpv.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", child, "campaign", "--spec", str(spec_file), "--out", str(out), "--in-process"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 1800  # only a broken child gets here: a cold numba compile takes minutes at most
    while proc.poll() is None and time.monotonic() < deadline and len(list(out.glob("runs/chunk-*.parquet"))) < 2:
        time.sleep(0.01)
    assert proc.poll() is None, "the campaign ended before it was killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list((out / "runs").glob("chunk-*.parquet")))
    assert done_before == 2  # killed with two chunks done and 22 not
    summary = run_campaign(CampaignSpec.from_toml(spec_file), out, in_process=True)
    assert summary["new_runs"] == 24 - done_before
    result = load_results(out).to_pylist()
    assert result == rows and len({r["run"] for r in result}) == 24


# -- campaign folders are checked before they are trusted (resume and rerun) ------------------


def _copy(folder, tmp_path):
    import shutil

    target = tmp_path / "camp"
    shutil.copytree(folder, target)
    return target


def test_damaged_and_stray_chunks_are_quarantined_and_computed_again(spec, reference_rows, tmp_path):
    rows, folder = reference_rows
    out = _copy(folder, tmp_path)
    runs = out / "runs"
    whole = (runs / "chunk-00001.parquet").read_bytes()
    (runs / "chunk-00001.parquet").write_bytes(whole[: len(whole) // 2])  # truncated
    (runs / "chunk-00002.parquet").write_bytes(b"")  # zero bytes
    (runs / "chunk-00003.parquet").write_bytes(b"PAR1 not parquet at all PAR1")  # unreadable
    (runs / "chunk-old.parquet").write_bytes((runs / "chunk-00000.parquet").read_bytes())  # stray name
    (runs / "chunk-00099.parquet").write_bytes((runs / "chunk-00000.parquet").read_bytes())  # beyond the 4 chunks
    with pytest.warns(UserWarning, match="5 damaged or foreign file"):
        summary = run_campaign(spec, out, in_process=True)
    reasons = {q["file"]: q["reason"] for q in summary["quarantined"]}
    assert set(reasons) == {
        f"runs/{n}"
        for n in (
            "chunk-00001.parquet",
            "chunk-00002.parquet",
            "chunk-00003.parquet",
            "chunk-old.parquet",
            "chunk-00099.parquet",
        )
    }
    assert "zero bytes" in reasons["runs/chunk-00002.parquet"] and "unreadable" in reasons["runs/chunk-00001.parquet"]
    assert "not a chunk" in reasons["runs/chunk-old.parquet"] and "beyond" in reasons["runs/chunk-00099.parquet"]
    assert summary["new_runs"] == 18 and summary["runs_done"] == 24  # chunks 1, 2, 3 computed again
    assert load_results(out).to_pylist() == rows
    assert sorted(p.name for p in (out / "quarantine").iterdir()) == sorted(
        [
            "chunk-00001.parquet",
            "chunk-00002.parquet",
            "chunk-00003.parquet",
            "chunk-old.parquet",
            "chunk-00099.parquet",
        ]
    )


def test_a_chunk_of_another_campaign_is_quarantined(spec, reference_rows, tmp_path):
    rows, folder = reference_rows
    other = tmp_path / "other"
    run_campaign(CampaignSpec.from_dict({**SPEC, "seed": 99}), other, in_process=True, max_chunks=1)
    out = _copy(folder, tmp_path)
    (out / "runs" / "chunk-00000.parquet").write_bytes((other / "runs" / "chunk-00000.parquet").read_bytes())
    with pytest.warns(UserWarning, match="1 damaged"):
        summary = run_campaign(spec, out, in_process=True)
    assert "another spec" in summary["quarantined"][0]["reason"] and summary["new_runs"] == 6
    assert load_results(out).to_pylist() == rows


@pytest.mark.parametrize(
    "damage,match",
    [
        (lambda text: text[: len(text) // 2], "not valid JSON"),
        (lambda text: text.replace('"seed": 11', '"seed": 12', 1), "edited or damaged"),
        (lambda text: json.dumps(json.loads(text)["spec"]), "no format"),
        (lambda text: "[]", "no format"),
    ],
)
def test_a_damaged_or_edited_spec_json_is_refused_on_resume_and_rerun(spec, reference_rows, tmp_path, damage, match):
    _, folder = reference_rows
    out = _copy(folder, tmp_path)
    (out / "spec.json").write_text(damage((out / "spec.json").read_text()))
    with pytest.raises(ConfigError, match=match):
        run_campaign(spec, out, in_process=True)
    with pytest.raises(ConfigError, match=match):
        rerun(out, 0)


def test_a_replaced_gains_json_is_refused(spec, reference_rows, tmp_path):
    _, folder = reference_rows
    out = _copy(folder, tmp_path)
    omnilpv.design(sigma=0.05).save(out / "gains.json")  # another certified design
    with pytest.raises(ConfigError, match="not the design this campaign's rows were computed with"):
        run_campaign(spec, out, in_process=True)
    with pytest.raises(ConfigError, match="not the design"):
        rerun(out, 0)


def _toml(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_replaced_design_file_is_refused_so_rows_of_two_designs_never_mix(paper_design, tmp_path, monkeypatch):
    folder = tmp_path / "specs"
    paper_design.save(folder / "gains-in.json")
    spec_file = _toml(
        folder / "c.toml", 'runs = 4\nchunk_size = 2\nduration = 1.0\n[design]\ndesign_file = "gains-in.json"\n'
    )
    monkeypatch.chdir(tmp_path)  # relative to the spec file's folder, not to the current directory
    spec = CampaignSpec.from_toml(spec_file)
    assert spec.design["design_file"] == str(folder / "gains-in.json")
    run_campaign(spec, tmp_path / "camp", in_process=True, max_chunks=1)
    omnilpv.design(sigma=0.05).save(folder / "gains-in.json")
    with pytest.raises(ConfigError, match=r"design_file .* changed since the campaign started.*two designs"):
        run_campaign(CampaignSpec.from_toml(spec_file), tmp_path / "camp", in_process=True)
    assert len(list((tmp_path / "camp" / "runs").iterdir())) == 1
    rerun(tmp_path / "camp", 0)  # a rerun uses the folder's own gains.json


def test_csv_paths_resolve_against_the_spec_file_and_are_checked_on_resume(tmp_path, monkeypatch):
    folder = tmp_path / "specs"
    t = np.linspace(0.0, 20.0, 201)
    csv = folder / "data" / "path.csv"
    csv.parent.mkdir(parents=True)
    np.savetxt(
        csv,
        np.column_stack([t, 2 * np.cos(np.pi * t / 10), 2 * np.sin(np.pi * t / 10)]),
        delimiter=",",
        header="t,x,y",
        comments="",
    )
    spec_file = _toml(
        folder / "c.toml",
        'runs = 2\nchunk_size = 1\nduration = 1.0\n[trajectory]\nkind = "csv"\n'
        'path = "data/path.csv"\nsmoothing = 1e-3\n',
    )
    monkeypatch.chdir(tmp_path)
    spec = CampaignSpec.from_toml(spec_file)
    assert spec.trajectories[0]["path"] == str(csv)
    first = run_campaign(spec, "camp", in_process=True, max_chunks=1)
    assert first["runs_done"] == 1
    stored = json.loads((tmp_path / "camp" / "spec.json").read_text())
    assert stored["spec"]["trajectories"][0]["path"] == str(csv)
    assert stored["inputs"]["trajectories[0].path"]["path"] == str(csv)
    rerun(tmp_path / "camp", 0)
    csv.write_text(csv.read_text().replace("t,x,y\n0.", "t,x,y\n0.00", 1) + "20.1,2,0\n")
    with pytest.raises(ConfigError, match=r"trajectories\[0\].path .* changed since the campaign started"):
        run_campaign(CampaignSpec.from_toml(spec_file), "camp", in_process=True)
    with pytest.raises(ConfigError, match="changed since the campaign started"):
        rerun(tmp_path / "camp", 0)


@pytest.mark.parametrize("address", ["not an address", "tcp://", "127.0.0.1:99999", "foo://x:1", "", 8786])
def test_a_malformed_scheduler_is_refused_before_the_folder_exists(spec, tmp_path, address):
    with pytest.raises(ConfigError, match="scheduler must be an address host:port"):
        run_campaign(spec, tmp_path / "camp", scheduler=address)
    assert not (tmp_path / "camp").exists()


@pytest.fixture
def short_scheduler_timeout(monkeypatch):
    """The refusal does not depend on how long the client waits: 0.5 s instead of the default 5 s."""
    from omnilpv.studies.campaign import runner as campaign

    monkeypatch.setattr(campaign._connect, "__defaults__", (0.5,))


def test_an_unreachable_scheduler_is_refused_quickly_before_the_folder_exists(spec, tmp_path, short_scheduler_timeout):
    with pytest.raises(ConfigError, match=r"scheduler 'tcp://127.0.0.1:1': no dask scheduler answered within"):
        run_campaign(spec, tmp_path / "camp", scheduler="tcp://127.0.0.1:1")
    assert not (tmp_path / "camp").exists()


def test_a_rate_below_the_designs_bound_is_refused_before_any_chunk(paper_design, tmp_path):
    spec = CampaignSpec.from_dict({**SPEC, "rates": {"values": [1000.0, 20.0]}})
    with pytest.raises(ConfigError, match=r"\[rates\] values: rate 20 Hz is too low for this design"):
        run_campaign(spec, tmp_path / "camp", in_process=True)
    assert not (tmp_path / "camp").exists()


def test_a_trajectory_that_run_refuses_is_refused_unless_checks_allow_it(paper_design, tmp_path):
    fast = {**SPEC, "trajectories": [{"kind": "circle"}, {"kind": "circle", "radius": 2.0, "period": 3.0}]}
    with pytest.raises(ConfigError, match=r"\[\[trajectories\]\] number 1: trajectory refused: the feedforward"):
        run_campaign(CampaignSpec.from_dict(fast), tmp_path / "camp", in_process=True)
    assert not (tmp_path / "camp").exists()
    allowed = CampaignSpec.from_dict(
        {**fast, "checks": {"allow_saturating_feedforward": True, "allow_fast_rotation": True}}
    )
    allowed.check_runs(paper_design)
    with pytest.raises(ConfigError, match=r"\[checks\] allow_fast_rotation must be true or false"):
        CampaignSpec.from_dict({**SPEC, "checks": {"allow_fast_rotation": "yes"}})


def test_a_campaign_whose_every_chunk_fails_still_summarises(spec, tmp_path, monkeypatch):
    import math

    import omnilpv.studies.campaign as campaign
    from omnilpv.studies.campaign import runner

    def failing(spec_, design, chunk):
        raise SimulationError("injected failure")

    monkeypatch.setattr(runner, "run_chunk", failing)
    summary = run_campaign(spec, tmp_path, in_process=True, retries=0)
    assert summary["runs_done"] == 0 and summary["failed_chunks"] == [0, 1, 2, 3]
    assert math.isnan(summary["success_rate"]) and summary["success_threshold_m"] == spec.success_threshold_m
    assert campaign.campaign_figures(tmp_path) == []


def test_cli_refuses_a_malformed_scheduler_before_the_folder_exists(tmp_path, short_scheduler_timeout):
    from omnilpv.cli import main

    spec_file = tmp_path / "c.toml"
    spec_file.write_text("runs = 2\nchunk_size = 1\nduration = 0.5\n")
    assert (
        main(["campaign", "--spec", str(spec_file), "--out", str(tmp_path / "camp"), "--scheduler", "tcp://nowhere"])
        == 2
    )
    assert (
        main(
            ["campaign", "--spec", str(spec_file), "--out", str(tmp_path / "camp"), "--scheduler", "tcp://127.0.0.1:1"]
        )
        == 2
    )
    assert not (tmp_path / "camp").exists()


def test_a_run_longer_than_one_call_allows_is_refused_before_the_folder_exists(tmp_path):
    """3600 s at 100 kHz is 3.6e8 samples, over the 5e7 one batch call holds: refused before any chunk."""
    from omnilpv.sim.simulate import MAX_SAMPLES

    assert 3600.0 * 1e5 > MAX_SAMPLES
    spec = CampaignSpec.from_dict({**SPEC, "duration": 3600.0, "rates": {"values": [1000.0, 1e5]}})
    with pytest.raises(ConfigError, match=r"\[rates\] values: duration \* rate must give between 1 and"):
        run_campaign(spec, tmp_path / "camp", in_process=True)
    assert not (tmp_path / "camp").exists()
