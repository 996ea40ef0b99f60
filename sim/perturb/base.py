"""The perturbation base class, its registry by scenario name, and helpers the perturbations share."""
from __future__ import annotations

import math
import weakref
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from nav.errors import ConfigError
from nav.types import Frame, Pose2D

if TYPE_CHECKING:  # pragma: no cover
    from dm_control import mjcf

    from scenes.spec import SceneSpec
    from sim.world import World


class Perturbation:
    """Base class: every hook is a no-op. Subclasses are frozen dataclasses whose fields are the
    perturbation's parameters (what sweeps vary)."""

    def on_build(self, root: mjcf.RootElement, robot_root: mjcf.RootElement, rng: np.random.Generator) -> None:
        pass

    def on_reset(self, world: World, rng: np.random.Generator) -> None:
        pass

    def on_step(self, world: World, t: float, s: float, rng: np.random.Generator) -> None:
        pass

    def on_observe(self, frame: Frame, rng: np.random.Generator) -> Frame:
        return frame

    def check(self, scene: SceneSpec) -> None:
        """Raise ConfigError, naming the field, when the perturbation names places `scene` lacks;
        called before a trial starts, so a typo costs no teach run."""

    def changed_rects(self, world: World) -> list[tuple[float, float, float, float]]:
        """Ground truth, for the metrics only (never shown to nav/): floor-plan rectangles
        (x0, y0, x1, y1), m, of what this perturbation changed the look of in `world` (after
        on_reset). [] for perturbations that change no place (lighting, pushes, sensors)."""
        return []


def changed_rects(world: World) -> list[tuple[float, float, float, float]]:
    """Every rectangle the world's perturbations changed (metrics only)."""
    return [r for p in world.perturbations for r in p.changed_rects(world)]


PERTURBATIONS: dict[str, type[Perturbation]] = {}
"""Perturbation classes by the name a scenario file uses (`type = "lighting"`)."""

P = TypeVar("P", bound=type[Perturbation])


def register(name: str):
    """Class decorator: make a perturbation available to scenario files under `name`."""

    def deco(cls: P) -> P:
        PERTURBATIONS[name] = cls
        return cls

    return deco


# --- shared helpers -------------------------------------------------------------------------------

def _require(ok: bool, p: Perturbation, field: str, got: Any, fix: str) -> None:
    """Raise ConfigError naming `<scenario name>.<field>`, the value given and the fix."""
    if not ok:
        kind = next((k for k, v in PERTURBATIONS.items() if v is type(p)), type(p).__name__)
        raise ConfigError(f"{kind}.{field} {fix}, got {got!r}")


def _number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


def _as_tuple(p: Perturbation, field: str) -> None:
    """Scenario files give lists: keep tuples, so the frozen dataclass stays hashable."""
    v = getattr(p, field)
    if isinstance(v, list):
        object.__setattr__(p, field, tuple(tuple(e) if isinstance(e, list) else e for e in v))


# Per-world state of the perturbations (originals to restore, whether a one-shot event fired):
# outside the frozen dataclasses, so one perturbation object can serve many worlds, and weak, so a
# closed world takes its state with it.
_STATE: weakref.WeakKeyDictionary[World, dict[int, dict[str, Any]]] = weakref.WeakKeyDictionary()


def _state(world: World, p: Perturbation) -> dict[str, Any]:
    return _STATE.setdefault(world, {}).setdefault(id(p), {})


def _once(world: World, p: Perturbation) -> bool:
    """True the first time it is asked in this episode (re-armed by `_rearm` in on_reset)."""
    st = _state(world, p)
    if st.get("fired"):
        return False
    st["fired"] = True
    return True


def _rearm(world: World, p: Perturbation) -> None:
    _state(world, p)["fired"] = False


def _left(pose: Pose2D, forward: float, left: float) -> tuple[float, float]:
    """World (x, y) of a point `forward` m ahead of and `left` m to the left of `pose`."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return pose.x + c * forward - s * left, pose.y + s * forward + c * left

