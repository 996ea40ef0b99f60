"""What a scene builder returns: the world as MJCF plus its route, start pose and regions."""
from __future__ import annotations

from dataclasses import dataclass, field

from dm_control import mjcf

from nav.cells import CellGrid
from nav.types import Pose2D
from scenes.route import Route


@dataclass
class SceneSpec:
    """A world as data: MJCF root (not compiled), teach route, robot start pose, named regions.

    Regions are axis-aligned rectangles (xmin, ymin, xmax, ymax) in metres, used by perturbations
    that act on part of the scene and by the diagnoser's ground truth.
    """

    name: str
    variant: str
    mjcf: mjcf.RootElement
    route: Route
    start: Pose2D
    regions: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    offscreen: tuple[int, int] = (640, 480)
    footprints: list[tuple[float, float, float, float]] = field(default_factory=list)
    """Floor-plan rectangles of landmark obstacles (e.g. the lab's pillar), for plots."""
    cells: CellGrid | None = None
    """The place cells (DSL Sec. III) of an outdoor workspace; None where a scene has none."""
