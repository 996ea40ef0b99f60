"""Room lighting: bright, dark, very dark with a torch on the robot, and levels in between (SSM-Nav Sec. IV-A-2, Table I)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.perturb.base import Perturbation, _as_tuple, _number, _require, _state, register

# --- lighting (SSM-Nav Sec. IV-A-2, Table I) ------------------------------------------------------

LEVELS = {"very-dark": 0.0, "dark": 0.5, "bright": 1.0}
"""Named lighting levels on the continuous scale of `Lighting.level`."""
TORCH_LIGHT = "torch"
"""Name of the torch light in the robot's MJCF (after attaching: '<robot model>/torch')."""
MAX_GL_LIGHTS = 8  # the classic renderer lights a scene with the first 8 active lights, headlight included


@register("lighting")
@dataclass(frozen=True)
class Lighting(Perturbation):
    """Room lighting of SSM-Nav Sec. IV-A-2: "bright" (all lights on: the scene as built), "dark"
    (room lights and lamp panels off, "only illumination from an outside corridor", the headlight's
    ambient reduced) or "very-dark" (the room "as dark as possible": the outside light dimmed, a tiny
    ambient, and "a led torch attached to the front of the robot").

    A number in [0, 1] is a continuous level through very-dark (0), dark (0.5) and bright (1):
    intensities are interpolated linearly between those anchors. The torch is on for "very-dark"
    only, unless `torch` says otherwise. Applied in on_build, so what is compiled is already lit so.

    Mean image brightness (0-255) in the lab, 160x120 camera, at four views along the loop
    ((0, -3.25, 0), (5.25, 0, pi/2), (-2, 3.25, pi), (-5.25, 0, -pi/2)), mean (per view):
    bright 153.2 (145 / 155 / 160 / 153), 0.75: 127.6, dark 26.6 (22 / 12 / 46 / 27), 0.25: 14.2,
    very-dark 10.0 (8 / 11 / 12 / 9) with the torch, 1.8 (2 / 1 / 3 / 2) without it (= level 0.0).
    No shadows are rendered (FINDINGS.md), so the corridor light also reaches the room through walls.
    """

    level: Literal["bright", "dark", "very-dark"] | float = "bright"
    """"bright", "dark", "very-dark", or a level in [0, 1] (0 = very dark, 0.5 = dark, 1 = bright)."""
    torch: bool | None = None
    """Mount the torch: None = on exactly for level "very-dark"; True / False force it."""
    torch_intensity: float = 0.8
    """Torch diffuse intensity (0..1 per channel, white)."""
    torch_cutoff_deg: float = 25.0
    """Torch beam half-angle (deg)."""
    torch_body: str = "base"
    """Body of the robot's MJCF the torch is mounted on (the husky_like base)."""
    torch_pos: tuple[float, float, float] = (0.5, 0.0, 0.3)
    """Torch position in that body's frame (m): at the front, just below the camera; it points
    along the body's +x, tilted 8.5 deg down."""
    outside_lights: tuple[str, ...] = ("corridor",)
    """Name prefixes of lights outside the room (the lab's corridor_light): kept on when dark."""
    dark_ambient: float = 0.03
    """Headlight ambient at "dark" (0..1; the lab is built with 0.1)."""
    very_dark_ambient: float = 0.005
    """Headlight ambient at "very-dark"."""
    very_dark_outside: float = 0.05
    """Fraction of the outside lights' intensity left at "very-dark"."""

    def __post_init__(self) -> None:
        lv = self.level
        _require((isinstance(lv, str) and lv in LEVELS) or (_number(lv) and 0.0 <= lv <= 1.0), self, "level", lv,
                 "must be 'bright', 'dark', 'very-dark' or a number in [0, 1] (0 = very dark, 1 = bright)")
        _require(self.torch is None or isinstance(self.torch, bool), self, "torch", self.torch,
                 "must be true, false or left out (on for 'very-dark' only)")
        _require(_number(self.torch_intensity) and 0.0 < self.torch_intensity <= 1.0, self, "torch_intensity",
                 self.torch_intensity, "must be in (0, 1]")
        _require(_number(self.torch_cutoff_deg) and 1.0 <= self.torch_cutoff_deg <= 90.0, self, "torch_cutoff_deg",
                 self.torch_cutoff_deg, "must be a beam half-angle in [1, 90] deg")
        _as_tuple(self, "torch_pos")
        _as_tuple(self, "outside_lights")
        _require(len(self.torch_pos) == 3 and all(_number(v) for v in self.torch_pos), self, "torch_pos",
                 self.torch_pos, "must be (x, y, z) in metres in the torch body's frame")
        for name in ("dark_ambient", "very_dark_ambient", "very_dark_outside"):
            v = getattr(self, name)
            _require(_number(v) and 0.0 <= v <= 1.0, self, name, v, "must be in [0, 1]")

    @property
    def value(self) -> float:
        """The level as a number in [0, 1]."""
        return LEVELS[self.level] if isinstance(self.level, str) else float(self.level)

    @property
    def torch_on(self) -> bool:
        return self.level == "very-dark" if self.torch is None else self.torch

    def factors(self, built_ambient: float) -> tuple[float, float, float]:
        """(room-light factor, outside-light factor, headlight ambient) at this level."""
        x, anchors = self.value, [0.0, 0.5, 1.0]
        room = float(np.interp(x, anchors, [0.0, 0.0, 1.0]))
        outside = float(np.interp(x, anchors, [self.very_dark_outside, 1.0, 1.0]))
        ambient = float(np.interp(x, anchors, [self.very_dark_ambient, self.dark_ambient, built_ambient]))
        return room, outside, ambient

    def on_build(self, root, robot_root, rng) -> None:
        head = root.visual.headlight
        built = np.asarray(head.ambient if head.ambient is not None else [0.1] * 3, float)  # MuJoCo's default
        room, outside, ambient = self.factors(float(built.max()))
        head.ambient = list(built * (ambient / max(built.max(), 1e-9)))
        n_active = 0 if head.active is not None and not head.active else 1
        for light in root.find_all("light", exclude_attachments=True):
            f = outside if light.name and light.name.startswith(self.outside_lights) else room
            # unset attributes take MuJoCo's defaults (diffuse 0.7, ambient 0, specular 0.3)
            for attr, default in (("diffuse", 0.7), ("ambient", 0.0), ("specular", 0.3)):
                v = getattr(light, attr)
                setattr(light, attr, list(np.asarray(v if v is not None else [default] * 3, float) * f))
            if f == 0.0:
                light.active = False  # frees one of the renderer's 8 light slots for the torch
            elif light.active is None or light.active:
                n_active += 1
        for mat in root.find_all("material", exclude_attachments=True):
            if mat.emission:
                mat.emission = float(mat.emission) * room  # the lamp panels glow only when on
        # the sky follows the lighting (a daytime-blue sky over a dark scene turns everything into
        # silhouettes): a builtin skybox's colours scale with the brightest of the room lights and
        # the ambient left; a skybox from an image file is left as it is
        sky = max(room, ambient / max(float(built.max()), 1e-9))
        for tex in root.find_all("texture", exclude_attachments=True):
            if tex.type == "skybox" and tex.builtin is not None and tex.builtin != "none":
                for attr in ("rgb1", "rgb2"):
                    v = getattr(tex, attr)
                    if v is not None:
                        setattr(tex, attr, list(np.asarray(v, float) * sky))
        stale = robot_root.find("light", TORCH_LIGHT)  # from an earlier world built on the same robot MJCF
        if stale is not None:
            stale.remove()
        if self.torch_on:
            _require(n_active + 1 <= MAX_GL_LIGHTS, self, "torch", True,
                     f"would be light {n_active + 1} of the renderer's {MAX_GL_LIGHTS} (headlight included) and "
                     f"not shine: use the torch at levels <= 0.5 (room lights off) or set torch = false")
            self.mount_torch(robot_root)

    def mount_torch(self, robot_root) -> None:
        """Add the torch (a spot light named TORCH_LIGHT) to the robot MJCF's `torch_body`."""
        body = robot_root.find("body", self.torch_body)
        _require(body is not None, self, "torch_body", self.torch_body,
                 "is not a body of the robot's MJCF: name the body at the robot's front")
        i = self.torch_intensity
        # an LED torch: a pool of light that fades over a few metres (exponent and attenuation tuned so
        # that very-dark with the torch stays darker than dark; see the measurements above)
        body.add("light", name=TORCH_LIGHT, pos=list(self.torch_pos), dir=[1.0, 0.0, -0.15], type="spot",
                 cutoff=self.torch_cutoff_deg, exponent=8, castshadow=False, diffuse=[i, i, i], ambient=[0, 0, 0],
                 specular=[0.1 * i] * 3, attenuation=[1.0, 0.0, 0.15])




@register("lighting-change")
@dataclass(frozen=True)
class LightingChange(Perturbation):
    """Lighting that changes while the robot drives (TUM-VI's and EuRoC's lighting changes within a
    sequence): from `at_s` seconds of sim time on, over `duration_s`, every light of the scene (its
    diffuse, ambient and specular), the lamps' glow and the headlight's ambient fade linearly to
    `factor` times what they were built with, then stay there. A factor above 1 brightens (MuJoCo
    clips a light's colour at 1 per channel when it renders). Applied in on_step, so the world
    compiles as built; a torch mounted by `Lighting` fades with the rest."""

    at_s: float = 10.0
    """When the change starts (s of sim time)."""
    duration_s: float = 5.0
    """How long the fade takes (s); 0: a switch."""
    factor: float = 0.15
    """The lights' final intensity as a fraction of the built one (0.15: a room falling dim)."""

    def __post_init__(self) -> None:
        _require(_number(self.at_s) and self.at_s >= 0.0, self, "at_s", self.at_s, "must be a time >= 0 (s)")
        _require(_number(self.duration_s) and self.duration_s >= 0.0, self, "duration_s", self.duration_s,
                 "must be a duration >= 0 (s)")
        _require(_number(self.factor) and 0.0 <= self.factor <= 4.0, self, "factor", self.factor,
                 "must be an intensity factor in [0, 4] (1: unchanged)")

    def level_at(self, t: float) -> float:
        """The intensity factor in force at time t (s)."""
        if t <= self.at_s:
            return 1.0
        if self.duration_s == 0.0 or t >= self.at_s + self.duration_s:
            return float(self.factor)
        return float(1.0 + (self.factor - 1.0) * (t - self.at_s) / self.duration_s)

    def on_reset(self, world, rng) -> None:
        m = world.model
        built = (m.light_diffuse.copy(), m.light_ambient.copy(), m.light_specular.copy(), m.mat_emission.copy(),
                 m.vis.headlight.ambient.copy())
        _state(world, self)["built"] = built
        self._apply(world, 1.0)

    def on_step(self, world, t, s, rng) -> None:
        self._apply(world, self.level_at(t))

    def _apply(self, world, f: float) -> None:
        diffuse, ambient, specular, emission, head = _state(world, self)["built"]
        m = world.model
        m.light_diffuse[:] = diffuse * f
        m.light_ambient[:] = ambient * f
        m.light_specular[:] = specular * f
        m.mat_emission[:] = emission * min(f, 1.0)
        m.vis.headlight.ambient[:] = head * f
