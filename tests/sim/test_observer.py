"""Observers watch a drive and never steer: the same run with and without one is the same run."""
import numpy as np
import pytest

from sim.closed_loop import RepeatConfig
from sim.trial import TrialConfig, default_extractor, run_repeat, run_teach


class Recorder:
    """An observer that remembers what it was shown and tries to disturb nothing it may not."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.distance: list[float] = []
        self.mean: list[float] = []

    def observe(self, frame) -> None:
        self.t.append(frame.t)
        self.distance.append(frame.odom.distance)
        self.mean.append(float(frame.image.mean()))
        np.random.random()  # global random state: must not reach the world or the navigator

    def telemetry(self) -> dict:
        return {"n": len(self.t), "mean": self.mean[-1]}

    def finish(self) -> dict:
        return {"frames": len(self.t)}


@pytest.fixture(scope="module")
def runs():
    config = TrialConfig(variant="short", repeat=RepeatConfig(laps=1))
    extractor = default_extractor(config)
    bare = run_teach(config, extractor, show_progress=False)
    watcher = Recorder()
    watched = run_teach(config, extractor, show_progress=False, observers={"rec": watcher})
    log_bare, *_, world = run_repeat(config, extractor, bare.teach_map, show_progress=False)
    world.close()
    rec = Recorder()
    log_obs, *_, world = run_repeat(config, extractor, bare.teach_map, show_progress=False, observers={"rec": rec})
    world.close()
    return config, bare, watched, watcher, log_bare, log_obs, rec


def test_repeat_with_an_observer_drives_the_same_trajectory(runs):
    *_, log_bare, log_obs, _ = runs
    assert len(log_obs.t) == len(log_bare.t) > 50
    np.testing.assert_array_equal(np.asarray(log_obs.gt), np.asarray(log_bare.gt))
    np.testing.assert_array_equal(np.asarray(log_obs.cmd), np.asarray(log_bare.cmd))


def test_observer_sees_every_frame_the_navigator_saw(runs):
    *_, log_obs, rec = runs
    np.testing.assert_array_equal(rec.t, log_obs.t)
    assert [d["n"] for d in log_obs.observed["rec"]] == list(range(1, len(log_obs.t) + 1))
    assert log_obs.observer_outputs["rec"] == {"frames": len(log_obs.t)}
    assert len(log_obs.observer_ms) == len(log_obs.t)
    # odometry reaches the observer: the distance driven grows to about the route's length
    assert rec.distance[-1] == pytest.approx(log_obs.progress[-1], rel=0.05)


def test_teach_with_an_observer_records_the_same_map(runs):
    config, bare, watched, watcher, *_ = runs
    np.testing.assert_array_equal(watched.teach_map.s, bare.teach_map.s)
    np.testing.assert_array_equal(watched.teach_map.images, bare.teach_map.images)
    np.testing.assert_array_equal(watched.teach_map.global_desc, bare.teach_map.global_desc)
    # shown a frame every 1 / observe_hz s of the teach drive, each logged with its ground truth
    dt = np.diff(watcher.t)
    assert np.allclose(dt, 1.0 / config.teach.observe_hz, atol=1e-6)
    assert len(watched.observed_gt) == len(watched.observed["rec"]) == len(watcher.t) > 20
