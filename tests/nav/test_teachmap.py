"""Teach maps round-trip exactly and refuse to load when missing, corrupt, or made elsewhere."""
import numpy as np
import pytest

from nav.errors import TeachMapError
from nav.teachmap import TeachMap
from nav.types import CameraIntrinsics

CAM = CameraIntrinsics(160, 120, 0.785)
EXT = {"name": "vgg16_tnr", "sha256": "abc123"}


def _map(k: int = 12) -> TeachMap:
    rng = np.random.default_rng(0)
    g = rng.normal(size=(k, 32)).astype(np.float32)
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    return TeachMap(s=np.linspace(0, 2.2, k), global_desc=g,
                    spatial=rng.normal(size=(k, 8, 3, 4)).astype(np.float16),
                    velocities=rng.normal(size=(k, 2)).astype(np.float32), intrinsics=CAM, extractor=EXT,
                    route_length=2.4, closed=True, extras={"gt_xy": rng.normal(size=(40, 2))},
                    images=rng.integers(0, 255, size=(k, 6, 8), dtype=np.uint8))


def test_round_trip_is_exact(tmp_path):
    m = _map()
    m.save(tmp_path / "m.npz")
    back = TeachMap.load(tmp_path / "m.npz", extractor=EXT, intrinsics=CAM)
    for name in ("s", "global_desc", "spatial", "velocities"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    np.testing.assert_array_equal(back.extras["gt_xy"], m.extras["gt_xy"])
    np.testing.assert_array_equal(back.images, m.images)
    assert (back.intrinsics, back.extractor, back.route_length, back.closed) == (CAM, EXT, 2.4, True)


def test_missing_map_names_file_and_fix(tmp_path):
    with pytest.raises(TeachMapError, match=r"no teach map at .*nothere\.npz.*tnr teach"):
        TeachMap.load(tmp_path / "nothere.npz")


def test_corrupt_map_names_file(tmp_path):
    p = tmp_path / "bad.npz"
    p.write_bytes(b"PK\x03\x04 definitely not a zip" * 10)
    with pytest.raises(TeachMapError, match=r"bad\.npz is not a teach map"):
        TeachMap.load(p)


def test_truncated_map_is_corrupt(tmp_path):
    p = _map().save(tmp_path / "m.npz")
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(TeachMapError, match="corrupt"):
        TeachMap.load(p)


def test_map_from_another_extractor_is_refused(tmp_path):
    p = _map().save(tmp_path / "m.npz")
    with pytest.raises(TeachMapError, match="sha256='abc123'.*sha256='fff'"):
        TeachMap.load(p, extractor={"name": "vgg16_tnr", "sha256": "fff"})


def test_map_from_another_camera_is_refused(tmp_path):
    p = _map().save(tmp_path / "m.npz")
    with pytest.raises(TeachMapError, match="made with camera"):
        TeachMap.load(p, intrinsics=CameraIntrinsics(320, 240, 0.785))


def test_failed_save_leaves_existing_map_untouched(tmp_path, monkeypatch):
    p = _map().save(tmp_path / "m.npz")
    before = p.read_bytes()

    def broken_savez(f, **arrays):
        f.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        _map().save(p)
    assert p.read_bytes() == before
    assert list(tmp_path.iterdir()) == [p]  # no temp file left behind


def test_inconsistent_rows_are_refused():
    m = _map()
    with pytest.raises(TeachMapError, match="global_desc"):
        TeachMap(m.s, m.global_desc[:-1], m.spatial, m.velocities, CAM, EXT, 2.4, True)
