"""Worlds as data: MJCF builders, routes, regions and procedural textures. Nothing here steps physics."""
from __future__ import annotations

import os

# dm_control.mjcf imports its GL layer, which reads MUJOCO_GL once (FINDINGS.md): headless EGL first.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from typing import Callable  # noqa: E402

from nav.errors import RenderError, SceneError  # noqa: E402

try:
    from dm_control import mjcf  # noqa: F401,E402  (its GL layer loads here)
except Exception as exc:  # the GL layer raises ImportError, AttributeError or OSError by backend
    raise RenderError(
        f"no working OpenGL for MUJOCO_GL={os.environ['MUJOCO_GL']!r} ({type(exc).__name__}: {exc}): use "
        f"MUJOCO_GL=egl with the EGL/Mesa libraries installed (apt-get install libegl1 libgl1-mesa-dri)") from exc

from scenes import campus, corridor, district, lab  # noqa: E402
from scenes.spec import SceneSpec  # noqa: E402

_BUILDERS: dict[str, tuple[Callable[..., SceneSpec], tuple[str, ...]]] = {
    "lab": (lab.build, tuple(lab.VARIANTS)),
    "campus": (campus.build, tuple(campus.VARIANTS)),
    "district": (district.build, tuple(district.VARIANTS)),
    "corridor": (corridor.build, tuple(corridor.VARIANTS)),
}


def names() -> list[str]:
    """Scene names that `build` accepts."""
    return sorted(_BUILDERS)


def variants(name: str) -> tuple[str, ...]:
    """The variants scene `name` has; an unknown name raises SceneError listing the choices."""
    if name not in _BUILDERS:
        raise SceneError(f"unknown scene {name!r}: choose one of {', '.join(names())}")
    return _BUILDERS[name][1]


def build(name: str, variant: str = "default", offscreen: tuple[int, int] = (640, 480)) -> SceneSpec:
    """Build scene `name` (variant `variant`); an unknown name or variant raises SceneError listing the choices."""
    if name not in _BUILDERS:
        raise SceneError(f"unknown scene {name!r}: choose one of {', '.join(names())}")
    builder, variants = _BUILDERS[name]
    if variant not in variants:
        raise SceneError(f"scene {name!r} has no variant {variant!r}: choose one of {', '.join(variants)}")
    return builder(variant=variant, offscreen=offscreen)


__all__ = ["SceneSpec", "build", "names", "variants"]
