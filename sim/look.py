"""`tnr look SCENARIO.toml`: a contact sheet of what the robot's camera sees along the scenario's
route under its own conditions, each lighting level and the scene's domain shift (issue 9, item 4).

Rows: four places along the route (0, 1/4, 1/2, 3/4 of its length, the robot facing along it).
Columns: the teach conditions, the repeat conditions, the lighting levels "bright", "dark" and
"very-dark", and the domain shift the scene has (the lab's `domain-shift`, the district's test
domain `cell-shift`s). Each column is a World of its own, built as a trial builds it (the
scenario's camera, seed and route); the picture is what the navigator would be given.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from nav.errors import ConfigError
from nav.types import Pose2D
from sim.perturb import Perturbation
from sim.perturb.lighting import Lighting

FRACTIONS = (0.0, 0.25, 0.5, 0.75)
"""Where along the route the sheet's rows are (fractions of its length)."""

LAB_SHIFT = dict(move=1.0, remove_fraction=0.3, posters="swap", recolour=0.5, seed=3)
"""The sheet's changed lab (`domain-shift`): props moved 1 m, 30 % removed, posters swapped,
colours half changed."""


def columns(config) -> list[tuple[str, tuple[Perturbation, ...]]]:
    """(label, perturbations) of the sheet's columns for a trial config."""
    from sim.dsl_data import TEST_DOMAIN
    from sim.perturb.domain_shift import DomainShift
    from sim.trial import trial_scene

    cols = [("teach conditions", tuple(config.teach_conditions)),
            ("repeat conditions", tuple(config.repeat_conditions))]
    cols += [(f"lighting {level}", (Lighting(level=level),)) for level in ("bright", "dark", "very-dark")]
    spec = trial_scene(config)
    for label, shift in (("domain shift", (DomainShift(**LAB_SHIFT),)), ("test domain", TEST_DOMAIN)):
        try:
            for p in shift:
                p.check(spec)
        except ConfigError:
            continue  # not a shift of this scene
        cols.append((label, tuple(shift)))
    return cols


def sheet(config, out: Path) -> Path:
    """Render the contact sheet of trial config `config` into `out` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nav.atomic import atomic_write
    from sim.trial import make_world, trial_scene

    route = trial_scene(config).route
    cols = columns(config)
    fig, axes = plt.subplots(len(FRACTIONS), len(cols), figsize=(2.4 * len(cols), 1.9 * len(FRACTIONS)),
                             squeeze=False)
    for j, (label, conditions) in enumerate(cols):
        world = make_world(config, conditions=conditions)
        try:
            for i, f in enumerate(FRACTIONS):
                s = f * route.length
                x, y = route.point_at(s)
                world.reset(Pose2D(float(x), float(y), float(route.heading_at(s))))
                frame = world.observe()
                ax = axes[i][j]
                ax.imshow(frame.image)
                ax.set_xticks([])
                ax.set_yticks([])
                if i == 0:
                    ax.set_title(label + ("" if conditions else " (none)"), fontsize=8)
                if j == 0:
                    ax.set_ylabel(f"{s:.0f} m", fontsize=8)
        finally:
            world.close()
    fig.suptitle(f"what the camera sees: {config.scene} ({config.variant}), {config.camera.width}x"
                 f"{config.camera.height}", fontsize=9)
    atomic_write(out, lambda f: fig.savefig(f, format="png", dpi=100, bbox_inches="tight"))
    plt.close(fig)
    return out


def main(argv: list[str]) -> int:
    from nav.atomic import check_out_file
    from sim.scenario import load_scenario

    p = argparse.ArgumentParser(prog="tnr look", description=__doc__.splitlines()[0])
    p.add_argument("scenario", type=Path)
    p.add_argument("--out", type=Path, default=None, help="the PNG (default results/look/<scenario name>.png)")
    args = p.parse_args(argv)
    out = check_out_file(args.out or Path("results/look") / f"{args.scenario.stem}.png")
    config = load_scenario(args.scenario)
    sheet(config, out)
    print(f"wrote {out}")
    return 0
