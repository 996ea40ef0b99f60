"""Sweeps expand to distinct trials, record each exactly once, resume after a kill, and give the
same records through the process pool and through Ray. Trials here are the cheap stand-ins of
sweep_fixtures (the real trial runs end to end in test_scenario.py)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_fixtures import FAIL_N, Dim, cheap_trial, lenient_trial

from nav.errors import ConfigError
from sim.perturb import PERTURBATIONS
from sim.scenario import scenario_from_dict
from sim.sweep import ResultsError, load_sweep, read_results, run_sweep, sweep_from_dict, trial_id

REPO = Path(__file__).resolve().parents[2]
SWEEP = f"""
[sweep]
seeds = [0, 1]
[base]
variant = "short"
[[base.repeat_conditions]]
type = "fixture-dim"
[grid]
nav.vpr.N = [1, {FAIL_N}, 5]
"repeat_conditions[0].level" = ["bright", "dark"]
"""
N_TRIALS = 3 * 2 * 2


@pytest.fixture(scope="module", autouse=True)
def dim():
    """The fixtures' perturbation under "fixture-dim" while this module runs."""
    PERTURBATIONS["fixture-dim"] = Dim
    yield
    del PERTURBATIONS["fixture-dim"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _strip_timing(records: dict) -> dict:
    return {k: {f: v for f, v in r.items() if f != "timing"} for k, r in records.items()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The test sweep run to the end with the process pool: (sweep, out folder, result)."""
    tmp = tmp_path_factory.mktemp("finished")
    sweep = load_sweep(_write(tmp / "sweep.toml", SWEEP))
    return sweep, tmp / "out", run_sweep(sweep, tmp / "out", workers=2, trial_fn=cheap_trial, show_progress=False)


def test_grid_random_draws_and_seeds_expand_to_distinct_trials(tmp_path):
    text = """
    [sweep]
    seeds = 2
    [grid]
    nav.vpr.N = [1, 5]
    [random]
    draws = 3
    seed = 11
    [random.params]
    "nav.pf.odom_noise" = { uniform = [0.02, 0.1] }
    "nav.pf.M" = { randint = [100, 200] }
    """
    sweep = load_sweep(_write(tmp_path / "s.toml", text))
    assert len(sweep.trials) == 2 * 3 * 2 == len({t.trial_id for t in sweep.trials})
    draws = {(t.params["nav.pf.odom_noise"], t.params["nav.pf.M"]) for t in sweep.trials}
    assert len(draws) == 3 and all(0.02 <= x <= 0.1 and 100 <= m <= 200 for x, m in draws)
    assert {(t.params["nav.vpr.N"], t.params["seed"]) for t in sweep.trials} == {(1, 0), (1, 1), (5, 0), (5, 1)}
    first = sweep.trials[0]
    assert first.config["nav"]["vpr"]["N"] == first.params["nav.vpr.N"] and first.config["seed"] == first.params["seed"]
    # the same file draws the same values, so a rerun finds the same trial ids
    assert [t.trial_id for t in load_sweep(tmp_path / "s.toml").trials] == [t.trial_id for t in sweep.trials]


def test_trial_id_hashes_the_resolved_config_and_seed():
    same = [trial_id(sweep_from_dict({"base": base}).trials[0].config)
            for base in ({}, {"nav": {"vpr": {"N": 5}}}, {"scene": "lab"})]  # defaults written out or left out
    assert len(set(same)) == 1
    assert trial_id(sweep_from_dict({"base": {"seed": 1}}).trials[0].config) != same[0]
    grid = sweep_from_dict({"grid": {"nav": {"vpr": {"N": [5, 5, 10]}}}})
    assert len(grid.trials) == 2 and grid.duplicates == 1


@pytest.mark.parametrize("text, message", [
    ("[gird]", "sw.toml: gird: unknown key"),
    ("[grid]\n'nav.vpr.NN' = [1]", "sw.toml: trial {nav.vpr.NN = 1}: nav.vpr.NN: unknown key (did you mean 'N'?)"),
    ("[grid]\n'seed' = ['a']", "sw.toml: trial {seed = \"a\"}: seed: expected an integer, got 'a' (string)"),
    ("[grid]\n'nav.vpr.N' = [5, 0]", "sw.toml: trial {nav.vpr.N = 0}: nav.vpr.N: VPRConfig.N = 0 is invalid"),
    ("[grid]\n'nav.vpr.N' = 5", "sw.toml: grid.'nav.vpr.N': expected a non-empty array"),
    ("[[base.repeat_conditions]]\ntype = 'fog'", "sw.toml: repeat_conditions[0].type: unknown perturbation 'fog'"),
    ("[grid]\n'repeat_conditions[0].level' = ['dark']", "sw.toml: repeat_conditions[0].level: the base scenario has "
                                                        "no item [0]"),
    ("[random]\ndraws = 2\n[random.params]\n'nav.pf.M' = { randint = [9, 1] }",
     "sw.toml: random.params.'nav.pf.M': randint needs [low, high] with low <= high"),
    ("[sweep]\nseeds = 'all'", "sw.toml: sweep.seeds: expected a count >= 1 or a non-empty array of integers"),
    ("[sweep]\nscenario = 'none.toml'", "none.toml: no such file"),
])
def test_each_sweep_file_mistake_is_one_config_error_naming_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        load_sweep(_write(tmp_path / "sw.toml", text))
    assert message in str(err.value) and str(err.value).startswith(str(tmp_path)), str(err.value)


def test_failing_trial_is_recorded_and_the_others_finish(finished):
    sweep, out, result = finished
    header, records = read_results(out / "results.jsonl", sweep)
    assert header["sweep_id"] == sweep.sweep_id and len(records) == N_TRIALS == len(result.records)
    failed = [r for r in records.values() if r["status"] == "failed"]
    assert len(failed) == 4 and all(r["params"]["nav.vpr.N"] == FAIL_N for r in failed)
    assert failed[0]["error"] == f"ValueError: N = {FAIL_N} is the fixture's failing value" and failed[0]["metrics"] is None
    assert "Traceback" in (out / "trials" / failed[0]["trial_id"] / "traceback.txt").read_text()
    for r in records.values():
        if r["status"] == "ok":
            config = r["config"]
            assert r["metrics"]["score"] == config["nav"]["vpr"]["N"] * 100 + config["seed"]
            assert r["metrics"]["conditions"] == [r["params"]["repeat_conditions[0].level"]]
            assert scenario_from_dict(config).repeat_conditions[0].level == r["params"]["repeat_conditions[0].level"]
            assert (out / "trials" / r["trial_id"] / "metric.txt").exists()


def test_rerun_skips_finished_trials_and_writes_nothing(finished):
    sweep, out, _ = finished
    before = (out / "results.jsonl").read_bytes()
    result = run_sweep(sweep, out, trial_fn=cheap_trial, show_progress=False)
    assert result.resumed == N_TRIALS and len(result.records) == N_TRIALS
    assert (out / "results.jsonl").read_bytes() == before


def test_retry_failed_appends_new_records_after_the_failed_ones(finished, tmp_path):
    sweep, out, _ = finished
    shutil.copytree(out, tmp_path / "out")
    before = (tmp_path / "out" / "results.jsonl").read_bytes()
    result = run_sweep(sweep, tmp_path / "out", workers=2, trial_fn=lenient_trial, show_progress=False, retry_failed=True)
    after = (tmp_path / "out" / "results.jsonl").read_bytes()
    assert after.startswith(before) and after.count(b"\n") == before.count(b"\n") + 4
    assert result.resumed == N_TRIALS - 4 and all(r["status"] == "ok" for r in result.records.values())
    assert read_results(tmp_path / "out" / "results.jsonl", sweep)[1] == result.records


def test_killed_sweep_resumes_with_every_trial_exactly_once(tmp_path):
    sweep_file = _write(tmp_path / "sweep.toml", "[sweep]\nseeds = 3\n[grid]\nnav.vpr.N = [1, 2, 3, 4, 5]\n")
    results = tmp_path / "out" / "results.jsonl"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(Path(__file__).parent)])}
    proc = subprocess.Popen([sys.executable, str(Path(__file__).parent / "sweep_fixtures.py"), str(sweep_file),
                             str(tmp_path / "out")], env=env, cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not results.exists() or results.read_bytes().count(b"\n") < 4):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    proc.wait()
    killed = results.read_bytes()
    n_killed = killed.count(b"\n") - 1
    assert 3 <= n_killed < 15, "the sweep must be killed part-way"

    result = run_sweep(load_sweep(sweep_file), tmp_path / "out", workers=2, trial_fn=cheap_trial, show_progress=False)
    final = results.read_bytes()
    assert final.startswith(killed)  # finished records are neither lost nor rewritten
    ids = [json.loads(line)["trial_id"] for line in final.splitlines()[1:]]
    assert len(ids) == 15 == len(set(ids)) and set(ids) == {t.trial_id for t in load_sweep(sweep_file).trials}
    assert result.resumed == n_killed and all(r["status"] == "ok" for r in result.records.values())


def test_results_of_another_sweep_are_refused(finished, tmp_path):
    _, out, _ = finished
    before = (out / "results.jsonl").read_bytes()
    other = load_sweep(_write(tmp_path / "other.toml", "[grid]\nnav.vpr.N = [2, 3]\n"))
    with pytest.raises(ResultsError, match="belongs to another sweep"):
        run_sweep(other, out, trial_fn=cheap_trial, show_progress=False)
    assert (out / "results.jsonl").read_bytes() == before


@pytest.mark.parametrize("damage, message", [
    (lambda b: b + b"{not json\n", r"results.jsonl:14: corrupt line"),
    (lambda b: b + b'{"trial_id": "x"', r"results.jsonl:14: the last line is incomplete"),
    (lambda b: b + b'{"trial_id": "0123456789abcdef", "status": "ok"}\n', r"results.jsonl:14: trial 0123456789abcdef "
                                                                           r"is not in this sweep"),
    (lambda b: b.split(b"\n", 1)[1], r"results.jsonl:1: not a tnr sweep results file"),
])
def test_a_corrupt_results_file_is_an_error_naming_the_line(finished, tmp_path, damage, message):
    sweep, out, _ = finished
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    (copy / "results.jsonl").write_bytes(damage((out / "results.jsonl").read_bytes()))
    before = (copy / "results.jsonl").read_bytes()
    with pytest.raises(ResultsError, match=message):
        run_sweep(sweep, copy, trial_fn=cheap_trial, show_progress=False)
    assert (copy / "results.jsonl").read_bytes() == before


def _tnr(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)


def test_cli_resumes_a_finished_sweep_and_reports_it(tmp_path):
    sweep_file = _write(tmp_path / "s.toml", "[grid]\nnav.vpr.N = [1, 5]\n")
    run_sweep(load_sweep(sweep_file), tmp_path / "out", workers=1, trial_fn=cheap_trial, show_progress=False)
    r = _tnr("sweep", str(sweep_file), "--out", str(tmp_path / "out"), "--no-progress", cwd=tmp_path)
    assert r.returncode == 0 and "2 trials: 2 ok, 0 failed (2 finished earlier)" in r.stdout, r.stderr


def test_cli_bad_sweep_file_is_one_line(tmp_path):
    r = _tnr("sweep", str(_write(tmp_path / "s.toml", "[grid]\n'nav.vpr.N' = [0]\n")), "--out", str(tmp_path / "o"),
             cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "nav.vpr.N: VPRConfig.N = 0 is invalid" in r.stderr and not (tmp_path / "o").exists()


def test_unreachable_ray_address_is_one_clear_error(finished, tmp_path):
    _, out, _ = finished
    before = (out / "results.jsonl").read_bytes()
    t0 = time.monotonic()
    r = _tnr("sweep", str(_write(tmp_path / "s.toml", "[grid]\nnav.vpr.N = [1, 5]\n")), "--backend", "ray",
             "--address", "127.0.0.1:1", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("error: cannot reach a Ray cluster at 127.0.0.1:1") and time.monotonic() - t0 < 30
    assert (out / "results.jsonl").read_bytes() == before


def test_ray_gives_the_same_records_as_the_process_pool(finished, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install ray): the ray backend cannot be tested")
    sweep, _, local = finished
    result = run_sweep(sweep, tmp_path / "ray", backend="ray", workers=2, trial_fn=cheap_trial, show_progress=False)
    assert len(result.records) == N_TRIALS
    assert _strip_timing(result.records) == _strip_timing(local.records)
    _, from_file = read_results(tmp_path / "ray" / "results.jsonl", sweep)
    assert _strip_timing(from_file) == _strip_timing(local.records)


def test_example_sweeps_load():
    candidates = load_sweep(REPO / "sim" / "examples" / "sweep_candidates.toml")
    assert sorted({(t.params["nav.vpr.N"], t.params["seed"]) for t in candidates.trials}) == \
        [(n, s) for n in (1, 5, 10) for s in (0, 1, 2)]
    assert all(t.config["repeat"]["laps"] == 1 and t.config["variant"] == "default" for t in candidates.trials)
    assert len(load_sweep(REPO / "sim" / "examples" / "sweep_filter_random.toml").trials) == 6 * 2


def test_a_finished_sweep_leaves_no_lock_file_behind(finished):
    _, out, _ = finished
    assert (out / "results.jsonl").exists()
    assert not (out / ".sweep.lock").exists()


def test_a_ray_cluster_that_refuses_the_connection_leaves_no_results_folder(finished, tmp_path, monkeypatch):
    """An address that accepts TCP but is no Ray cluster (measured here: a proxy at
    10.255.255.1:6379) fails in ray.init, ~20 s later: before any results folder is made."""
    from sim import sweep as sweep_module

    def refuse(workers, address):
        raise ConfigError(f"cannot connect to a Ray cluster at {address}: Failed to connect")

    monkeypatch.setattr(sweep_module, "_RayRunner", refuse)
    sweep, _, _ = finished
    with pytest.raises(ConfigError, match="cannot connect"):
        run_sweep(sweep, tmp_path / "never", backend="ray", address="auto", trial_fn=cheap_trial, show_progress=False)
    assert not (tmp_path / "never").exists()
