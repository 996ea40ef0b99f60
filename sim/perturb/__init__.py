"""Perturbations: small objects that change the world before it is compiled, when it is reset,
while it runs, or what the camera delivers. A scenario is a list of them.

Hooks (all optional; the base class does nothing):
- `on_build(root, robot_root, rng)`: edit MJCF before compilation (move, remove or add objects,
  swap textures, mount a torch light on the robot).
- `on_reset(world, rng)`: after compile and reset (lights, colours, odometry errors, start pose).
- `on_step(world, t, s, rng)`: every control step, with time t (s) and ground-truth progress s (m)
  along the taught path (a sideways push, a kidnap).
- `on_observe(frame, rng) -> frame`: the camera's image as the navigator receives it (exposure,
  noise, blur).
Each perturbation gets its own generator from the world's seed, so adding one does not change the
random numbers of another.

The registered ones, by scenario name (SSM-Nav Sec. IV-A): "lighting" (bright / dark / very dark,
Table I), "lighting-change" (lights fading mid-drive), "domain-shift" (moved, removed, added objects, new posters and floors), "camera"
(exposure, gamma, noise, motion blur), "odometry" (encoder errors), "sideways-push" (Fig. 7),
"start-pose" (Fig. 7), "kidnap" (Fig. 8) and, outdoors, "cell-shift" (the district's cells under
snow, leaves, rain, changed trees, cars, construction or dusk; DSL Sec. I). To add one: a frozen
dataclass subclass with its parameters as fields, validated in `__post_init__`, decorated with
`@register("name")`.
"""
from sim.perturb.base import PERTURBATIONS, Perturbation, register
from sim.perturb.displacements import Kidnap, SidewaysPush, StartPose, robot_collides
from sim.perturb.domain_shift import FLOORS, POSTER_MODES, DomainShift, floor_texture
from sim.perturb.lighting import LEVELS, MAX_GL_LIGHTS, TORCH_LIGHT, Lighting, LightingChange
from sim.perturb.outdoor import CellShift
from sim.perturb.sensors import CameraEffects, OdometryError

__all__ = [
           "FLOORS",
           "LEVELS",
           "MAX_GL_LIGHTS",
           "PERTURBATIONS",
           "POSTER_MODES",
           "TORCH_LIGHT",
           "CameraEffects",
           "CellShift",
           "DomainShift",
           "Kidnap",
           "Lighting",
           "LightingChange",
           "OdometryError",
           "Perturbation",
           "SidewaysPush",
           "StartPose",
           "floor_texture",
           "register",
           "robot_collides",
]
