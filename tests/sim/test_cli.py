"""The CLI prints one clear line for a user's mistake, exits 2, and overwrites nothing."""
import os
import subprocess
import sys


def _tnr(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ}, timeout=300)


def test_unknown_scene(tmp_path):
    r = _tnr("teach", "--scene", "moon", "--out", str(tmp_path / "m.npz"), cwd=tmp_path)
    assert r.returncode == 2 and "unknown scene 'moon'" in r.stderr and "Traceback" not in r.stderr


def test_missing_teach_map(tmp_path):
    r = _tnr("repeat", "--map", str(tmp_path / "none.npz"), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2 and "no teach map at" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_corrupt_teach_map_leaves_earlier_results_alone(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a map")
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')
    r = _tnr("repeat", "--map", str(bad), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2 and "bad.npz is not a teach map" in r.stderr and "Traceback" not in r.stderr
    assert (out / "summary.json").read_text() == '{"earlier": true}'


def test_teach_refuses_to_overwrite(tmp_path):
    target = tmp_path / "m.npz"
    target.write_bytes(b"precious")
    r = _tnr("teach", "--out", str(target), cwd=tmp_path)
    assert r.returncode == 2 and "--force" in r.stderr
    assert target.read_bytes() == b"precious"


def test_tuning_commands_refuse_bad_input_before_any_work(tmp_path):
    r = _tnr("record", "tuning", "--only", "MH01", "--cache", str(tmp_path / "seqs"), cwd=tmp_path)
    assert r.returncode == 2 and "no tuning sequence 'MH01'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "seqs").exists()
    r = _tnr("train", "agent", "--steps", "0", "--out", str(tmp_path / "a.pt"), cwd=tmp_path)
    assert r.returncode == 2 and "--steps 0" in r.stderr and not (tmp_path / "a.pt").exists()
