"""Campaign resume and determinism on a tiny campaign (8 runs of 0.4 s, chunks of 3: the last one short).

Each test fails when resuming is broken in one way: a finished chunk run again, an
unfinished one skipped, a spec changed between the runs accepted, rows that differ from an
uninterrupted run's, or rows that depend on the chunking or on a seed they should not.
The oracle of a row is the batch kernel run alone on the inputs the row itself records
(parameters as nominal times the recorded factors), not the campaign's own draw.
"""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import omnilpv
from omnilpv import ConfigError
from omnilpv.io import _TMP_MARK
from omnilpv.studies import campaign
from omnilpv.studies.campaign import STATE_NAMES, CampaignSpec, load_results, run_campaign, runner

TINY = {
    "seed": 3,
    "runs": 8,
    "chunk_size": 3,
    "duration": 0.4,
    "design": {"sigma": 0.1},
    "success_threshold_m": 1.55,  # the robot starts 2 m from the path: within 0.4 s some runs get this close
    "uncertainty": {"levels": [0.0, 0.1]},
    "initial_state": {"spread": [0.1, 0.0, 0.1, 0.0, 0.05, 0.0]},
    "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02], "levels": [0.0, 1.0]},
    "rates": {"values": [200.0, 500.0]},
    "delay": {"samples": [0, 2]},
    "faults": {"probability": 0.5, "stuck_probability": 0.5, "effectiveness": [0.3, 0.8], "time": [0.1, 0.3]},
}
CHUNKS = [[0, 1, 2], [3, 4, 5], [6, 7]]


def tiny(**change):
    return CampaignSpec.from_dict({**TINY, **change})


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The uninterrupted campaign: its rows, and its folder."""
    out = tmp_path_factory.mktemp("whole")
    summary = run_campaign(tiny(), out, in_process=True)
    assert summary["runs_done"] == 8 and summary["new_runs"] == 8 and summary["failed_chunks"] == []
    return results(out), out


@pytest.fixture(scope="module")
def started(tmp_path_factory):
    """A campaign interrupted after its first chunk."""
    out = tmp_path_factory.mktemp("started")
    assert run_campaign(tiny(), out, in_process=True, max_chunks=1)["runs_done"] == 3
    return out


def copy_of(folder, tmp_path):
    return Path(shutil.copytree(folder, tmp_path / "camp"))


@pytest.fixture
def spy(monkeypatch):
    """The chunks ``run_chunk`` is asked for, in order."""
    calls = []
    real = campaign.run_chunk

    def counting(spec, design, chunk):
        calls.append(chunk)
        return real(spec, design, chunk)

    monkeypatch.setattr(runner, "run_chunk", counting)
    return calls


def results(out):
    """The folder's rows with NaN spelt "NaN" (settling takes longer than these runs: NaN != NaN in a list)."""
    return [
        {k: "NaN" if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()}
        for r in load_results(out).to_pylist()
    ]


def chunk_files(out):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted((out / "runs").iterdir())}


def test_the_tiny_campaign_reaches_what_resume_must_keep_apart(whole):
    """Both rates inside one chunk, faults, delays and noise: rows a mixed-up resume would change."""
    rows, out = whole
    assert [r["run"] for r in rows] == list(range(8))
    assert sorted(p.name for p in (out / "runs").iterdir()) == [f"chunk-{c:05d}.parquet" for c in range(3)]
    for c, runs in enumerate(CHUNKS):
        assert pq.read_table(out / "runs" / f"chunk-{c:05d}.parquet").column("run").to_pylist() == runs
    assert len({r["rate_hz"] for r in rows[:3]}) == 2  # chunk 0 holds both rates (two kernel calls)
    assert {r["fault_wheel"] >= 0 for r in rows} == {True, False}
    assert {r["delay_samples"] for r in rows} == {0, 2} and {r["noise_level"] for r in rows} == {0.0, 1.0}
    assert len({r["noise_seed"] for r in rows}) == 8 and {r["success"] for r in rows} == {True, False}
    # one flat row per run: the factors, not the drawn parameters as a nested column
    assert "params" not in rows[0] and all(isinstance(v, (int, float, str)) for r in rows for v in r.values())


def test_every_row_is_the_run_of_the_inputs_it_records(whole, paper_params):
    """Each row against the batch kernel run alone on the row's own inputs (its chunk's other runs absent)."""
    _, out = whole
    rows = load_results(out).to_pylist()
    nominal = paper_params.to_dict()
    design = omnilpv.Design.load(out / "gains.json")
    for r in rows:
        params = omnilpv.RobotParams.from_mapping(
            {k: v * r[f"factor_{k}"] if f"factor_{k}" in r else v for k, v in nominal.items()}
        )
        alone = omnilpv.simulate_batch(
            design,
            omnilpv.Circle(),
            initial_state=np.array([[r[f"q0_{n}"] for n in STATE_NAMES]]),
            plant=[params],
            duration=TINY["duration"],
            rate=r["rate_hz"],
            noise_std=np.array(TINY["noise"]["std"]) * r["noise_level"],
            seed=np.array([r["noise_seed"]], dtype=np.uint64),
            delay=np.array([r["delay_samples"]]),
            # the campaign's fault without kinds: the wheel driven at fault_gain of its voltage, braking whole
            faults=[
                [omnilpv.WheelFault(int(r["fault_wheel"]), "attenuated", gamma=r["fault_gain"], time=r["fault_time_s"])]
                if r["fault_wheel"] >= 0 and r["fault_time_s"] < TINY["duration"]
                else None
            ],
        )
        for name, values in alone.metrics.items():
            np.testing.assert_array_equal(r[name], values[0], err_msg=f"run {r['run']}: {name}")
        assert r["success"] == bool(
            alone.metrics["status"][0] == 0 and r["final_position_error_m"] < TINY["success_threshold_m"]
        )


def test_a_resume_runs_only_the_missing_chunks_once_and_gives_the_uninterrupted_rows(whole, tmp_path, spy):
    rows, _ = whole
    first = run_campaign(tiny(), tmp_path, in_process=True, max_chunks=1)
    assert spy == [0] and first["new_runs"] == 3 and first["runs_done"] == 3
    before = chunk_files(tmp_path)
    second = run_campaign(tiny(), tmp_path, in_process=True, max_chunks=1)
    assert spy == [0, 1] and second["new_runs"] == 3 and second["runs_done"] == 6
    third = run_campaign(tiny(), tmp_path, in_process=True)
    assert spy == [0, 1, 2] and third["new_runs"] == 2 and third["runs_done"] == 8  # the short last chunk
    assert chunk_files(tmp_path)["chunk-00000.parquet"] == before["chunk-00000.parquet"]  # not rewritten
    assert results(tmp_path) == rows
    again = run_campaign(tiny(), tmp_path, in_process=True)  # nothing left to do
    assert spy == [0, 1, 2] and again["new_runs"] == 0 and again["runs_done"] == 8
    assert results(tmp_path) == rows


def test_a_chunk_missing_in_the_middle_is_computed_again_and_only_it(whole, tmp_path, spy):
    rows, folder = whole
    out = copy_of(folder, tmp_path)
    (out / "runs" / "chunk-00001.parquet").unlink()
    kept = chunk_files(out)
    summary = run_campaign(tiny(), out, in_process=True)
    assert spy == [1] and summary["new_runs"] == 3 and summary["runs_done"] == 8
    after = chunk_files(out)
    assert all(after[name] == kept[name] for name in kept)  # chunks 0 and 2 untouched
    assert results(out) == rows


def test_a_chunk_killed_while_being_written_leaves_its_temporary_which_resume_removes(whole, tmp_path, spy):
    rows, folder = whole
    out = copy_of(folder, tmp_path)
    (out / "runs" / "chunk-00002.parquet").unlink()
    (out / "runs" / f".chunk-00002.parquet.1a2b3c4d{_TMP_MARK}.parquet").write_bytes(b"PAR1 half a chunk")
    summary = run_campaign(tiny(), out, in_process=True)
    assert spy == [2] and summary["quarantined"] == [] and summary["new_runs"] == 2
    assert sorted(p.name for p in (out / "runs").iterdir()) == [f"chunk-{c:05d}.parquet" for c in range(3)]
    assert results(out) == rows


@pytest.mark.parametrize(
    "change",
    [
        {"seed": 4},
        {"runs": 9},
        {"chunk_size": 2},
        {"duration": 0.5},
        {"success_threshold_m": 0.04},
        {"design": {"sigma": 0.12}},
        {"rates": {"values": [200.0, 1000.0]}},
        {"delay": {"samples": [0, 1]}},
        {"noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02], "levels": [0.0, 2.0]}},
        {"uncertainty": {"levels": [0.0, 0.1], "distribution": "normal"}},
        {"faults": {**TINY["faults"], "probability": 0.4}},
        {"trajectory": {"kind": "circle", "radius": 1.5}},
    ],
)
def test_a_spec_changed_between_runs_is_refused_and_the_folder_kept(started, tmp_path, spy, change):
    out = copy_of(started, tmp_path)
    before, spec_json = chunk_files(out), (out / "spec.json").read_bytes()
    with pytest.raises(ConfigError, match="holds a campaign with another spec"):
        run_campaign(tiny(**change), out, in_process=True)
    assert spy == [] and chunk_files(out) == before and (out / "spec.json").read_bytes() == spec_json


def test_the_same_spec_from_another_file_resumes(whole, tmp_path):
    """Resume compares what the rows depend on, not how the spec was written: the order of the keys in
    every table (the design's and the trajectory's are stored as written), defaults spelt out."""
    rows, _ = whole
    first = {
        **TINY,
        "design": {"sigma": 0.1, "partition": "quadrants"},
        "trajectory": {"kind": "circle", "radius": 2.0, "period": 20.0},
    }
    run_campaign(CampaignSpec.from_dict(first), tmp_path, in_process=True, max_chunks=2)
    spelt = {
        **first,
        "uncertainty": {**TINY["uncertainty"], "distribution": "uniform"},
        "initial_state": {**TINY["initial_state"], "mean": [0, 0, 0, 0, 0, 0]},
        "design": {"partition": "quadrants", "sigma": 0.1},
        "trajectory": {"period": 20.0, "radius": 2.0, "kind": "circle"},
    }
    reordered = CampaignSpec.from_dict(dict(reversed(list(spelt.items()))))
    summary = run_campaign(reordered, tmp_path, in_process=True)
    assert summary["quarantined"] == [] and summary["new_runs"] == 2 and results(tmp_path) == rows


@pytest.mark.parametrize("chunk_size", [1, 4, 8])
def test_rows_do_not_depend_on_the_chunking(whole, tmp_path, chunk_size):
    rows, _ = whole
    summary = run_campaign(tiny(chunk_size=chunk_size), tmp_path, in_process=True)
    assert len(list((tmp_path / "runs").iterdir())) == -(-8 // chunk_size)
    assert summary["runs_done"] == 8 and results(tmp_path) == rows


def test_a_run_draws_the_same_inputs_in_a_longer_campaign(whole, tmp_path):
    """Run i's inputs come from (seed, i) alone: a campaign of 11 runs starts with the 8 rows of this one."""
    rows, _ = whole
    run_campaign(tiny(runs=11), tmp_path, in_process=True)
    longer = results(tmp_path)
    assert len(longer) == 11 and longer[:8] == rows


def test_another_seed_gives_other_rows_in_every_run(whole, tmp_path):
    rows, _ = whole
    run_campaign(tiny(seed=4), tmp_path, in_process=True)
    other = results(tmp_path)
    assert [r["run"] for r in other] == list(range(8)) and all(r["seed"] == 4 for r in other)
    for a, b in zip(rows, other, strict=False):
        assert a["noise_seed"] != b["noise_seed"] and a["q0_x"] != b["q0_x"], a["run"]
        assert a["final_position_error_m"] != b["final_position_error_m"], a["run"]


def test_the_stored_spec_and_key_tie_every_chunk_to_its_campaign(whole, tmp_path):
    """spec.json's checksum covers its content; every chunk carries the campaign's key, and a chunk of the
    same runs from a campaign of another seed, copied into place, is not taken for a finished one."""

    rows, folder = whole
    doc = json.loads((folder / "spec.json").read_text())
    keys = {pq.read_schema(p).metadata[b"omnilpv_campaign"].decode() for p in (folder / "runs").iterdir()}
    assert keys == {doc["key"]} and len(doc["key"]) == 64
    other = tmp_path / "other"
    run_campaign(tiny(seed=4), other, in_process=True, max_chunks=1)
    assert json.loads((other / "spec.json").read_text())["key"] != doc["key"]
    out = copy_of(folder, tmp_path)
    shutil.copy(other / "runs" / "chunk-00000.parquet", out / "runs" / "chunk-00000.parquet")
    with pytest.warns(UserWarning, match="1 damaged or foreign"):
        summary = run_campaign(tiny(), out, in_process=True)
    assert summary["new_runs"] == 3 and results(out) == rows


def test_a_link_or_a_folder_in_place_of_a_chunk_is_not_trusted(whole, tmp_path):
    """Even a link to a right chunk: only regular files under runs/ count (a link may change under it)."""
    rows, folder = whole
    out = copy_of(folder, tmp_path)
    runs = out / "runs"
    elsewhere = shutil.copy(runs / "chunk-00001.parquet", tmp_path / "kept.parquet")
    (runs / "chunk-00001.parquet").unlink()
    (runs / "chunk-00001.parquet").symlink_to(elsewhere)
    (runs / "chunk-00002.parquet").unlink()
    (runs / "chunk-00002.parquet").mkdir()
    (runs / "chunk-x.parquet").write_bytes(b"")
    whole_chunk = (runs / "chunk-00000.parquet").read_bytes()
    (runs / "chunk-00000.parquet").write_bytes(whole_chunk[: len(whole_chunk) // 2])
    with pytest.raises(Exception) as why:  # what pyarrow says of the truncated file: the reason must tell it
        pq.read_table(runs / "chunk-00000.parquet")
    with pytest.warns(UserWarning, match="4 damaged or foreign"):
        summary = run_campaign(tiny(), out, in_process=True)
    reasons = {q["file"]: q["reason"] for q in summary["quarantined"]}
    assert reasons.pop("runs/chunk-00000.parquet").startswith(
        f"unreadable ({why.type.__name__}: {' '.join(str(why.value).split())[:40]}"
    )
    assert reasons == {
        "runs/chunk-00001.parquet": "not a regular file",
        "runs/chunk-00002.parquet": "not a regular file",
        "runs/chunk-x.parquet": "not a chunk of a campaign (chunks are named chunk-NNNNN.parquet)",
    }
    assert summary["new_runs"] == 8 and results(out) == rows


def test_a_chunk_holding_the_wrong_runs_is_not_taken_for_finished(whole, tmp_path):
    """The right key but other runs (a chunk file renamed): quarantined, computed again."""
    rows, folder = whole
    out = copy_of(folder, tmp_path)
    shutil.copy(out / "runs" / "chunk-00000.parquet", out / "runs" / "chunk-00001.parquet")
    with pytest.warns(UserWarning, match="1 damaged or foreign"):
        summary = run_campaign(tiny(), out, in_process=True)
    assert summary["quarantined"][0]["file"] == "runs/chunk-00001.parquet"
    assert "runs 3..5" in summary["quarantined"][0]["reason"]
    assert summary["new_runs"] == 3 and results(out) == rows


def test_a_third_quarantine_of_the_same_name_gets_the_next_number(whole, tmp_path):
    rows, folder = whole
    out = copy_of(folder, tmp_path)
    (out / "quarantine").mkdir()
    for name in ("chunk-00001.parquet", "chunk-00001.parquet.1"):
        (out / "quarantine" / name).write_bytes(b"an earlier one")
    (out / "runs" / "chunk-00001.parquet").write_bytes(b"")
    with pytest.warns(UserWarning, match="1 damaged"):
        summary = run_campaign(tiny(), out, in_process=True)
    assert summary["quarantined"] == [
        {
            "file": "runs/chunk-00001.parquet",
            "moved_to": "quarantine/chunk-00001.parquet.2",
            "reason": "empty (zero bytes)",
        }
    ]
    assert (out / "quarantine" / "chunk-00001.parquet.2").read_bytes() == b""
    assert (out / "quarantine" / "chunk-00001.parquet.1").read_bytes() == b"an earlier one"
    assert results(out) == rows


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_each_run_draws_from_the_distributions_the_spec_names(paper_params, distribution):
    """400 runs' draws against the spec: factors exactly 1 at level 0, spread as asked at level 0.1 (the
    sample standard deviation within 5 standard errors), only the listed parameters varied, faults in the
    asked shares and ranges (within 5 binomial standard errors)."""
    n = 400
    spec = CampaignSpec.from_dict(
        {**TINY, "runs": n, "uncertainty": {"levels": [0.0, 0.1], "distribution": distribution}}
    )
    draws = [campaign.draw_run(spec, paper_params, r) for r in range(n)]
    names = campaign.PARAM_NAMES
    level = np.array([d["uncertainty_level"] for d in draws])
    f = np.array([[d[f"factor_{k}"] for k in names] for d in draws])
    assert np.all(f[level == 0.0] == 1.0)
    dev = f[level == 0.1] - 1.0
    m = dev.size
    if distribution == "uniform":  # uniform on [-0.1, 0.1]: std 0.1 / sqrt(3), kurtosis 9/5
        assert np.all(np.abs(dev) <= 0.1)
        sd, rel_se = 0.1 / math.sqrt(3), math.sqrt((9 / 5 - 1) / (4 * m))
    else:  # normal with std 0.1 (kurtosis 3), and never below the 0.05 floor
        assert np.all(f >= 0.05)
        sd, rel_se = 0.1, math.sqrt((3 - 1) / (4 * m))
    assert abs(dev.std() / sd - 1) < 5 * rel_se and abs(dev.mean()) < 5 * sd / math.sqrt(m)
    for d in draws:  # the parameters drawn are the nominal ones times the recorded factors
        assert d["params"] == {k: v * d[f"factor_{k}"] if k in names else v for k, v in paper_params.to_dict().items()}
    only = CampaignSpec.from_dict({**TINY, "uncertainty": {"levels": [0.1], "parameters": ["M", "J"]}})
    for r in range(20):
        d = campaign.draw_run(only, paper_params, r)
        assert d["factor_M"] != 1.0 and d["factor_J"] != 1.0
        assert all(d[f"factor_{k}"] == 1.0 for k in names if k not in ("M", "J"))
    faulty = [d for d in draws if d["fault_wheel"] >= 0]
    healthy = [d for d in draws if d["fault_wheel"] < 0]
    assert abs(len(faulty) / n - 0.5) < 5 * math.sqrt(0.25 / n)
    assert all(d["fault_gain"] == 1.0 and d["fault_time_s"] == math.inf for d in healthy)
    stuck = [d for d in faulty if d["fault_gain"] == 0.0]
    assert abs(len(stuck) / len(faulty) - 0.5) < 5 * math.sqrt(0.25 / len(faulty))
    assert all(0.3 <= d["fault_gain"] <= 0.8 for d in faulty if d["fault_gain"] != 0.0)
    assert all(0.1 <= d["fault_time_s"] <= 0.3 and d["fault_wheel"] in (0, 1, 2, 3) for d in faulty)
    assert {d["fault_wheel"] for d in faulty} == {0, 1, 2, 3}


def test_progress_counts_the_runs_this_call_computes_and_the_summary_its_time(whole, tmp_path):
    calls = []
    run_campaign(tiny(), tmp_path, in_process=True, max_chunks=1)
    summary = run_campaign(tiny(), tmp_path, in_process=True, progress=lambda *a: calls.append(a))
    assert [(done, total) for done, total, _ in calls] == [(3, 5), (5, 5)]  # chunks 1 and 2: 3 + 2 runs
    assert all(t >= 0 for *_, t in calls) and summary["wall_time_s"] >= calls[-1][2] > 0


@pytest.mark.parametrize(
    "doc,match",
    [
        (
            [],
            r"is not the spec.json of a campaign of this omnilpv version \(no format\); its rows cannot be checked: "
            r"start the campaign in a new --out folder",
        ),
        (
            {"format": "omnilpv-campaign-1"},
            r"has format 'omnilpv-campaign-1', this omnilpv reads 'omnilpv-campaign-3': "
            r"start the campaign in a new --out folder",
        ),
    ],
)
def test_a_spec_json_of_another_kind_says_what_to_do(whole, tmp_path, doc, match):
    out = copy_of(whole[1], tmp_path)
    (out / "spec.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=match):
        run_campaign(tiny(), out, in_process=True)


def test_a_chunk_that_fails_twice_on_dask_is_retried_and_its_rows_are_kept(whole, tmp_path, monkeypatch):
    """``retries`` reaches the scheduler too: a chunk failing twice then passing is not reported failed.

    A threads-only local cluster, reached by its address, runs the chunks in this process, so the
    failure injected here is what its workers call.
    """
    from dask.distributed import LocalCluster

    from omnilpv import SimulationError

    rows, _ = whole
    failures = {"left": 2}
    real = campaign.run_chunk

    def flaky(spec, design, chunk):
        if chunk == 1 and failures["left"]:
            failures["left"] -= 1
            raise SimulationError("injected failure")
        return real(spec, design, chunk)

    monkeypatch.setattr(runner, "run_chunk", flaky)
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", dashboard_address=None
    ) as cluster:
        summary = run_campaign(tiny(), tmp_path, scheduler=cluster.scheduler_address, retries=2)
    assert failures["left"] == 0 and summary["failed_chunks"] == [] and summary["runs_done"] == 8
    assert results(tmp_path) == rows
