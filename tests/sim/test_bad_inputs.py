"""Bad input a new user hit (issue 9, item 5): each is one clear error before any work starts."""
import numpy as np
import pytest

from nav.atomic import check_out_dir, check_out_file
from nav.errors import ConfigError, TeachMapError
from nav.teachmap import TeachMap
from nav.types import CameraIntrinsics
from sim import cli
from sim.closed_loop import RepeatConfig
from sim.scenario import loads_scenario
from sim.teach import TeachConfig

CAM = CameraIntrinsics(160, 120, 0.785)
EXT = {"name": "vgg16_tnr", "sha256": "abc123"}
PLACE = {"scene": "lab", "variant": "default", "route": "0123456789abcdef"}


def _map(**changes) -> TeachMap:
    rng = np.random.default_rng(0)
    k = 6
    fields = dict(s=np.linspace(0, 2.0, k), global_desc=rng.normal(size=(k, 8)).astype(np.float32),
                  spatial=rng.normal(size=(k, 4, 2, 3)).astype(np.float16),
                  velocities=rng.normal(size=(k, 2)).astype(np.float32), intrinsics=CAM, extractor=EXT,
                  route_length=2.0, closed=False, taught_on=PLACE)
    fields.update(changes)
    return TeachMap(**fields)


@pytest.mark.parametrize("text, where", [
    ("[repeat]\nlaps = 0", "repeat.laps"),
    ("[repeat]\nlaps = -1", "repeat.laps"),
    ("[repeat]\nnominal_speed = nan", "repeat.nominal_speed"),
    ("[repeat]\ntimeout_factor = inf", "repeat.timeout_factor"),
    ("[repeat]\ncontrol_hz = 0", "repeat.control_hz"),
    ("[teach]\nspacing = nan", "teach.spacing"),
])
def test_scenario_values_that_would_break_a_run_name_their_key(text, where):
    with pytest.raises(ConfigError, match=rf"x\.toml: {where}: .* finite number > 0|x\.toml: {where}: .*at least one lap"):
        loads_scenario(text, "x.toml")


def test_the_configs_refuse_them_directly_too():
    with pytest.raises(ConfigError, match="laps"):
        RepeatConfig(laps=0)
    with pytest.raises(ConfigError, match="observe_hz"):
        RepeatConfig(observe_hz=float("nan"))
    with pytest.raises(ConfigError, match="spacing"):
        TeachConfig(spacing=0.0)


def test_a_lighting_level_that_is_no_name_lists_the_names():
    with pytest.raises(ConfigError, match=r"level: expected one of 'bright', 'dark', 'very-dark' or a number"):
        loads_scenario('[[repeat_conditions]]\ntype = "lighting"\nlevel = "dim"', "x.toml")


def test_a_kidnap_without_x_is_blamed_on_x():
    with pytest.raises(ConfigError, match=r"kidnap\.x must be set"):
        loads_scenario('[[repeat_conditions]]\ntype = "kidnap"\nat_s = 5.0\ny = 1.0\nyaw = 0.0', "x.toml")


def test_a_teach_map_with_nan_features_is_refused():
    g = _map().global_desc.copy()
    g[3, 2] = np.nan
    with pytest.raises(TeachMapError, match=r"'global_desc' holds NaN .*keyframes 3\b"):
        _map(global_desc=g)


def test_a_map_taught_on_another_route_is_refused(tmp_path):
    path = _map().save(tmp_path / "m.npz")
    assert TeachMap.load(path, taught_on=PLACE).taught_on == PLACE
    with pytest.raises(TeachMapError, match=r"taught on route '0123456789abcdef', but this run repeats route 'ffff"):
        TeachMap.load(path, taught_on={**PLACE, "route": "ffff000011112222"})
    with pytest.raises(TeachMapError, match=r"taught on scene 'lab', but this run repeats scene 'campus'"):
        TeachMap.load(path, taught_on={**PLACE, "scene": "campus"})


def test_a_file_that_is_no_teach_map_says_so_without_numpy_advice(tmp_path):
    pickled = tmp_path / "not_a_map.npz"
    with open(pickled, "wb") as f:  # an .npy of Python objects: numpy's own error would suggest allow_pickle
        np.save(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "junk.npz").write_bytes(b"\x00garbage" * 10)
    for path in (pickled, tmp_path / "junk.npz"):
        with pytest.raises(TeachMapError, match="is not a teach map") as info:
            TeachMap.load(path)
        assert "allow_pickle" not in str(info.value)


def test_an_out_that_is_a_file_or_cannot_be_written_fails_before_the_work(tmp_path, capsys):
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    with pytest.raises(ConfigError, match="is an existing file"):
        check_out_dir(existing)
    with pytest.raises(ConfigError, match="cannot be written"):
        check_out_dir(existing / "sub")  # under a file: no folder can be made there (read-only for root too)
    with pytest.raises(ConfigError, match="is a folder"):
        check_out_file(tmp_path)
    assert check_out_dir(tmp_path / "new" / "deep") == tmp_path / "new" / "deep"
    assert not (tmp_path / "new").exists()  # nothing is created before the work
    # through the CLI: one line, exit code 2, the file untouched, and nothing run
    assert cli.main(["experiment", "ssm-lateral", "--out", str(existing)]) == 2
    assert cli.main(["demo", "--laps", "0", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "is an existing file" in err[0] and "laps = 0" in err[1]
    assert existing.read_text() == "keep me"
