"""Monte-Carlo campaigns (issue 7, docs/campaigns.md): resume after kill, refusal of a foreign directory,
summary statistics recomputed from the run files, worst-case replay, batched == scalar, Dask == process pool;
runs shortened to 32 s (the metrics need > 30 s)."""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from autopilot.control.internal_model import ImGains
from windhover import campaign as cp
from windhover.experiments import paper_f as pf
from windhover.experiments.paper_f_batched import error_metrics, simulate_batch

from support import REPO, windhover_argv

pytestmark = pytest.mark.process

T_END = 32.0
RUNS = 10
# At +-50 % two of these ten 32 s runs diverge (seeds 0 and 5), so the reference holds both outcomes; at
# +-30 % none does since the box design of ImGains (docs/experiments.md, paper-f).
U = 0.5
# The design before the box screening (q_d as printed, lambda3 0.3, qd_max 0.35, no q_r bound): at 3 x the
# thesis wind its seed-29 run raises in the torque inversion (10.23), the error path compared below.
PRE_BOX = ImGains(lam=(1.0, 1.5, 0.3), qd_max=0.35, qr_max=None, qd_exact=False)


def _close(a: Any, b: Any, rel: float = 1e-9, where: str = "") -> None:
    """Recursive equality with a relative tolerance on floats (the two paths are the same
    IEEE arithmetic; the tolerance only allows a libm whose sin/cos differ from numpy's)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _close(a[k], b[k], rel, f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, rel, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=rel, abs_tol=1e-12), f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _spec(**kw: Any) -> cp.CampaignSpec:
    args: dict[str, Any] = {"scenario": "paper-f", "uncertainty": U, "runs": RUNS, "t_end_s": T_END}
    args.update(kw)
    return cp.CampaignSpec(**args)


def _files(d: Path) -> dict[int, dict[str, Any]]:
    out = {}
    for p in sorted((d / cp.RUNS_DIR).glob("*.json")):
        rec = json.loads(p.read_text())
        assert int(p.stem) == rec["index"], p
        out[rec["index"]] = rec
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted campaign, in this process, on the scalar direct-mode path."""
    d = tmp_path_factory.mktemp("ref") / "camp"
    cp.run_campaign(_spec(), d, workers=1, engine="scalar", progress=False)
    return d


@pytest.mark.slow
def test_batched_matches_scalar_per_run() -> None:
    """The vectorised batch gives each vehicle the metrics of the scalar direct-mode run,
    including one that diverges (seed 5 at +-50 %) while the others fly on."""
    for case, seeds, u in (("adapt_on", [1, 5, 7], U), ("measured", [2], 0.3), ("adapt_off", [5], 0.3)):
        batch = simulate_batch(case, seeds, t_end=T_END, perturb=u)
        for s, mb in zip(seeds, batch):
            ms = dict(pf.simulate(case, seed=s, t_end=T_END, perturb=u).metrics)
            ms.pop("wall_s")
            _close(mb, ms, where=f"{case} seed {s}")
        if case == "adapt_on":
            assert batch[1]["diverged_at_s"] is not None and batch[0]["diverged_at_s"] is None
    # 3 x the thesis wind, the pre-box design: seed 29's scalar run raises in the torque inversion
    # (10.23) and seed 4 diverges; the batch reports the same error and the same divergence.
    batch = simulate_batch("adapt_on", [29, 4], t_end=T_END, perturb=0.3, wind_scale=3.0, gains=PRE_BOX)
    with pytest.raises(ZeroDivisionError) as exc:
        pf.simulate("adapt_on", seed=29, t_end=T_END, perturb=0.3, wind_scale=3.0, gains=PRE_BOX)
    assert batch[0] == error_metrics(f"ZeroDivisionError: {exc.value}", pf.perturbation(29, 0.3))
    ms = dict(pf.simulate("adapt_on", seed=4, t_end=T_END, perturb=0.3, wind_scale=3.0, gains=PRE_BOX).metrics)
    ms.pop("wall_s")
    assert ms["diverged_at_s"] is not None
    _close(batch[1], ms, where="wind x3 seed 4")


@pytest.mark.slow
def test_resume_after_kill_completes_identically(tmp_path: Path, reference: Path) -> None:
    d = tmp_path / "camp"
    cmd = windhover_argv("campaign", "--scenario", "paper-f", "--uncertainty", str(U), "--runs", str(RUNS),
               "--t-end", str(T_END), "--workers", "1", "--engine", "scalar", "--out", str(d),
               "--no-progress", "--json")
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and len(list((d / cp.RUNS_DIR).glob("*.json"))) < 3:
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    before = _files(d)
    assert 3 <= len(before) < RUNS, f"kill came too late or too early: {len(before)} runs saved"
    mtimes = {i: cp.run_path(d, i).stat().st_mtime_ns for i in before}

    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["flown_now"] == RUNS - len(before)   # nothing flown twice
    after = _files(d)
    assert sorted(after) == list(range(RUNS))            # nothing lost
    assert not [p for p in (d / cp.RUNS_DIR).iterdir() if p.suffix == ".tmp"]   # stale tmp files gone
    for i in before:
        assert cp.run_path(d, i).stat().st_mtime_ns == mtimes[i]   # saved runs untouched
        assert after[i] == before[i]
    assert after == _files(reference)                    # identical to the uninterrupted campaign
    ref_summary = json.loads((reference / cp.SUMMARY_FILE).read_text())
    for k in ("success_rate", "rms_m", "failed_seeds"):
        assert summary[k] == ref_summary[k], k
    # The worst case's "view" command names its own campaign directory; the rest is the same.
    assert {**summary["worst"], "view": None} == {**ref_summary["worst"], "view": None}


def test_refuses_a_directory_made_for_another_campaign(tmp_path: Path) -> None:
    d = tmp_path / "camp"
    cp.prepare_dir(d, _spec(runs=2))
    for other, field in ((_spec(uncertainty=0.2), "uncertainty"), (_spec(controller="pid"), "controller"),
                         (_spec(t_end_s=40.0), "t_end_s"), (_spec(base_seed=5), "base_seed")):
        with pytest.raises(cp.CampaignDirError, match=field):
            cp.prepare_dir(d, other)
    cp.prepare_dir(d, _spec(runs=5))   # the same campaign, more runs: allowed
    assert json.loads((d / cp.MANIFEST_FILE).read_text())["runs"] == 5
    res = subprocess.run(windhover_argv("campaign", "--scenario", "paper-f", "--uncertainty", "0.1", "--runs", "2",
                              "--t-end", str(T_END), "--out", str(d)), cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and f"uncertainty {U}" in res.stderr and "uncertainty 0.1" in res.stderr
    assert not list((d / cp.RUNS_DIR).glob("*.json"))  # nothing was flown into it
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(cp.CampaignDirError, match="not a campaign directory"):
        cp.prepare_dir(foreign, _spec())


def test_bad_input_lists_valid_names() -> None:
    cases = [
        (("--scenario", "paper-z"), "valid scenarios: paper-e-crosswind, paper-e-gust, paper-f"),
        (("--scenario", "paper-f", "--controller", "lqr"), "measured, adapt_off, adapt_on, pid"),
        (("--scenario", "paper-f", "--airframe", "nope"), "valid airframes for paper-f: simple"),
        (("--scenario", "paper-f", "--airframe", "corona"), "not flown by scenario"),
        (("--scenario", "paper-f", "--uncertainty", "1.5"), "[0, 0.9]"),
        (("--scenario", "paper-f", "--scheduler", "http://x"), "dask://HOST:PORT"),
    ]
    for args, needle in cases:
        res = subprocess.run(windhover_argv("campaign", *args), cwd=REPO, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, args
        assert needle in res.stderr, (args, res.stderr)
    with pytest.raises(cp.CampaignError, match="runs"):
        _spec(runs=0)
    with pytest.raises(cp.CampaignError, match="t_end_s"):
        _spec(t_end_s=20.0)


@pytest.mark.slow
def test_summary_recomputed_from_run_files(reference: Path) -> None:
    runs = [json.loads(p.read_text()) for p in sorted((reference / cp.RUNS_DIR).glob("*.json"))]
    summary = json.loads((reference / cp.SUMMARY_FILE).read_text())
    assert [r["seed"] for r in runs] == list(range(RUNS))     # seed = base_seed + index
    for r in runs:
        # The perturbation is the seeded uniform draw, one per parameter, within +-30 %.
        draw = np.random.default_rng(r["seed"]).uniform(-U, U, len(pf.UNCERTAIN))
        assert list(r["perturbation"]) == list(pf.UNCERTAIN)
        assert np.array_equal(list(r["perturbation"].values()), draw)
        if r["success"]:
            assert r["diverged_at_s"] is None
            rms = r["rms_last30_m"]
            assert r["rms_m"] == pytest.approx(math.sqrt(rms["x"] ** 2 + rms["y"] ** 2 + rms["z"] ** 2))
            assert all(r["max_last30_m"][a] >= rms[a] for a in "xyz")   # max >= RMS
    ok = [r for r in runs if r["success"]]
    assert 0 < len(ok) < len(runs), "the reference should hold both outcomes"
    assert summary["success_rate"] == len(ok) / len(runs)
    assert summary["failed_seeds"] == [r["seed"] for r in runs if not r["success"]]
    rms = np.array([r["rms_m"] for r in ok])
    for p in cp.PERCENTILES:
        assert summary["rms_m"][f"p{p}"] == pytest.approx(np.percentile(rms, p), rel=1e-12)
    assert summary["rms_m"]["mean"] == pytest.approx(rms.mean(), rel=1e-12)
    assert summary["rms_m"]["max"] == rms.max() and summary["rms_m"]["min"] == rms.min()
    failed = [r for r in runs if not r["success"]]
    first = min(failed, key=lambda r: (r["diverged_at_s"], r["index"]))
    assert summary["worst"]["seed"] == first["seed"]
    assert "--seed 5 --replay 7 " in _spec(base_seed=5).replay_command(7) + " "
    # Without divergences the worst case is the largest RMS error.
    only_ok = {r["index"]: r for r in ok}
    assert cp.summarize(_spec(), only_ok)["worst"]["seed"] == ok[int(np.argmax(rms))]["seed"]


@pytest.mark.slow
def test_worst_case_replay_gives_the_same_metrics(reference: Path) -> None:
    summary = json.loads((reference / cp.SUMMARY_FILE).read_text())
    argv = shlex.split(summary["worst"]["replay"])
    assert argv[0] == "windhover"
    res = subprocess.run(windhover_argv(*argv[1:]), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    replayed = json.loads(res.stdout)
    saved = json.loads(cp.run_path(reference, summary["worst"]["index"]).read_text())
    assert replayed == saved
    # The batched engine flies the largest-RMS successful run to the same record too.
    ok = [r for r in _files(reference).values() if r["success"]]
    big = max(ok, key=lambda r: r["rms_m"])
    _close(cp.replay(_spec(), big["seed"], engine="batched"), big)


@pytest.mark.slow
def test_dask_local_cluster_matches_process_pool(tmp_path: Path, reference: Path) -> None:
    import distributed  # the optional extra windhover[dask], part of the test extra

    spec = _spec(runs=4)
    pool_dir, dask_dir = tmp_path / "pool", tmp_path / "dask"
    pool = cp.run_campaign(spec, pool_dir, workers=2, batch=2, progress=False)
    with distributed.LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        via = cp.run_campaign(spec, dask_dir, scheduler="dask://" + addr[len("tcp://"):], batch=2,
                              progress=False)
    assert _files(dask_dir) == _files(pool_dir)
    assert sorted(_files(dask_dir)) == [0, 1, 2, 3]
    for k in ("success_rate", "rms_m"):
        assert via[k] == pool[k]
    assert {**via["worst"], "view": None} == {**pool["worst"], "view": None}   # "view" names its directory
    ref = _files(reference)
    for i, rec in _files(pool_dir).items():   # batched workers == the scalar reference
        _close(rec, ref[i], where=f"run {i}")


@pytest.mark.slow
def test_paper_e_gust_campaign_perturbs_the_corona_and_replays(tmp_path: Path) -> None:
    """The second scenario: the seed draws the Corona's perturbation and the sensor noise."""
    spec = cp.CampaignSpec("paper-e-gust", uncertainty=0.3, runs=2, t_end_s=6.0)
    assert (spec.controller, spec.airframe) == ("ff", "corona")
    summary = cp.run_campaign(spec, tmp_path / "e", workers=1, progress=False)
    recs = _files(tmp_path / "e")
    assert summary["completed"] == 2
    for r in recs.values():
        draw = np.random.default_rng(r["seed"]).uniform(-0.3, 0.3, len(cp.PAPER_E_UNCERTAIN))
        assert np.array_equal(list(r["perturbation"].values()), draw) and r["wind_seed"] == r["seed"]
        if r["success"]:
            axes = r["rms_axis_m"]
            assert r["rms_m"] == pytest.approx(math.sqrt(sum(v * v for v in axes.values())))
            assert r["peak_m"] >= r["rms_m"]
    assert cp.replay(spec, 1) == recs[1]
    nominal = cp.replay(cp.CampaignSpec("paper-e-gust", uncertainty=0.0, runs=2, t_end_s=6.0), 1)
    assert nominal["perturbation"] == {} and nominal["rms_m"] != recs[1]["rms_m"]
